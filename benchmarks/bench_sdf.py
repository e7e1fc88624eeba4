"""Distance fields per observation: what the planners, the baseline and the labels build.

    .venv/bin/python benchmarks/bench_sdf.py [--against REF] [--rounds 3] [--objects N]

For each of N objects of `../shared/objects` (or procedural ones where the folder is
absent), one observation's fields: the GPIS estimate of a one-sided view (the planners'
4 mm grid, the skeleton's remesh grid, the baseline's and the estimate check's 2 mm grid)
and the true mesh's 2 mm grid (the ground-truth labels). `--against REF` (a git ref, e.g.
the commit before a change) builds the same fields with that code in a worktree, in
alternating child processes of one process per round, and prints the ratio of the medians
and the largest difference between the two codes' values in the band (within five grid
steps of the surface, where contacts are decided), where both are compared with libigl's
exact signed distance.

Lines: `sdf_fields_per_observation: <median> s`, with --against also
`sdf_fields_per_observation_<ref>: <median> s`, `sdf_fields_speedup: <x> x`,
`sdf_band_error_max: <mm> mm` (this code) and `sdf_band_error_max_<ref>: <mm> mm`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("drill", "ele-YcbMustardBottle", "ele-YcbHammer-vhacd", "cylinder", "ele-YcbBanana", "spray_bottle",
         "cob-pringles", "box")


def _child(count: int, out: str) -> None:
    """Build the fields of `count` observations with the code on sys.path; write times and
    band errors as JSON (run with the tree to measure as the working directory)."""
    import time

    # The project is installed in editable mode: its import hook would load this checkout's
    # vhgrasp whatever PYTHONPATH says; drop it so that the tree being measured is imported.
    sys.meta_path[:] = [finder for finder in sys.meta_path if "editable" not in type(finder).__module__.lower()
                        and "editable" not in getattr(finder, "__name__", "").lower()]
    sys.path.insert(0, os.getcwd())
    import igl
    import numpy as np

    try:
        from vhgrasp.grasping.sdf import ObjectSdf
    except ImportError:  # code from before vhgrasp/grasping/sdf.py
        from vhgrasp.robot.hand import ObjectSdf
    from vhgrasp.geometry import visible_surface_samples
    from vhgrasp.perception.gpis import Gpis
    from vhgrasp.scene.objects import ObjectLibrary

    folder = ROOT.parent / "shared" / "objects"
    library = ObjectLibrary(folder if folder.is_dir() else None)
    names = [n for n in NAMES if n in library.names()][:count]
    times, errors = [], []
    for name in names:
        truth = library.load(name).mesh
        points, normals = visible_surface_samples(truth, truth.bounds.mean(axis=0) + [-0.6, 0.0, 0.4], 100,
                                                  noise=0.001, seed=0)
        estimate = Gpis.fit(points, normals).surface_mesh(48)
        diagonal = float(np.linalg.norm(estimate.extents))
        remesh = float(np.clip(diagonal / 30, 0.003, 0.01))
        jobs = [(estimate, 0.004, 0.015), (estimate, remesh, max(0.015, 2 * remesh)), (estimate, 0.002, 0.015),
                (truth, 0.002, 0.015)]
        import vhgrasp

        assert Path(vhgrasp.__file__).resolve().is_relative_to(Path.cwd().resolve()), vhgrasp.__file__
        start = time.perf_counter()
        fields = [ObjectSdf.from_mesh(mesh, spacing=h, margin=m, cache=False) for mesh, h, m in jobs]
        times.append(time.perf_counter() - start)
        for (mesh, h, _), field in zip(jobs, fields):
            axes = [field.origin[i] + h * np.arange(field.shape[i]) for i in range(3)]
            nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            exact, *_ = igl.signed_distance(nodes, np.asarray(mesh.vertices, float), np.asarray(mesh.faces),
                                            igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
            band = np.abs(exact) <= 5 * h
            errors.append(float(np.abs(field.values.reshape(-1)[band] - exact[band]).max()))
    Path(out).write_text(json.dumps({"names": names, "times": times, "band_errors": errors}))


def _run(tree: Path, count: int) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
        out = handle.name
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(count), out], cwd=tree, env=env,
                   check=True)
    result = json.loads(Path(out).read_text())
    os.unlink(out)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", help="a git ref to compare with (built in a temporary worktree)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(int(args.child[0]), args.child[1])
        return
    trees = {"current": ROOT}
    worktree = None
    if args.against:
        worktree = Path(tempfile.mkdtemp(prefix="vhgrasp_bench_")) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree), args.against],
                       check=True, capture_output=True)
        trees[args.against] = worktree
    try:
        runs = {label: [] for label in trees}
        for _ in range(args.rounds):  # alternating: both codes see the same machine load
            for label, tree in trees.items():
                runs[label].append(_run(tree, args.objects))
    finally:
        if worktree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(worktree)], check=True)
    medians = {label: statistics.median(t for run in results for t in run["times"]) for label, results in runs.items()}
    band = {label: max(e for run in results for e in run["band_errors"]) for label, results in runs.items()}
    print(f"sdf_objects: {', '.join(runs['current'][0]['names'])}")
    print(f"sdf_fields_per_observation: {medians['current']:.3f} s")
    print(f"sdf_band_error_max: {band['current'] * 1000:.4f} mm")
    if args.against:
        ref = args.against
        print(f"sdf_fields_per_observation_{ref}: {medians[ref]:.3f} s")
        print(f"sdf_band_error_max_{ref}: {band[ref] * 1000:.3f} mm")
        print(f"sdf_fields_speedup: {medians[ref] / medians['current']:.1f} x")


if __name__ == "__main__":
    main()
