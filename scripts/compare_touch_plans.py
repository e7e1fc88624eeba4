"""Does a code change alter S2's touches? The same touch planning on stored observations, two trees.

    .venv/bin/python scripts/compare_touch_plans.py run --tree /tmp/old --data data/val_mix --scenes 12 \\
        --out out/touches_old.json
    .venv/bin/python scripts/compare_touch_plans.py run --tree . --data data/val_mix --scenes 12 \\
        --out out/touches_new.json
    .venv/bin/python scripts/compare_touch_plans.py compare out/touches_old.json out/touches_new.json

`run` plans, with the code of TREE (a checkout or git worktree, imported in a child process as
`scripts/compare_decisions.py` does it), the first touch of every stored observation of a dataset
as the pipeline's ExplorationSystem does: the GPIS of the camera's points alone
(`dataset.scene_gpis` without the stored contacts), `exploration.plan_touches(..., n=1)` with the
run's seed (`PipelineConfig().exploration`, seed = the scene's seed) and, as its feasibility
check, the pipeline's own: `ArmQueries.touch_refusal` (the controller's motion planning on the
arm of `systems.station.station_kinematics(StationConfig())`, the estimate's keep-out box, the
leading-link check) where TREE has `vhgrasp.robot.arm_queries`, else the controller's
`MotionPlanner.can_execute` on each candidate's `TouchTask`, as such a tree's pipeline asked.
Per scene it records every candidate asked about (its start, direction, the answer, the
refusal's reason and the seconds the answer took) and the accepted touch with the joint targets
of its plan (`MotionPlanner.expand`).

`compare OLD NEW` prints per scene whether the same candidates got the same answers, whether the
same touch was accepted with the same plan, and the totals and the seconds spent on the answers.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from source_trees import comparison_parser, import_tree_packages, run_child, source_tree_problem

FORMAT = "vhgrasp-touch-plans/1"


def run(args: argparse.Namespace) -> int:
    tree, data, out = Path(args.tree).resolve(), Path(args.data).resolve(), Path(args.out).resolve()
    problem = source_tree_problem(tree)
    if problem:
        print(problem, file=sys.stderr)
        return 2
    if not (data / "manifest.json").is_file():
        print(f"{data}: no dataset (manifest.json) there; make one with `vhgrasp generate`", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    code = run_child(__file__, tree, ["--tree", str(tree), "--data", str(data), "--out", str(out),
                                      "--scenes", str(args.scenes)])
    if code == 0:
        print(f"wrote {out}")
    return code


def _child(args: argparse.Namespace) -> int:
    tree = Path(args.tree).resolve()
    if import_tree_packages(tree) is None:
        return 3
    import dataclasses

    from systems.pipeline import PipelineConfig
    from systems.station import StationConfig, station_kinematics
    from vhgrasp.learning.dataset import read_dataset, scene_observed_points
    from vhgrasp.perception.exploration import plan_touches
    from vhgrasp.perception.gpis import Gpis
    from vhgrasp.robot.motion import MotionPlanner

    tables = read_dataset(args.data)
    config = PipelineConfig()
    try:
        from vhgrasp.robot.arm_queries import ArmQueries, touch_task
    except ImportError:  # a tree whose S2 asked the controller's can_execute alone
        from systems.pipeline import touch_task

        planner = MotionPlanner(station_kinematics(StationConfig()))

        def refusal_of(candidate, gpis):
            return None if planner.can_execute(touch_task(candidate, config)) else "unreachable"

        def task_of(candidate, gpis):
            return touch_task(candidate, config)
    else:
        planner = MotionPlanner(station_kinematics(StationConfig()), config.controller)
        arm = ArmQueries(planner, config.exploration.max_travel, config.exploration.mesh_resolution,
                         keep_out_margin=config.keep_out_margin)
        refusal_of = arm.touch_refusal

        def task_of(candidate, gpis):
            return touch_task(candidate, config.exploration.max_travel, arm.keep_out(gpis))
    scenes = []
    for s in range(min(args.scenes, tables.num_scenes)):
        surface, normals, _ = scene_observed_points(tables, s)
        gpis = Gpis.fit(surface, normals, config=tables.gpis_config())
        asked = []

        def feasible(candidate):
            started = time.perf_counter()
            refusal = refusal_of(candidate, gpis)
            asked.append({"start": candidate.start.tolist(), "direction": candidate.direction.tolist(),
                          "feasible": refusal is None, "refusal": refusal,
                          "seconds": time.perf_counter() - started})
            return refusal is None

        exploration = dataclasses.replace(config.exploration, seed=int(tables.scene_seed[s]))
        camera = np.asarray(tables.camera_position[s], float)
        touches = plan_touches(gpis, camera, 1, exploration, feasible=feasible)
        plan = None
        if touches:
            segments = planner.expand(task_of(touches[0], gpis), 0, planner.home)
            plan = [None if seg.q_target is None else np.asarray(seg.q_target).tolist() for seg in segments]
        scenes.append({"object": str(tables.scene_object[s]), "asked": asked,
                       "accepted": touches[0].start.tolist() if touches else None, "plan": plan})
        print(f"{s}: {scenes[-1]['object']}: {len(asked)} asked, {sum(a['feasible'] for a in asked)} feasible, "
              f"{sum(a['seconds'] for a in asked):.1f} s", flush=True)
    Path(args.out).write_text(json.dumps({"format": FORMAT, "tree": str(tree), "scenes": scenes}))
    return 0


def compare(args: argparse.Namespace) -> int:
    old, new = (json.loads(Path(p).read_text()) for p in (args.old, args.new))
    same_answers = same_touch = same_plan = 0
    old_seconds = new_seconds = 0.0
    for i, (a, b) in enumerate(zip(old["scenes"], new["scenes"])):
        answers = [(tuple(x["start"]), x["feasible"]) for x in a["asked"]]
        answers_new = [(tuple(x["start"]), x["feasible"]) for x in b["asked"]]
        touch = a["accepted"] == b["accepted"]
        plan = touch and (a["plan"] is None) == (b["plan"] is None) and (a["plan"] is None or all(
            (p is None) == (q is None) and (p is None or np.allclose(p, q, atol=1e-9))
            for p, q in zip(a["plan"], b["plan"])) and len(a["plan"]) == len(b["plan"]))
        same_answers += answers == answers_new
        same_touch += touch
        same_plan += plan
        seconds = (sum(x["seconds"] for x in a["asked"]), sum(x["seconds"] for x in b["asked"]))
        old_seconds, new_seconds = old_seconds + seconds[0], new_seconds + seconds[1]
        print(f"{i}: {a['object']}: answers {'same' if answers == answers_new else 'DIFFER'}, touch "
              f"{'same' if touch else 'DIFFERS'}, plan {'same' if plan else 'DIFFERS'}; "
              f"{seconds[0]:.1f} s -> {seconds[1]:.1f} s")
    n = min(len(old["scenes"]), len(new["scenes"]))
    print(f"same_answers: {same_answers}/{n}\nsame_touch: {same_touch}/{n}\nsame_plan: {same_plan}/{n}\n"
          f"feasibility_seconds: {old_seconds:.1f} -> {new_seconds:.1f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = comparison_parser(__doc__.split("\n\n")[0], "the first touch's planning on every stored observation",
                               data_default=None, scenes_default=12)
    args = parser.parse_args(argv)
    return {"run": run, "_child": _child, "compare": compare}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
