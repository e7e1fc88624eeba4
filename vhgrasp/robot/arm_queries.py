"""What the arm can do, asked of one place: the questions S2 and S7 put to the controller's motion
planning (`vhgrasp.robot.motion.MotionPlanner`), so that both plan only what the controller
will then execute.

`ArmQueries` is built once per run from the controller's planner and handed to whom asks:

* `can_grasp(X_WG, estimate)`: whether the controller can execute the grasp (IK and path checks);
  answered once per pose (and keep-out box), since dnn+check's estimate check and S7 ask about
  the same grasps and the controller plans from home against fixed obstacles;
* `touch_refusal(touch, gpis)`: None when the controller can start the touch and, along its
  line, the touching fingertip meets the estimate first; else why not ("unreachable", or
  LED_BY + the link that would lead, which would push the object and record a contact in the
  air). The estimate's distance grid is built once per estimate;

`touch_task(touch, max_travel, keep_out)` is the controller's task for a touch, the one both the
check and the run use. With a `keep_out_margin`, the free-space moves of every task keep out of
the estimate's box grown by it (`keep_out(gpis)`: the box of the GPIS 0-level mesh; the
estimate's unseen side bulges beyond the object, so the box holds it), as the check plans them.
"""

from __future__ import annotations

import numpy as np

from vhgrasp.robot.kinematics import ObstacleBox
from vhgrasp.robot.motion import GraspTask, MotionPlanner, TouchTask

__all__ = ["LED_BY", "ArmQueries", "touch_task"]

LED_BY = "led by "  # the start of a refusal whose touch a link other than the fingertip would lead


def touch_task(touch, max_travel: float, keep_out: ObstacleBox | None = None) -> TouchTask:
    """The controller's task for one of S2's touches (`TouchCandidate`): what the check asks
    about is what the controller is given."""
    return TouchTask(touch.start, touch.direction, max_travel=float(max_travel), keep_out=keep_out)


class ArmQueries:
    """The arm's answers for one run (see the module docstring).

    Args:
        motion: the controller's motion planning (the same obstacles and settings it runs with).
        max_travel: how far a touch goes before it counts as no contact [m] (S2's setting).
        estimate_resolution: grid points per axis of the estimate's mesh for the leading-link
            check (S2's mesh resolution).
        keep_out_margin: the free-space moves keep out of the estimate's box grown by this (m);
            None: they keep clear of the table only.
    """

    def __init__(self, motion: MotionPlanner, max_travel: float, estimate_resolution: int,
                 keep_out_margin: float | None = None):
        self.motion = motion
        self.max_travel = float(max_travel)
        self.estimate_resolution = int(estimate_resolution)
        self.keep_out_margin = keep_out_margin
        self._grasp_answers: dict[tuple, bool] = {}
        # What was derived from the estimate asked about last (its 0-level mesh, the mesh's signed
        # distance, its keep-out box): S2 and S7 ask about one estimate at a time.
        self._estimate, self._derived = None, {}

    def keep_out(self, gpis) -> ObstacleBox | None:
        """The box the free-space moves keep out of on this estimate (None without a margin)."""
        if self.keep_out_margin is None or gpis is None:
            return None
        derived = self._of(gpis)
        if "box" not in derived:
            lo, hi = np.asarray(derived["mesh"].bounds, float)
            lo, hi = lo - self.keep_out_margin, hi + self.keep_out_margin
            lo[2] = max(lo[2], 0.0)  # the table top: the table is an obstacle of its own
            derived["box"] = ObstacleBox(tuple(hi - lo), tuple((hi + lo) / 2))
        return derived["box"]

    def grasp_task(self, X_WG, estimate=None, recover: bool = False) -> GraspTask:
        """The controller's task for a grasp on `estimate` (its keep-out box): what S7 asks about
        is what the controller is given."""
        return GraspTask(np.asarray(X_WG, float), recover=recover, keep_out=self.keep_out(estimate))

    def can_grasp(self, X_WG, estimate=None) -> bool:
        task = self.grasp_task(X_WG, estimate)
        box = None if task.keep_out is None else (task.keep_out.size, task.keep_out.centre)
        key = (np.ascontiguousarray(X_WG, dtype=float).tobytes(), box)
        if key not in self._grasp_answers:
            self._grasp_answers[key] = bool(self.motion.can_execute(task))
        return self._grasp_answers[key]

    def touch_refusal(self, touch, gpis) -> str | None:
        task = touch_task(touch, self.max_travel, self.keep_out(gpis))
        q_start = self.motion.touch_start(task)
        if q_start is None:
            return "unreachable"
        leader = self.motion.touch_leading_link(task, q_start, self._distance_to(gpis))
        return None if leader is None else LED_BY + leader

    def _of(self, gpis) -> dict:
        """What is derived from `gpis`, its 0-level mesh made once (the box and the leading-link
        check share it)."""
        if self._estimate is not gpis:
            self._estimate, self._derived = gpis, {"mesh": gpis.surface_mesh(self.estimate_resolution)}
        return self._derived

    def _distance_to(self, gpis):
        from vhgrasp.grasping.planners.common import object_distance_field

        derived = self._of(gpis)
        if "distance" not in derived:
            derived["distance"] = object_distance_field(derived["mesh"]).distance
        return derived["distance"]
