"""S5's settings, apart from the filter itself: light to import (numpy only), so that the
evaluation's settings (`vhgrasp.evaluation.evaluate.EvaluationConfig.filter`) and the command
line's parser can name them without loading Drake (`vhgrasp.grasping.filtering` applies them)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FilterConfig", "REACHABILITY_MODES"]

REACHABILITY_MODES = ("map", "ik", "lazy", "none")


@dataclass(frozen=True)
class FilterConfig:
    """Args:
        table_z: height of the supporting surface in the world [m]. Default 0 (the table top).
        table_margin: the open hand must stay this far above the table [m]. Default 5 mm.
        from_above: keep only approaches from above (paper, ARMAR-6 experiments). Default True.
        max_approach_angle_deg: largest angle between the approach and -z [deg]. Default 65.
        reachability: "ik" (default: Drake IK per hypothesis that passed the other rules,
            home seed plus 2 restarts, ~7-20 ms each, exact), "map" (the cached
            `ReachabilityMap`: a win once its cells are on disk, e.g. for data generation
            with objects in one table region), "lazy" (not here: S7 asks
            `ik_reachability` in score order, `vhgrasp.grasping.selection.select_best`'s `admissible`)
            or "none".
    """

    table_z: float = 0.0
    table_margin: float = 0.005
    from_above: bool = True
    max_approach_angle_deg: float = 65.0
    reachability: str = "ik"

    def __post_init__(self) -> None:
        if self.reachability not in REACHABILITY_MODES:
            raise ValueError(f"reachability must be one of {REACHABILITY_MODES}, got {self.reachability!r}")
        if not (0.0 <= self.max_approach_angle_deg <= 180.0):
            raise ValueError(f"max_approach_angle_deg must be in [0, 180], got {self.max_approach_angle_deg}")
        if not (np.isfinite(self.table_z) and np.isfinite(self.table_margin)):
            raise ValueError("table_z and table_margin must be finite")
