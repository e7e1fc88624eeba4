"""Sight to selected grasp: one grasp decision on a stored observation (issue 17).

    .venv/bin/python benchmarks/bench_decision.py [--data data/observations_val24] [--scenes N]

What `vhgrasp evaluate` does with one observation between the camera/touch points and the
selected grasp (`evaluate._prepare` and `_one_observation`: `vhgrasp.grasping.decision`), on the stored
observations of a `vhgrasp generate` folder (`dataset.scene_observed_points`: one scene per object):

* `decision_gpis_fit`: S3, the GPIS fitted on the stored points (`dataset.scene_gpis`);
* `decision_mesh`: its 0-level mesh at the evaluation's resolution (`EvaluationConfig().mesh_resolution`);
* `decision_plan`: S4 and S5's cheap rules, `decision.plan_grasps_on` with the evaluation's planning
  settings (`evaluate.evaluation_planning`: both planners, the direction rule on their start poses,
  the mesh's distance grid included);
* `decision_dnn_score`: S6, the shipped network (`scorer.DnnScorer()`, `GraspDecision.scores("dnn")`:
  features + network);
* `decision_baseline_score`: S6, the baseline (`decision.baseline_scores_or_failure`: the estimate's 2 mm
  grid and the hand closed on it);
* `decision_select_dnn` / `decision_select_baseline`: S7, `GraspDecision.decide` on those scores with the
  arm's IK asked lazily in score order (`filtering.ik_reachability` on
  `systems.station.station_kinematics(StationConfig())`, the arm kept clear of the table; each decision asks
  its own questions);
* `decision_dnn_median` / `decision_baseline_median`: the whole decision with that scorer, the median of the
  per-observation sums (S3..S5, the scorer, its S7);
* `decision_dnn_score_bfloat16`: S6 with the network in bfloat16 (`DnnScorer(precision="bfloat16")`), timed
  on the same observations alternately before and after the float32 one; `decision_dnn_score_bfloat16_ratio`
  the median of the per-observation ratios bfloat16 / float32, and `decision_dnn_bfloat16_p_g_difference`
  the largest |P_G| change (what it changes of the decisions: `scripts/compare_decisions.py run
  --precision bfloat16`); timed only where the CPU computes bfloat16 natively (oneDNN's check:
  AVX512-BF16 or AMX); elsewhere it is emulated, about 19 x slower than float32 (AMD EPYC with
  AVX2), and `decision_dnn_score_bfloat16: skipped` says so;
* with `--candidate CHECKPOINT` (another network, e.g. one of `scripts/network_study.sh`):
  `decision_candidate_score` its S6, alternated with the shipped network's in the same way,
  `decision_candidate_score_ratio` the median per-observation ratio candidate / shipped,
  `decision_candidate_median` its whole decision (S3..S5, its S6, its S7) and
  `decision_candidate_same_selection` the observations where both networks' S7 select the same
  grasp (which of the two selects better is the fc evaluation's question: `vhgrasp evaluate
  --checkpoint`).

Built once outside the timing, as a running system holds them: the network (loaded checkpoint) and the
arm's kinematics. Before the timing one decision runs untimed (numba compiles or loads its cache, lazy
imports, the hand's geometry): on the first observation's points moved by 1 mm, so that no timed
observation finds its mesh's distance grids in `ObjectSdf`'s per-mesh cache. Each timed observation
runs once: the figures are medians over observations of different objects, not over repeats.

Prints `name: value unit` lines.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

GENERATE = (".venv/bin/vhgrasp generate --split validation --scenes 24 --scenes-per-variant 1 --seed 17 "
            "--max-samples-per-scene 1 --out data/observations_val24")
WARM_UP_SHIFT = np.array([0.001, 0.001, 0.0])  # [m]
STAGES = ("gpis_fit", "mesh", "plan", "dnn_score", "baseline_score", "select_dnn", "select_baseline")


def _fit_gpis(tables, row: int, shift: np.ndarray | None):
    from vhgrasp.learning.dataset import scene_gpis, scene_observed_points
    from vhgrasp.perception.gpis import Gpis, GpisDataWarning

    if shift is None:
        return scene_gpis(tables, row)
    surface, normals, contacts = scene_observed_points(tables, row)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GpisDataWarning)  # as scene_gpis
        return Gpis.fit(surface + shift, normals, contacts=contacts + shift, config=tables.gpis_config())


def native_bfloat16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX512-BF16, AMX), not emulated."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def decide(tables, row: int, dnn, kinematics, config, shift: np.ndarray | None = None, dnn_bf16=None,
           candidate=None) -> dict:
    """One observation's decision with both scorers: seconds per stage, counts, selections."""
    from vhgrasp.grasping.decision import GraspDecision, baseline_scores_or_failure, plan_grasps_on
    from vhgrasp.evaluation.evaluate import evaluation_planning
    from vhgrasp.grasping.filtering import ik_reachability

    seconds: dict[str, float] = {}

    def timed(stage, function):
        start = time.perf_counter()
        value = function()
        seconds[stage] = time.perf_counter() - start
        return value

    seed = int(tables.scene_seed[row])
    gpis = timed("gpis_fit", lambda: _fit_gpis(tables, row, shift))
    mesh = timed("mesh", lambda: gpis.surface_mesh(config.mesh_resolution))
    planned = timed("plan", lambda: plan_grasps_on(gpis, evaluation_planning(config, seed), mesh=mesh))
    scoring = GraspDecision(planned, gpis, dnn=dnn)
    # The other S6 networks (bfloat16, a candidate), timed before the shipped one on odd rows
    # and after it on even ones.
    alternatives = {stage: network for stage, network in (("dnn_score_bfloat16", dnn_bf16), ("candidate_score", candidate))
                    if network is not None and planned.hypotheses}
    alternative_scores = {}

    def score_alternatives():
        for stage, network in alternatives.items():
            alternative_scores[stage] = timed(stage, lambda: network.score_poses(gpis, planned.poses))

    if row % 2:
        score_alternatives()
    scores = {"dnn": timed("dnn_score", lambda: scoring.scores("dnn")),
              "baseline": timed("baseline_score", lambda: baseline_scores_or_failure(planned))
              if planned.hypotheses else np.zeros(0)}
    if not row % 2:
        score_alternatives()
    low_precision = alternative_scores.get("dnn_score_bfloat16")
    other = alternative_scores.get("candidate_score")
    difference = float(np.max(np.abs(low_precision - scores["dnn"]))) if low_precision is not None else 0.0
    selected, asked = {}, {}
    if candidate is not None:
        # Its S7 with the candidate's scores in the dnn slot (decide() knows the scorers by name).
        decision = GraspDecision(planned, gpis, scores={**scores, "dnn": other if other is not None else np.zeros(0)},
                                 eligible=ik_reachability(kinematics), max_examined=config.top_k_reachability)
        decided = timed("select_candidate", lambda: decision.decide("dnn"))
        selected["candidate"] = decided.selected
    for scorer in ("dnn", "baseline"):
        # Each scorer's S7 with IK answers of its own: its time is what it costs alone.
        decision = GraspDecision(planned, gpis, scores=scores, eligible=ik_reachability(kinematics),
                                 max_examined=config.top_k_reachability)
        decided = timed(f"select_{scorer}", lambda: decision.decide(scorer))
        selected[scorer], asked[scorer] = decided.selected, len(decided.eligible_answers)
    return {"seconds": seconds, "hypotheses": planned.report.total, "kept": len(planned.hypotheses),
            "selected": selected, "ik_asked": asked, "bfloat16_difference": difference}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/observations_val24"),
                        help="a `vhgrasp generate` folder of stored observations")
    parser.add_argument("--scenes", type=int, default=None, help="time the first N observations (default all)")
    parser.add_argument("--candidate", type=Path, default=None,
                        help="a scorer checkpoint whose decision is timed beside the shipped network's")
    args = parser.parse_args(argv)
    if not (args.data / "manifest.json").is_file():
        print(f"{args.data}: no stored observations; make them with\n  {GENERATE}", file=sys.stderr)
        return 2
    if args.scenes is not None and args.scenes < 1:
        print(f"--scenes must be >= 1, got {args.scenes}", file=sys.stderr)
        return 2

    from systems.station import StationConfig, station_kinematics
    from vhgrasp.learning.dataset import read_dataset
    from vhgrasp.evaluation.evaluate import EvaluationConfig
    from vhgrasp.learning.scorer import DnnScorer

    tables = read_dataset(args.data)
    rows = list(range(tables.num_scenes))[:args.scenes]
    if not rows:
        print(f"{args.data}: no scenes", file=sys.stderr)
        return 2
    if len(rows) < 10:
        print(f"note: {len(rows)} observations (fewer than 10)", file=sys.stderr)
    config = EvaluationConfig()
    dnn = DnnScorer()
    dnn_bf16 = DnnScorer(precision="bfloat16") if native_bfloat16() else None
    candidate = None
    if args.candidate is not None:
        try:
            candidate = DnnScorer(args.candidate)
        except (OSError, ValueError) as error:
            print(f"--candidate {args.candidate}: {error}", file=sys.stderr)
            return 2
    kinematics = station_kinematics(StationConfig())
    decide(tables, rows[0], dnn, kinematics, config, shift=WARM_UP_SHIFT, dnn_bf16=dnn_bf16,
           candidate=candidate)  # untimed warm-up

    results = [decide(tables, row, dnn, kinematics, config, dnn_bf16=dnn_bf16, candidate=candidate)
               for row in rows]
    objects = {str(tables.scene_object[row]) for row in rows}
    per_stage = {stage: [r["seconds"][stage] for r in results] for stage in STAGES}
    common = [sum(r["seconds"][s] for s in ("gpis_fit", "mesh", "plan")) for r in results]
    dnn_total = [c + r["seconds"]["dnn_score"] + r["seconds"]["select_dnn"] for c, r in zip(common, results)]
    baseline_total = [c + r["seconds"]["baseline_score"] + r["seconds"]["select_baseline"]
                      for c, r in zip(common, results)]

    print(f"decision_observations: {len(rows)} count ({len(objects)} objects, {args.data})")
    print(f"decision_dnn_median: {statistics.median(dnn_total):.3f} s "
          f"(min {min(dnn_total):.3f}, max {max(dnn_total):.3f})")
    print(f"decision_baseline_median: {statistics.median(baseline_total):.3f} s "
          f"(min {min(baseline_total):.3f}, max {max(baseline_total):.3f})")
    for stage in STAGES:
        print(f"decision_{stage}: {statistics.median(per_stage[stage]):.3f} s")
    low = [r for r in results if "dnn_score_bfloat16" in r["seconds"]]
    if dnn_bf16 is None:
        print("decision_dnn_score_bfloat16: skipped (this CPU has no native bfloat16: emulated, it is slower)")
    if low:
        low_seconds = [r["seconds"]["dnn_score_bfloat16"] for r in low]
        print(f"decision_dnn_score_bfloat16: {statistics.median(low_seconds):.3f} s")
        print(f"decision_dnn_score_bfloat16_ratio: "
              f"{statistics.median(r['seconds']['dnn_score_bfloat16'] / r['seconds']['dnn_score'] for r in low):.2f} x")
        print(f"decision_dnn_bfloat16_p_g_difference: {max(r['bfloat16_difference'] for r in low):.5f} P_G")
    timed_candidate = [r for r in results if "candidate_score" in r["seconds"]]
    if timed_candidate:
        print(f"decision_candidate: {args.candidate}")
        print(f"decision_candidate_score: {statistics.median(r['seconds']['candidate_score'] for r in timed_candidate):.3f} s")
        print(f"decision_candidate_score_ratio: "
              f"{statistics.median(r['seconds']['candidate_score'] / r['seconds']['dnn_score'] for r in timed_candidate):.2f} x")
        totals = [sum(r["seconds"][s] for s in ("gpis_fit", "mesh", "plan", "candidate_score", "select_candidate"))
                  for r in timed_candidate]
        print(f"decision_candidate_median: {statistics.median(totals):.3f} s "
              f"(min {min(totals):.3f}, max {max(totals):.3f})")
        # Indices into the same S5 list: the same index is the same grasp.
        same = sum(r["selected"]["candidate"] == r["selected"]["dnn"] for r in results)
        print(f"decision_candidate_same_selection: {same}/{len(results)} count")
    print(f"decision_hypotheses: {statistics.median(r['hypotheses'] for r in results):.0f} count (median, planned within S5's approach cone; "
          f"kept by S5: {statistics.median(r['kept'] for r in results):.0f})")
    print(f"decision_ik_asked: {statistics.median(r['ik_asked']['dnn'] for r in results):.0f} count (median, dnn; "
          f"baseline {statistics.median(r['ik_asked']['baseline'] for r in results):.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
