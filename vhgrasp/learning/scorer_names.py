"""The scorers by name, and the shipped network's checkpoint: what the options, the scenario
schema and the systems agree on (no torch, pydrake or numba: `vhgrasp --help` imports it).

* ``dnn``: the network's P_G (`vhgrasp.learning.scorer.DnnScorer`), S7 the best reachable (the paper);
* ``dnn+check``: the network's best few checked on the ESTIMATED mesh before S7
  (`vhgrasp.grasping.selection.EstimateCheck`);
* ``baseline``: the Ferrari-Canny epsilon of the hand closed on the estimated mesh
  (`vhgrasp.grasping.baseline`);
* ``oracle``: the evaluation's ceiling, selection by the ground truth (fc mode only).
"""

from __future__ import annotations

from typing import Sequence

from vhgrasp.paths import MODELS_DIR

DEFAULT_CHECKPOINT = MODELS_DIR / "scorer" / "scorer.pt"
BASELINE = "baseline"
SCORERS = ("dnn", BASELINE)  # the paired comparison of the paper
# The network's best few checked on the estimate before S7 (`vhgrasp.grasping.selection.EstimateCheck`).
DNN_CHECKED = "dnn+check"
NETWORK_SCORERS = ("dnn", DNN_CHECKED)
# The scorers of a pipeline run (S6 + S7 in the Diagram, `systems.scoring`).
PIPELINE_SCORERS = NETWORK_SCORERS + (BASELINE,)
ORACLE = "oracle"  # selects by the ground truth: the ceiling of the hypotheses (fc mode only)
KNOWN_SCORERS = SCORERS + (DNN_CHECKED, ORACLE)


def uses_network(scorers: Sequence[str]) -> bool:
    """Whether any of `scorers` needs the network (a checkpoint)."""
    return any(s in NETWORK_SCORERS for s in scorers)
