"""The options of `vhgrasp evaluate` and the `EvaluationConfig` they make over a scenario's
(`vhgrasp.evaluation.evaluate.run_evaluate` runs fc mode, `apps.lift_evaluation` lift mode)."""

from __future__ import annotations

import argparse
import dataclasses

from apps.argument_types import counted_option, path_argument
from vhgrasp.evaluation.evaluate import MAX_WORKERS, EvaluationConfig, parse_scorers, parse_touches
from vhgrasp.grasping.selection import EstimateCheck
from vhgrasp.paths import MODELS_DIR
from vhgrasp.perception.touch_rules import TOUCH_RULES
from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT
from vhgrasp.workers import BACKENDS

__all__ = ["add_evaluate_arguments", "evaluation_config_from_arguments"]


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `vhgrasp evaluate`. Those of the protocol default to None: unset, they
    leave the scenario's `EvaluationConfig` as it is (`evaluation_config_from_arguments`)."""
    defaults = EvaluationConfig()
    parser.add_argument("--objects", type=path_argument,
                        help="a mesh folder with index.csv (default: procedural objects)")
    parser.add_argument("--names", help="comma-separated object names, or a CSV with a 'name' column "
                        "(configs/paper_kinds.csv: the paper's Fig. 4 kinds); default: every object of --objects")
    parser.add_argument("--config", type=path_argument, help="YAML file of StationConfig settings, e.g. the camera's "
                        "depth noise (camera: {depth_noise: {enabled: false}} for perfect depth)")
    parser.add_argument("--touches", help=f"one count (1), a list (0,1,5) or a range (0..5); default "
                        f"{','.join(map(str, defaults.touches))}")
    parser.add_argument("--trials", type=counted_option(EvaluationConfig, "trials"),
                        help=f"random object poses per object (default {defaults.trials})")
    parser.add_argument("--scorer",
                        help="comma-separated: dnn (the paper's S7: the network's best), dnn+check (the "
                             "network's best few checked on the estimate, vhgrasp.grasping.selection), baseline; add "
                             "oracle (fc mode) for the ceiling: selection by the ground truth (default "
                             f"{','.join(defaults.scorers)})")
    parser.add_argument("--touch-rule", choices=TOUCH_RULES,
                        help="fc mode: where S2 touches (variance: the paper's rule; grasp_contacts: where the "
                             "network's best grasps meet the camera's estimate; random: the floor; default "
                             f"{defaults.touch_rule})")
    parser.add_argument("--check-top", type=counted_option(EstimateCheck, "top_k"),
                        help="dnn+check: how many of the network's best are checked on the estimate "
                             f"(default {defaults.estimate_check.top_k})")
    parser.add_argument("--seed", type=counted_option(EvaluationConfig, "seed"),
                        help=f"the run's seed (default {defaults.seed})")
    parser.add_argument("--out", type=path_argument,
                        help="report folder (default: out/ and the --scenario files' names joined by '-', or "
                             "out/evaluate)")
    parser.add_argument("--checkpoint", type=path_argument,
                        help=f"the DNN (default {DEFAULT_CHECKPOINT.relative_to(MODELS_DIR.parent)})")
    parser.add_argument("--reachability", choices=("ik", "none"),
                        help=f"IK on the best candidates or no arm check (default {defaults.reachability})")
    parser.add_argument("--top-k", type=counted_option(EvaluationConfig, "top_k_reachability"),
                        help=f"candidates per scorer checked by IK, best first (default "
                             f"{defaults.top_k_reachability})")
    parser.add_argument("--perturbations", type=counted_option(EvaluationConfig, "perturbations"),
                        help="perturbed poses of the selected grasp's ground-truth "
                             f"P_G (fc mode; default {defaults.perturbations})")
    parser.add_argument("--cache", type=path_argument, help="reuse / keep the scorer-independent part of each "
                        "observation here (see evaluate_objects)")
    parser.add_argument("--workers", default="1", metavar="W",
                        help=f"observations (fc mode) or closed-loop runs (lift mode) in this many parallel "
                             f"processes, 1..{MAX_WORKERS}; the results do not depend on it (default 1: this process)")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local: this process or the --workers processes (default); ray: every "
                             "observation (fc) or run (lift) a Ray task, the same results (needs "
                             "pip install '.[cluster]'; the cluster's nodes need this project installed)")
    parser.add_argument("--address", default=None, metavar="A",
                        help="with --backend ray: the Ray cluster's address (default: RAY_ADDRESS's, or that of "
                             "`ray start` on this machine, else a local Ray instance for the run, shut down after it)")
    parser.add_argument("--no-progress", action="store_true")


def evaluation_config_from_arguments(args: argparse.Namespace, base: EvaluationConfig) -> EvaluationConfig:
    """`base` (a scenario's evaluation) with the protocol options that were given put in."""
    changes = {}
    if args.touches is not None:
        changes["touches"] = tuple(parse_touches(args.touches))
    if args.scorer is not None:
        changes["scorers"] = tuple(parse_scorers(args.scorer))
    if getattr(args, "check_top", None) is not None:
        changes["estimate_check"] = dataclasses.replace(base.estimate_check, top_k=args.check_top)
    for option, name in (("trials", "trials"), ("seed", "seed"), ("reachability", "reachability"),
                         ("touch_rule", "touch_rule"),
                         ("top_k", "top_k_reachability"), ("perturbations", "perturbations"), ("mode", "mode")):
        if getattr(args, option, None) is not None:
            changes[name] = getattr(args, option)
    return dataclasses.replace(base, **changes)
