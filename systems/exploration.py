"""S2 as a Drake LeafSystem: the estimate of what the camera saw in, the touches to make out.

Ports:
    input  gpis              (abstract vhgrasp.perception.gpis.Gpis: the estimate the touches are chosen
                              on; in the pipeline the fusion's, before any contact)
    input  observed_surface  (abstract vhgrasp.perception.surface.ObservedSurface: its camera
                              position says which side went unseen)
    output touches           (abstract list of vhgrasp.perception.exploration.TouchCandidate, in the
                              order to make them; fewer than asked when no candidate left
                              is feasible)
    output refused_touches   (abstract list of str: for each candidate `refusal` refused, why,
                              in the order asked; empty without `refusal`)
    input  scored_hypotheses (abstract list of GraspHypothesis with metadata["p_g"], optional: S6
                              on the same estimate; the rule "grasp_contacts" aims at the
                              fingers of its best on `estimate_mesh`)
    input  estimate_mesh     (abstract trimesh.Trimesh, optional: the estimate's 0-level mesh)

A thin adapter of `vhgrasp.perception.exploration.plan_touches`, computed when the output is
evaluated and cached by Drake until an input changes. In the pipeline the sequencer
evaluates it once, on the camera-only estimate, at the end of perception: each
candidate the planner takes is checked by `refusal`, a motion plan (IK with restarts,
path checks), too costly to repeat when the estimate changes after the touches. Both outputs
come from one computation (a cache entry), so what was refused is what the touches were chosen
against.
With `touches=0` the output is empty and the inputs are not read.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from vhgrasp.perception.exploration import ExplorationConfig, TouchCandidate, plan_touches
from vhgrasp.perception.gpis import Gpis
from vhgrasp.perception.surface import ObservedSurface

__all__ = ["ExplorationSystem"]


class ExplorationSystem(LeafSystem):
    """Wraps `plan_touches`.

    Args:
        touches: how many touches to plan (>= 0).
        params: S2's settings (candidates, standoff, travel, seed).
        refusal: `refusal(candidate, gpis)`, None for a candidate the arm can make on this
            estimate, else why not (the pipeline's `touch_refusal`: the controller's motion
            planning starts the touch and the fingertip, not another finger, meets the estimate
            first); None: every candidate.

    Raises:
        ValueError: `touches` < 0.
    """

    def __init__(self, touches: int, params: ExplorationConfig = ExplorationConfig(),
                 refusal: Callable[[TouchCandidate, Gpis], str | None] | None = None):
        super().__init__()
        if isinstance(touches, bool) or int(touches) != touches or touches < 0:
            raise ValueError(f"touches must be an integer >= 0, got {touches!r}")
        self.set_name("exploration")
        self.touches = int(touches)
        self.params = params
        self._refusal = refusal
        self._gpis_port = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._surface_port = self.DeclareAbstractInputPort(
            "observed_surface", AbstractValue.Make(ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))))
        self._scored_port = self.DeclareAbstractInputPort("scored_hypotheses", AbstractValue.Make([]))
        self._mesh_port = self.DeclareAbstractInputPort("estimate_mesh", AbstractValue.Make(object()))
        self._plan = self.DeclareCacheEntry(
            description="the touches and the reasons of the refused candidates",
            value_producer=ValueProducer(allocate=AbstractValue.Make(([], [])).Clone, calc=self._calc_plan),
            prerequisites_of_calc={self.all_input_ports_ticket()})
        self.DeclareAbstractOutputPort("touches", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._plan.Eval(context)[0]))
        self.DeclareAbstractOutputPort("refused_touches", lambda: AbstractValue.Make([]),
                                       lambda context, output: output.set_value(self._plan.Eval(context)[1]))

    def _calc_plan(self, context, plan):
        """(the touches, the reasons of the refused candidates): `plan` is the AbstractValue."""
        if self.touches == 0:
            plan.set_value(([], []))
            return
        gpis = self._gpis_port.Eval(context)
        if not isinstance(gpis, Gpis):
            raise TypeError(f"gpis must be a vhgrasp.perception.gpis.Gpis (S3's model), got {type(gpis).__name__}")
        surface = self._surface_port.Eval(context)
        if not isinstance(surface, ObservedSurface):
            raise TypeError(f"observed_surface must be a vhgrasp.perception.surface.ObservedSurface, "
                            f"got {type(surface).__name__}")
        refused: list[str] = []

        def feasible(candidate) -> bool:
            reason = self._refusal(candidate, gpis)
            if reason is not None:
                refused.append(reason)
            return reason is None

        touches = plan_touches(gpis, surface.camera_position, self.touches, self.params,
                               feasible=None if self._refusal is None else feasible, targets=self._targets(context))
        plan.set_value((touches, refused))

    def _targets(self, context) -> np.ndarray | None:
        """The rule "grasp_contacts"'s targets: where the fingers of the best-scored hypotheses
        meet the estimate (None with another rule, or without the scores)."""
        if self.params.rule != "grasp_contacts" or not self._scored_port.HasValue(context):
            return None
        from vhgrasp.grasping.decision import SCORE_KEY
        from vhgrasp.grasping.planners import stack_poses
        from vhgrasp.grasping.selection import grasp_contact_targets

        scored = list(self._scored_port.Eval(context))
        if not scored:
            return None
        scores = np.array([h.metadata.get(SCORE_KEY, np.nan) for h in scored], float)
        return grasp_contact_targets(stack_poses(scored), scores, self._mesh_port.Eval(context))
