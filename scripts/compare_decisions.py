"""Does a code change alter the grasp decision? The same decision on stored observations, two trees.

    .venv/bin/python scripts/compare_decisions.py run --tree /tmp/old --data data/observations_val24 \\
        --out out/decisions_old.json
    .venv/bin/python scripts/compare_decisions.py run --tree . --data data/observations_val24 \\
        --out out/decisions_new.json
    .venv/bin/python scripts/compare_decisions.py compare out/decisions_old.json out/decisions_new.json

`run` makes, with the code of the source tree TREE (a checkout or git worktree), the decision of
`vhgrasp evaluate` on every stored observation of a dataset (`vhgrasp generate`'s folder) and
writes it as plain JSON. It runs in a child process with PYTHONPATH=TREE and cwd=TREE, so that
TREE's own `vhgrasp` and `systems` are imported (the child checks `vhgrasp.__file__`), with this
script's Python (the venv; the trees share its packages). Per scene, the decision of
`vhgrasp evaluate` (`evaluate._prepare` and `_one_observation`): where the tree has the one
composition of the decision (`vhgrasp.grasping.decision`), its `plan_grasps_on` with the evaluation's
planning settings (`evaluate.evaluation_planning`) and a `GraspDecision` of the two scorers;
for an older tree, its stages composed as its evaluation composed them:

* S3: the GPIS fitted on the stored points (`dataset.scene_gpis`), its 0-level mesh at the
  evaluation's resolution (`EvaluationConfig().mesh_resolution`);
* S4 + S5: `filtering.plan_and_filter(mesh, FilterConfig(reachability="none"), seed=scene seed)` where
  the tree has it, else `plan_grasps(mesh, seed=scene seed)` then `filter_hypotheses(...)`;
* S6: the shipped network (`scorer.DnnScorer()`, `score_poses`) and the baseline
  (`baseline.baseline_scores(kept, mesh)`);
* S7: `selection.select_best(scores, reachable, EvaluationConfig().top_k_reachability)` with the
  arm's IK at the station (`filtering.within_reach` + `filtering.ik_reachable`,
  `systems.station.station_kinematics(StationConfig())`, built once; answers shared by the scorers);
* the ground truth of each selection (`evaluate.judge_selection`'s recipe): P_G under
  `EvaluationConfig().ground_truth` with rng ``default_rng([scene seed, touches, 99])`` on the TRUE
  mesh's distance field (`ObjectSdf.from_mesh(truth)`); the true mesh is rebuilt as
  `apps.scenes.ReplanScene` does: the variant's mesh at the scene's nominal resting pose.

The JSON holds per scene the object, the counts of hypotheses and of those kept by S5, the
kept poses and both scorers' scores, and per scorer the selected index, its pose (4x4), its
network and baseline score, the IK answers asked for and the P_G / free share. The P_G is each
tree's own ground truth (its own ObjectSdf), so the same grasp may get a slightly different P_G
where the distance field changed: `compare` reports that separately.

`compare OLD NEW` prints per scene and scorer whether the same grasp was selected (poses equal
within 1e-9), both P_G, and the totals `same_selection`, `max_p_g_difference`,
`hypotheses_count_changed`; for a differing selection whether the hypothesis sets differ
(count or poses) and where OLD's selection ranks in NEW's scores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from source_trees import comparison_parser, import_tree_packages, run_child, source_tree_problem

SCORERS = ("dnn", "baseline")
POSE_TOLERANCE = 1e-9
NEAR_MM, NEAR_DEG = 0.1, 0.1  # "practically the same grasp" (the ground truth perturbs by 5 mm, 2.5 deg)
FORMAT = "vhgrasp-decisions/1"


# ---------------------------------------------------------------------------------------
# run: the parent starts the child in the tree


def _git(tree: Path, *args: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True,
                              timeout=30).stdout.rstrip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run(args: argparse.Namespace) -> int:
    tree = Path(args.tree).resolve()
    data = Path(args.data).resolve()
    out = Path(args.out).resolve()
    problem = source_tree_problem(tree)
    if problem:
        print(problem, file=sys.stderr)
        return 2
    if not (data / "manifest.json").is_file():
        print(f"{data}: no dataset (manifest.json) there; make it with, e.g.\n"
              "  .venv/bin/vhgrasp generate --split validation --scenes 24 --scenes-per-variant 1 --seed 17 "
              "--max-samples-per-scene 1 --out data/observations_val24", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    arguments = ["--tree", str(tree), "--data", str(data), "--out", str(out)]
    if args.scenes is not None:
        arguments += ["--scenes", str(args.scenes)]
    arguments += ["--precision", args.precision]
    started = time.perf_counter()
    code = run_child(__file__, tree, arguments)
    if code == 0:
        print(f"wrote {out} ({time.perf_counter() - started:.0f} s)")
    return code


# ---------------------------------------------------------------------------------------
# _child: the decision, with the tree's code (imports only here)


def _child(args: argparse.Namespace) -> int:
    tree = Path(args.tree).resolve()
    # What the tree is as its modules are imported (a tree being worked on may move during the run).
    git_head = _git(tree, "rev-parse", "HEAD")
    git_dirty = _git(tree, "status", "--porcelain", "--untracked-files=no").splitlines()
    packages = import_tree_packages(tree)
    if packages is None:
        return 3
    vhgrasp, systems = packages

    import dataclasses

    try:
        from apps.scenes import DEFAULT_SETTINGS, scene_station_config
    except ModuleNotFoundError as missing:  # a tree from before apps/: the scenes were systems/scenes.py
        if missing.name != "apps":
            raise
        from systems.scenes import DEFAULT_SETTINGS, scene_station_config
    from systems.station import StationConfig, station_kinematics
    from vhgrasp.learning.dataset import read_dataset, scene_gpis, source_scene_specs
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.learning.scorer import DnnScorer
    try:
        from vhgrasp.grasping.ground_truth import grasp_quality_details
    except ImportError:  # a tree from before vhgrasp/grasping/ground_truth.py
        from vhgrasp.robot.hand import grasp_quality_details
    from vhgrasp.scene.objects import ObjectLibrary, resting_pose
    from vhgrasp.grasping.planners import stack_poses

    try:
        from vhgrasp.grasping.sdf import ObjectSdf
    except ImportError:  # before vhgrasp/grasping/sdf.py: in vhgrasp.robot.hand
        from vhgrasp.robot.hand import ObjectSdf

    tables = read_dataset(args.data)
    specs = {spec.index: spec for spec in source_scene_specs(tables)}
    jitter = tables.manifest.get("scene_settings", {}).get("xy_jitter", DEFAULT_SETTINGS.xy_jitter)
    settings = dataclasses.replace(DEFAULT_SETTINGS, xy_jitter=float(jitter))
    config = EvaluationConfig()
    # The network's precision: a tree whose DnnScorer has no such setting runs it as it always did.
    dnn = DnnScorer() if args.precision == "auto" else DnnScorer(precision=args.precision)
    kinematics = station_kinematics(StationConfig())
    decide = _decision_of_the_tree(config, dnn, kinematics)
    rows = range(tables.num_scenes) if args.scenes is None else range(min(args.scenes, tables.num_scenes))
    scenes = []
    for row in rows:
        started = time.perf_counter()
        spec = specs[int(tables.scene_index[row])]
        seed, touches = int(tables.scene_seed[row]), int(tables.scene_touches[row])
        scene = {"row": int(row), "scene_index": int(spec.index), "object": spec.object_name,
                 "object_seed": int(spec.object_seed), "seed": seed, "touches": touches}
        scenes.append(scene)
        timings = scene["seconds"] = {}

        def timed(name, function):
            start = time.perf_counter()
            value = function()
            timings[name] = time.perf_counter() - start
            return value

        try:
            gpis = timed("gpis_fit", lambda: scene_gpis(tables, row))
            mesh = timed("mesh", lambda: gpis.surface_mesh(config.mesh_resolution))
            planned, kept, scores, reasons, choices = decide(gpis, mesh, seed, timed)
        except ValueError as error:
            scene["reason"] = f"{type(error).__name__}: {str(error)[:200]}"
            print(f"scene {spec.index} {spec.object_name}: {scene['reason']}", flush=True)
            continue
        poses = stack_poses(kept) if kept else np.zeros((0, 4, 4))
        scene.update(hypotheses=planned, kept=len(kept), kept_poses=poses.tolist(),
                     kept_planners=[str(h.planner) for h in kept])
        for scorer in SCORERS:
            scene[f"{scorer}_scores"] = scores[scorer].tolist() if scorer in scores else None
            if scorer in reasons:
                scene[f"{scorer}_reason"] = reasons[scorer]

        # The true mesh as apps.scenes.ReplanScene rebuilds it: the variant at its nominal resting pose.
        rng = np.random.default_rng(spec.seed)
        station = scene_station_config(spec, rng, settings)
        variant = ObjectLibrary(spec.objects_dir).load(spec.object_name, seed=int(spec.object_seed))
        X_WO = resting_pose(variant, xy=station.object_xy, yaw=station.object_yaw, clearance=0.0).GetAsMatrix4()
        truth = variant.mesh.copy().apply_transform(X_WO)
        truth_sdf = None

        scene["selection"] = {}
        for scorer in SCORERS:
            if scorer not in scores:
                scene["selection"][scorer] = {"reason": reasons[scorer]}
                continue
            choice = dict(choices[scorer])
            index = choice["index"]
            if index is not None:
                if truth_sdf is None:
                    truth_sdf = timed("truth_sdf", lambda: ObjectSdf.from_mesh(truth, cache=False))
                judge_rng = np.random.default_rng([seed, touches, 99])
                p_g, free = grasp_quality_details(poses[index][None], truth_sdf, judge_rng,
                                                  uncertainty=config.ground_truth)
                choice.update(pose=poses[index].tolist(), planner=str(kept[index].planner),
                              dnn_score=float(scores["dnn"][index]) if "dnn" in scores else None,
                              baseline_score=float(scores["baseline"][index]) if "baseline" in scores else None,
                              p_g=float(p_g[0]), free_share=float(free[0]))
            scene["selection"][scorer] = choice
        timings["total"] = time.perf_counter() - started
        print(f"scene {spec.index} {spec.object_name}: {planned} hypotheses, {len(kept)} kept; " + ", ".join(
            f"{s} #{c.get('index')} P_G {c.get('p_g', float('nan')):.3f}" for s, c in scene["selection"].items())
              + f" ({timings['total']:.1f} s)", flush=True)

    foreign = _foreign_modules(tree)
    if foreign:
        print(f"modules from outside {tree} were imported: {', '.join(foreign[:10])}; refusing", file=sys.stderr)
        return 3
    result = {
        "format": FORMAT,
        "tree": str(tree),
        "git_head": git_head,
        "git_dirty": git_dirty,
        "git_head_at_end": _git(tree, "rev-parse", "HEAD"),
        "vhgrasp_file": str(Path(vhgrasp.__file__).resolve()),
        "systems_file": str(Path(systems.__file__).resolve()),
        "object_sdf": f"{ObjectSdf.__module__}.{ObjectSdf.__qualname__}",
        "data": str(Path(args.data).resolve()),
        "checkpoint": str(dnn.checkpoint),
        "mesh_resolution": config.mesh_resolution,
        "top_k_reachability": config.top_k_reachability,
        "ground_truth": repr(config.ground_truth),
        "scenes": scenes,
    }
    out = Path(args.out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=1, allow_nan=True))
    os.replace(tmp, out)
    return 0


def _decision_of_the_tree(config, dnn, kinematics):
    """The decision of one scene with the tree's code, ``decide(gpis, mesh, seed, timed)`` ->
    (hypotheses planned, kept hypotheses, {scorer: scores}, {scorer: failure}, {scorer: choice});
    a choice is the selected index, how many were checked, the IK answers asked ([index,
    answer] in asking order) and the reason when none was selected. The IK answers are shared
    by the scorers. With the tree's `vhgrasp.grasping.decision` where it has one, else composed here
    from the tree's stages (`_decision_composed_here`)."""
    try:
        from vhgrasp.grasping.decision import GraspDecision, baseline_scores_or_failure, plan_grasps_on
        from vhgrasp.evaluation.evaluate import evaluation_planning
    except ImportError:  # a tree without the one composition of the decision
        return _decision_composed_here(config, dnn, kinematics)
    from vhgrasp.grasping.filtering import ik_reachability

    def decide(gpis, mesh, seed, timed):
        reachable = ik_reachability(kinematics)  # the station's arm, this scene's answers remembered per pose
        planned = timed("plan", lambda: plan_grasps_on(gpis, evaluation_planning(config, seed), mesh=mesh))
        given = {}
        if planned.hypotheses:
            given["baseline"] = timed("baseline_score", lambda: baseline_scores_or_failure(planned))
        decision = GraspDecision(planned, gpis, dnn=dnn, scores=given, eligible=reachable,
                                 max_examined=config.top_k_reachability, eligible_means="reachable")
        try:
            timed("dnn_score", lambda: decision.scores("dnn"))
        except ValueError:  # the decision keeps the failure, as evaluate does
            pass
        scores, reasons, choices = {}, {}, {}
        for scorer in SCORERS:
            decided = timed(f"{scorer}_select", lambda: decision.decide(scorer))
            if decided.failure is not None:
                reasons[scorer] = decided.failure
                continue
            scores[scorer] = decided.scores
            choices[scorer] = {"index": decided.selected, "checked": int(decided.examined),
                               "ik_asked": [[int(i), bool(ok)] for i, ok in decided.eligible_answers]}
            if decided.selected is None:
                choices[scorer]["reason"] = decided.reason
        return planned.report.total, planned.hypotheses, scores, reasons, choices

    return decide


def _decision_composed_here(config, dnn, kinematics):
    """`_decision_of_the_tree` for a tree without `vhgrasp.grasping.decision`: its stages composed as
    its `evaluate._prepare` and `_one_observation` composed them (S4 + S5 in one call where the
    tree has `plan_and_filter`, else the planners then the filter)."""
    from vhgrasp.grasping.baseline import baseline_scores
    from vhgrasp.grasping.filtering import FilterConfig, filter_hypotheses, ik_reachable, within_reach
    from vhgrasp.grasping.planners import plan_grasps, stack_poses
    from vhgrasp.grasping.selection import select_best
    try:
        from vhgrasp.grasping.filtering import plan_and_filter
    except ImportError:  # a tree from before the one S4 + S5 composition
        plan_and_filter = None

    reach: dict[int, bool] = {}  # one scene's IK answers, shared by the scorers

    def decide(gpis, mesh, seed, timed):
        reach.clear()
        if plan_and_filter is not None:  # S4 + S5 as one call, the direction rule inside S4
            kept, report = timed("plan", lambda: plan_and_filter(mesh, FilterConfig(reachability="none"), seed=seed))
            planned = report.total
        else:
            hypotheses = timed("plan", lambda: plan_grasps(mesh, seed=seed))
            kept, _ = timed("filter", lambda: filter_hypotheses(hypotheses, FilterConfig(reachability="none")))
            planned = len(hypotheses)
        poses = stack_poses(kept) if kept else np.zeros((0, 4, 4))
        scores, reasons, choices = {}, {}, {}
        for scorer, function in (("dnn", lambda: dnn.score_poses(gpis, poses)),
                                 ("baseline", lambda: baseline_scores(kept, mesh))):
            try:
                scores[scorer] = np.asarray(timed(f"{scorer}_score", function), float) if kept else np.zeros(0)
            except ValueError as error:  # this scorer failed on this scene, as in evaluate
                reasons[scorer] = f"{type(error).__name__}: {str(error)[:200]}"

        def reachable(index: int) -> bool:
            if index not in reach:
                X = poses[index]
                reach[index] = bool(within_reach(kinematics, X)[0]) and bool(ik_reachable(kinematics, X))
            return reach[index]

        for scorer in SCORERS:
            if scorer not in scores:
                continue
            asked: dict[int, bool] = {}

            def reachable_for_scorer(index: int) -> bool:
                asked[index] = reachable(index)
                return asked[index]

            index, checked = timed(f"{scorer}_select", lambda: select_best(scores[scorer], reachable_for_scorer,
                                                                           config.top_k_reachability))
            choices[scorer] = {"index": index, "checked": int(checked),
                               "ik_asked": [[int(i), bool(ok)] for i, ok in asked.items()]}
            if index is None:
                choices[scorer]["reason"] = f"none of the best {checked} candidates is reachable"
        return planned, kept, scores, reasons, choices

    return decide


def _foreign_modules(tree: Path) -> list[str]:
    """The loaded vhgrasp / systems modules whose file lies outside `tree`."""
    foreign = []
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] in ("vhgrasp", "systems") and getattr(module, "__file__", None):
            if tree not in Path(module.__file__).resolve().parents:
                foreign.append(f"{name} ({module.__file__})")
    return sorted(foreign)


# ---------------------------------------------------------------------------------------
# compare


def _same_pose(a, b) -> bool:
    return a is not None and b is not None and float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) <= POSE_TOLERANCE


def _score_rank(scores: np.ndarray, index: int) -> int:
    """1-based rank of `index` in S7's order (descending score, ties to the lower index, NaN last)."""
    order = np.lexsort((np.arange(scores.size), -np.nan_to_num(scores, nan=-np.inf)))
    return int(np.flatnonzero(order == index)[0]) + 1


def _pose_gap(X: np.ndarray, Y: np.ndarray) -> tuple[float, float]:
    """Translation [mm] and rotation [deg] between two poses."""
    R = X[:3, :3].T @ Y[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(X[:3, 3] - Y[:3, 3]) * 1e3), float(angle)


def _fmt(value) -> str:
    return "-" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{value:.4f}"


def compare(args: argparse.Namespace) -> int:
    old_run, new_run = (json.loads(Path(p).read_text()) for p in (args.old, args.new))
    print(f"old: {old_run['tree']} {old_run.get('git_head', '')[:7]}"
          f"{' (dirty)' if old_run.get('git_dirty') else ''} ({old_run['object_sdf']})")
    print(f"new: {new_run['tree']} {new_run.get('git_head', '')[:7]}"
          f"{' (dirty)' if new_run.get('git_dirty') else ''} ({new_run['object_sdf']})")
    new_scenes = {s["scene_index"]: s for s in new_run["scenes"]}
    same = near = total = count_changed = kept_changed = kept_poses_changed = 0
    max_diff, max_diff_same, max_diff_where = 0.0, 0.0, ""
    missing = []
    for old in old_run["scenes"]:
        new = new_scenes.get(old["scene_index"])
        label = f"scene {old['scene_index']} {old['object']}"
        if new is None:
            missing.append(label)
            continue
        if "reason" in old or "reason" in new:
            print(f"{label}: old {old.get('reason', 'ok')} / new {new.get('reason', 'ok')}")
            continue
        old_poses = np.asarray(old["kept_poses"], float).reshape(-1, 4, 4)
        new_poses = np.asarray(new["kept_poses"], float).reshape(-1, 4, 4)
        counts_differ = old["hypotheses"] != new["hypotheses"]
        kept_differ = old["kept"] != new["kept"]
        poses_differ = kept_differ or (len(old_poses) > 0 and
                                       float(np.max(np.abs(old_poses - new_poses))) > POSE_TOLERANCE)
        count_changed += counts_differ
        kept_changed += kept_differ
        kept_poses_changed += poses_differ
        for scorer in SCORERS:
            a, b = old["selection"][scorer], new["selection"][scorer]
            total += 1
            if a.get("index") is None or b.get("index") is None:
                print(f"{label} {scorer}: old {a.get('reason', '#' + str(a.get('index')))} / "
                      f"new {b.get('reason', '#' + str(b.get('index')))}")
                same += a.get("index") is None and b.get("index") is None
                near += a.get("index") is None and b.get("index") is None
                continue
            is_same = _same_pose(a["pose"], b["pose"])
            same += is_same
            near += is_same
            diff = abs(a["p_g"] - b["p_g"])
            if diff > max_diff:
                max_diff, max_diff_where = diff, f"{label} {scorer}"
            if is_same:
                max_diff_same = max(max_diff_same, diff)
            line = (f"{label} {scorer}: {'same' if is_same else 'DIFFERENT'} (old #{a['index']} new #{b['index']}) "
                    f"P_G old {a['p_g']:.3f} new {b['p_g']:.3f}")
            if not is_same:
                sets = []
                if counts_differ:
                    sets.append(f"hypotheses {old['hypotheses']} -> {new['hypotheses']}")
                if kept_differ:
                    sets.append(f"kept {old['kept']} -> {new['kept']}")
                elif poses_differ:
                    sets.append("kept poses differ")
                line += "; hypothesis sets " + ("differ (" + ", ".join(sets) + ")" if sets else "identical")
                new_scores = new.get(f"{scorer}_scores")
                old_X = np.asarray(a["pose"])
                gaps = np.max(np.abs(new_poses - old_X[None]), axis=(1, 2)) if len(new_poses) else np.zeros(0)
                match = np.flatnonzero(gaps <= POSE_TOLERANCE)
                if new_scores is not None and len(match):
                    j = int(match[0])
                    scores = np.asarray(new_scores, float)
                    line += (f"; old selection is new #{j}, rank {_score_rank(scores, j)} of {len(scores)} in new "
                             f"{scorer} scores (new score {_fmt(scores[j])} vs selected {_fmt(scores[b['index']])}; "
                             f"old score {_fmt(a[scorer + '_score'])})")
                    ik = dict((int(i), ok) for i, ok in b.get("ik_asked", []))
                    if j in ik:
                        line += f"; new IK said {'reachable' if ik[j] else 'unreachable'}"
                elif len(new_poses):
                    k = int(np.argmin(gaps))
                    mm, deg = _pose_gap(old_X, new_poses[k])
                    line += f"; old selection is not among new hypotheses (nearest new #{k}: {mm:.3f} mm, {deg:.3f} deg"
                    if new_scores is not None:
                        scores = np.asarray(new_scores, float)
                        line += f", rank {_score_rank(scores, k)} of {len(scores)} in new {scorer} scores"
                    line += ")"
                mm, deg = _pose_gap(old_X, np.asarray(b["pose"]))
                line += f"; the two selections are {mm:.3f} mm, {deg:.3f} deg apart"
                if mm <= NEAR_MM and deg <= NEAR_DEG:
                    near += 1
            print(line)
    print(f"same_selection: {same}/{total}")
    print(f"near_same_selection: {near}/{total} (within {NEAR_MM} mm and {NEAR_DEG} deg)")
    print(f"max_p_g_difference: {max_diff:.4f}" + (f" ({max_diff_where})" if max_diff_where else ""))
    print(f"max_p_g_difference_same_selection: {max_diff_same:.4f}")
    print(f"hypotheses_count_changed: {count_changed}")
    print(f"kept_count_changed: {kept_changed}")
    print(f"kept_poses_changed: {kept_poses_changed}")
    if missing:
        print(f"missing_in_new: {len(missing)} ({', '.join(missing)})")
    return 0


def main(argv: list[str] | None = None) -> int:
    def precision_option(sub) -> None:
        sub.add_argument("--precision", choices=("auto", "float32", "bfloat16"), default="auto",
                         help="the network's (DnnScorer's; default auto: float32 on a CPU without AMX)")

    parser = comparison_parser(__doc__.splitlines()[0], "the decision on every stored observation",
                               data_default="data/observations_val24", scenes_default=None,
                               add_options=precision_option)
    args = parser.parse_args(argv)
    return {"run": run, "_child": _child, "compare": compare}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
