"""Speed of the grasp-quality metrics (vhgrasp.grasping.quality).

Prints one line per figure, ``name: value unit``, medians over repeats:
force-closure checks per second for a two-finger pinch and a ten-contact
power grasp, the convex-hull analysis (epsilon, volume) as the in-process
baseline of the fast force-closure test, and P_G evaluations per second with
10 perturbations from precomputed contacts (the metric's share of the
ground-truth labelling budget: >= 50 labels/s per core overall).

Run: .venv/bin/python benchmarks/bench_quality.py
"""

from __future__ import annotations

import time

import numpy as np

from vhgrasp.grasping.quality import (ContactModel, Contacts, force_closure_batch, grasp_wrench_space,
                                      is_force_closure)

from vhgrasp.grasping.success import perturbed_poses, success_probability_from_contacts

REPEATS = 7


def median_rate(function, calls: int) -> float:
    """Calls per second of ``function()``, median over REPEATS timings of ``calls`` calls."""
    rates = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        rates.append(calls / (time.perf_counter() - start))
    return float(np.median(rates))


def pinch_contacts() -> Contacts:
    a = 0.03
    return Contacts([[a, 0, 0], [-a, 0, 0]], [[-1, 0, 0], [1, 0, 0]])


def power_grasp_contacts(rng: np.random.Generator, radius: float = 0.035) -> Contacts:
    """Ten contacts around a soup-can-sized cylinder (palm, thumb and four fingers of two
    phalanges), normals towards the axis with a few degrees of scatter."""
    angles = np.array([0.0, 2.6, 3.1, 3.6, 4.1, 2.4, 2.9, 3.4, 3.9, 1.0]) + rng.normal(0, 0.05, 10)
    heights = np.array([0.0, 0.03, 0.01, -0.01, -0.03, 0.03, 0.01, -0.01, -0.03, 0.0])
    points = np.stack([radius * np.cos(angles), radius * np.sin(angles), heights], axis=1)
    normals = -points * [1, 1, 0] + rng.normal(0, 0.003, (10, 3))
    return Contacts(points, normals)


def main() -> None:
    rng = np.random.default_rng(0)
    model = ContactModel()
    pinch = pinch_contacts()
    power = power_grasp_contacts(rng)
    assert is_force_closure(pinch, model) and is_force_closure(power, model)

    fc_pinch = median_rate(lambda: is_force_closure(pinch, model), 2000)
    fc_power = median_rate(lambda: is_force_closure(power, model), 2000)
    hull_power = median_rate(lambda: grasp_wrench_space(power, model), 10)
    coarse = ContactModel(num_edges=4)
    hull_power_coarse = median_rate(lambda: grasp_wrench_space(power, coarse), 20)
    print(f"force_closure_pinch_2_contacts: {fc_pinch:.0f} checks/s")
    print(f"force_closure_power_10_contacts: {fc_power:.0f} checks/s")
    print(f"force_closure_power_10_contacts_time: {1e6 / fc_power:.1f} us")
    print(f"wrench_space_hull_power_10_contacts: {hull_power:.0f} analyses/s")
    print(f"wrench_space_hull_power_10_contacts_4_edges: {hull_power_coarse:.0f} analyses/s")
    print(f"speedup_nnls_over_hull_power: {fc_power / hull_power:.1f} x")
    batch = [power_grasp_contacts(rng) for _ in range(100)]
    batch_rate = 100 * median_rate(lambda: force_closure_batch(batch, model), 20)
    print(f"force_closure_batch_power_10_contacts: {batch_rate:.0f} checks/s")
    print(f"speedup_batch_over_single_power: {batch_rate / fc_power:.2f} x")

    X = np.eye(4)
    pose_sets = median_rate(lambda: perturbed_poses(X, 10, rng), 2000)
    print(f"perturbed_poses_10: {pose_sets:.0f} sets/s")

    # P_G from precomputed contacts at 10 perturbed poses: a mix as a real hand gives
    # (most closing, some not, one without contact).
    contact_sets = [power_grasp_contacts(rng) for _ in range(8)] + [pinch_contacts(), Contacts.empty()]
    p_g_rate = median_rate(lambda: success_probability_from_contacts(contact_sets, model), 300)
    print(f"p_g_10_perturbations_from_contacts: {p_g_rate:.0f} evaluations/s")
    print(f"p_g_share_of_20ms_label_budget: {100 * 50 / p_g_rate:.1f} %")


if __name__ == "__main__":
    main()
