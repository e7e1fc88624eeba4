"""What the arm can do, asked of one place: the questions S2 and S7 put to the controller's motion
planning (`vhgrasp.robot.motion.MotionPlanner`), so that both plan only what the controller
will then execute.

`ArmQueries` is built once per run from the controller's planner and handed to whom asks:

* `can_grasp(X_WG)`: whether the controller can execute the grasp (IK and path checks); answered
  once per pose, since dnn+check's estimate check and S7 ask about the same grasps and the
  controller plans from home against fixed obstacles for the whole run;
* `touch_refusal(touch, gpis)`: None when the controller can start the touch and, along its
  line, the touching fingertip meets the estimate first; else why not ("unreachable", or
  LED_BY + the link that would lead, which would push the object and record a contact in the
  air). The estimate's distance grid is built once per estimate;

`touch_task(touch, max_travel)` is the controller's task for a touch, the one both the check and
the run use.
"""

from __future__ import annotations

import numpy as np

from vhgrasp.robot.motion import GraspTask, MotionPlanner, TouchTask

__all__ = ["LED_BY", "ArmQueries", "touch_task"]

LED_BY = "led by "  # the start of a refusal whose touch a link other than the fingertip would lead


def touch_task(touch, max_travel: float) -> TouchTask:
    """The controller's task for one of S2's touches (`TouchCandidate`): what the check asks
    about is what the controller is given."""
    return TouchTask(touch.start, touch.direction, max_travel=float(max_travel))


class ArmQueries:
    """The arm's answers for one run (see the module docstring).

    Args:
        motion: the controller's motion planning (the same obstacles and settings it runs with).
        max_travel: how far a touch goes before it counts as no contact [m] (S2's setting).
        estimate_resolution: grid points per axis of the estimate's mesh for the leading-link
            check (S2's mesh resolution).
    """

    def __init__(self, motion: MotionPlanner, max_travel: float, estimate_resolution: int):
        self.motion = motion
        self.max_travel = float(max_travel)
        self.estimate_resolution = int(estimate_resolution)
        self._grasp_answers: dict[bytes, bool] = {}
        self._estimate: list = []  # [(gpis, its signed distance)]: S2 plans on one estimate at a time

    def can_grasp(self, X_WG) -> bool:
        key = np.ascontiguousarray(X_WG, dtype=float).tobytes()
        if key not in self._grasp_answers:
            self._grasp_answers[key] = bool(self.motion.can_execute(GraspTask(np.asarray(X_WG, float))))
        return self._grasp_answers[key]

    def touch_refusal(self, touch, gpis) -> str | None:
        task = touch_task(touch, self.max_travel)
        q_start = self.motion.touch_start(task)
        if q_start is None:
            return "unreachable"
        leader = self.motion.touch_leading_link(task, q_start, self._distance_to(gpis))
        return None if leader is None else LED_BY + leader

    def _distance_to(self, gpis):
        from vhgrasp.grasping.planners.common import object_distance_field

        if not self._estimate or self._estimate[0][0] is not gpis:
            mesh = gpis.surface_mesh(self.estimate_resolution)
            self._estimate[:] = [(gpis, object_distance_field(mesh).distance)]
        return self._estimate[0][1]
