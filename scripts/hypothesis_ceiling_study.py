"""The oracle's ceiling under other hypotheses: which approach cones and preshapes let this hand
take the paper's objects (issue "The paper's objects", item 2).

    .venv/bin/python scripts/hypothesis_ceiling_study.py [--names configs/paper_kinds.csv] [--trials 5]
        [--variants power65,power90,precision65,both90] [--csv out/ceiling.csv]

On the observations `vhgrasp evaluate --touches 1 --seed 0` makes (the same object seeds, S1..S3 in
the station, `observe`), per variant: S4 + S5 (`filtering.plan_and_filter`, reachability left to
S7) with the variant's approach cone and open hand, the ground truth of every kept hypothesis on
the TRUE mesh (`ground_truth.grasp_quality_labels`, the evaluation's `ground_truth`, each hypothesis closed
from its own preshape), and the oracle's selection: the best label whose pose the arm reaches
(within reach and Drake IK clear of the table, top `top_k_reachability` asked, as S7). A trial
succeeds when that label is >= 0.8. (The evaluation judges the selection again with fresh
perturbations: these ceilings are within a few trials of its oracle column.)

Variants: `power<A>` the open hand, approaches within A degrees of straight down; `precision<A>`
the fingers and thumb pre-curled by `--curl` rad (a narrower opening whose fingertips hang less
far below the palm), the same poses planned for that hand; `both<A>` the hypotheses of both.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--names", type=Path, default=ROOT / "configs" / "paper_kinds.csv")
    parser.add_argument("--objects", type=Path, default=ROOT.parent / "shared" / "objects")
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--variants", default="power65,power90,precision65,both65,both90")
    parser.add_argument("--curl", type=float, default=0.5, help="pre-curl of every hand joint [rad] (precision)")
    parser.add_argument("--csv", type=Path)
    args = parser.parse_args(argv)

    from apps.reconstruct import observe
    from systems.station import StationConfig, station_kinematics
    from vhgrasp.atomic import atomic_write_csv
    from vhgrasp.evaluation.evaluate import EvaluationConfig, object_seed
    from vhgrasp.grasping.filtering import FilterConfig, ik_reachable, plan_and_filter, within_reach
    from vhgrasp.grasping.ground_truth import grasp_quality_labels
    from vhgrasp.robot.hand import default_hand
    from vhgrasp.scene.objects import names_from_csv
    from vhgrasp.grasping.planners import OpenHandGeometry, stack_poses
    from vhgrasp.grasping.sdf import ObjectSdf

    config = EvaluationConfig()
    hand = default_hand()
    precision_q = np.full(hand.num_joints, float(args.curl))
    hands = {"power": (OpenHandGeometry.from_model(), "power"),
             "precision": (OpenHandGeometry.from_hand(hand, q_open=precision_q), precision_q)}
    variants = []
    for text in args.variants.split(","):
        match = re.fullmatch(r"(power|precision|both)(\d+)", text.strip())
        if not match:
            parser.error(f"variant {text!r}: power<deg>, precision<deg> or both<deg>")
        kinds = ("power", "precision") if match[1] == "both" else (match[1],)
        variants.append((text.strip(), kinds, float(match[2])))
    kinematics = station_kinematics(StationConfig())
    rows = []
    started = time.perf_counter()
    for name in names_from_csv(args.names):
        for trial in range(args.trials):
            seed = object_seed(config.seed, name, trial)
            station = dataclasses.replace(StationConfig(), object_name=name, objects_dir=str(args.objects),
                                          object_seed=seed)
            try:
                observation = observe(station, 1, seed)
            except ValueError as error:
                print(f"{name} trial {trial}: {error}", flush=True)
                continue
            mesh = observation.gpis.surface_mesh(config.mesh_resolution)
            truth = ObjectSdf.from_mesh(observation.truth)
            reach: dict[bytes, bool] = {}

            def reachable(X: np.ndarray) -> bool:
                key = X.tobytes()
                if key not in reach:
                    reach[key] = bool(within_reach(kinematics, X)[0]) and bool(ik_reachable(kinematics, X))
                return reach[key]

            labelled: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}
            for label, kinds, cone in variants:
                poses, scores = [], []
                for kind in kinds:
                    if (kind, cone) not in labelled:
                        geometry, preshape = hands[kind]
                        kept, _ = plan_and_filter(mesh, FilterConfig(max_approach_angle_deg=cone,
                                                                     reachability="none"),
                                                  hand_geometry=geometry, seed=seed)
                        X = stack_poses(kept) if kept else np.zeros((0, 4, 4))
                        p = grasp_quality_labels(X, truth, np.random.default_rng([seed, 1, 98]),
                                                 uncertainty=config.ground_truth, preshape=preshape) \
                            if len(X) else np.zeros(0)
                        labelled[kind, cone] = (X, np.asarray(p, float))
                    poses.append(labelled[kind, cone][0])
                    scores.append(labelled[kind, cone][1])
                X, p = np.concatenate(poses), np.concatenate(scores)
                best, asked = float("nan"), 0
                for index in np.argsort(-p, kind="stable")[:config.top_k_reachability]:
                    asked += 1
                    if reachable(X[index]):
                        best = float(p[index])
                        break
                rows.append({"object": name, "trial": trial, "variant": label, "hypotheses": len(X),
                             "best_reachable_p_g": best, "success": bool(best >= 0.8), "ik_asked": asked})
            line = ", ".join(f"{r['variant']} {r['best_reachable_p_g']:.2f}" for r in rows[-len(variants):])
            print(f"{name} trial {trial}: {line}", flush=True)
    names = list(dict.fromkeys(r["object"] for r in rows))
    print("\n| object | " + " | ".join(v[0] for v in variants) + " |")
    print("|---|" + "---|" * len(variants))
    for name in names:
        cells = [sum(r["success"] for r in rows if r["object"] == name and r["variant"] == v[0]) for v in variants]
        trials = len([r for r in rows if r["object"] == name and r["variant"] == variants[0][0]])
        print(f"| {name} | " + " | ".join(f"{c}/{trials}" for c in cells) + " |")
    for label, _, _ in variants:
        shares = [statistics.mean(r["success"] for r in rows if r["object"] == n and r["variant"] == label)
                  for n in names]
        print(f"oracle_ceiling_{label}: {100 * statistics.mean(shares):.1f} %")
    print(f"ceiling_study_time: {time.perf_counter() - started:.0f} s")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_csv(args.csv, rows[0], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
