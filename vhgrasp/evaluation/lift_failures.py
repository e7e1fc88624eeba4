"""Why a lift trial failed: one failure class per closed-loop run, and the executed grasp's error.

`classify_lift` takes plain data (`LiftEvidence`): what the controller reported of the grasp
(its phase log, the grasp frame from the measured joints when the fingers started closing, the
wrist load after the hold) and, for the evaluation only, where the object was in the plant (at
the selection, when the fingers started closing, during and after the lift). It never runs a
simulation; `systems.pipeline` gathers the evidence and `apps.lift_evaluation` writes the class
and the errors into the lift trials.

Where the object went after the closing is read from the plant, not from the wrist: on the way
up the wrist reads a steady offset of its own (0.77 N for an empty hand at the lift's 0.1 m/s,
1.1 N over a can's weight), more than a light object weighs, so only the still hand after the
hold (the controller's load check) tells an empty hand from a held object.

The classes, each decided in this order (the first that applies names the trial):

* ``lifted``: the run's own judge says so (>= 10 cm up, held, after the hold).
* ``run error``: the run raised before it ended (e.g. an object the station cannot take).
* ``timeout``: the run's simulated time ran out.
* ``no grasp selected``: the run ended before a grasp was handed to the controller (no object
  seen, touches that pushed it away, no hypothesis survived S5, none executable by the arm).
* ``unreachable``: the controller refused the grasp, or its differential IK stopped on a joint
  limit on the approach or the lift.
* ``collision on approach``: the wrist force stopped the approach more than
  `EARLY_STOP_TOLERANCE` short of the planned pose along the approach (the hand met the object
  or the table first), so the fingers closed elsewhere than planned.
* ``object pushed before closing``: the approach reached its pose, but the object had moved
  more than `PUSH_TOLERANCE` (or turned more than `PUSH_TURN_TOLERANCE`) since the selection:
  knocked by the arm on its way to the pregrasp, or pushed by the hand on the approach (the
  note says which).
* ``fingers closed on nothing``: the hand lifted without the object: its lowest point never
  rose `CARRIED_RISE` above where it was when the lift began, and the still wrist after the
  hold reads an empty hand.
* ``slip during lift``: the hand carried it (off the table, or its weight at the wrist after the
  hold), but it was less than the success height above where it rested when the lift ended:
  fallen out, slid down in the hand, or turned in the hand about an edge that stayed on the
  table (a long box held near one end).
* ``dropped during hold``: it was up when the lift ended, and not after the hold (the load
  check found an empty hand, or it came down below the success height).
* ``other``: none of these (kept so that a new way of failing shows up in the counts).

The order puts causes before symptoms: a hand that stopped short or pushed the object away
usually also closed on nothing, and counting it there would hide where the approach went wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from vhgrasp.robot.motion import Phase

LIFTED = "lifted"
RUN_ERROR = "run error"
TIMEOUT = "timeout"
NO_GRASP = "no grasp selected"
UNREACHABLE = "unreachable"
COLLISION = "collision on approach"
PUSHED = "object pushed before closing"
CLOSED_ON_NOTHING = "fingers closed on nothing"
SLIP = "slip during lift"
DROPPED = "dropped during hold"
OTHER = "other"
NOT_CLASSIFIED = "not classified"  # a trials row without a class (read from a table without the column)

# The report's row order: the outcome first, then the run's own ends, then the execution from
# the approach to the hold in the order a grasp goes through them.
FAILURE_CLASSES = (LIFTED, RUN_ERROR, TIMEOUT, NO_GRASP, UNREACHABLE, COLLISION, PUSHED, CLOSED_ON_NOTHING, SLIP,
                   DROPPED, OTHER)

# How far short of the planned pose (m, along the approach) a force-stopped approach may end and
# still count as reaching it: the stop comes within 5 mm of the first contact, and a planned
# power grasp has its palm at the surface, so a contact up to here is the planned one.
EARLY_STOP_TOLERANCE = 0.01
# How far the object may move (m) and turn (deg) between the selection and the closing and still
# count as where the grasp was planned: the pipeline's own tolerance for a moved object (1 cm),
# and a turn that moves a 10 cm object's far side by about as much.
PUSH_TOLERANCE = 0.01
PUSH_TURN_TOLERANCE = 10.0
SUCCESS_HEIGHT = 0.10  # the lift's success height above where the object rested (m), as the run judges it
# How far the object's lowest point must rise during the lift (m) for the hand to have carried it
# off the table: more than a tipped or rocked object's lowest point rises, far less than the lift.
CARRIED_RISE = 0.01


@dataclass(frozen=True)
class LiftEvidence:
    """What is known of one closed-loop run, as plain data.

    Args:
        lifted: the run's verdict (the object >= `SUCCESS_HEIGHT` up and held after the hold).
        failure: why the run ended without finishing ("" when it finished): the pipeline's
            failure text (e.g. "no grasp hypothesis survived the filter", "timeout after 90 s
            of simulated time", the controller's "unreachable" or "object slipped").
        X_WG: the selected grasp (4 x 4, world), None when nothing was selected.
        events: the controller's phase log of the grasp, (time, phase, note) in order.
        controller_failure: the controller's failure ("unreachable", "object slipped",
            "timeout"), None when its plan finished.
        force_stop: the approach ended on the wrist force (not on its distance or the reach).
        X_WG_at_close: the grasp frame from the measured joints when the fingers started
            closing (4 x 4, world); None when they never did.
        held_load: the wrist load (N along gravity above the grasp's tare) after the hold (the
            controller's load check); None without one.
        min_held_load: the load (N) below which the controller counts the hand as empty.
        X_WO_at_selection, X_WO_at_approach, X_WO_at_close, X_WO_at_lift: the true object pose
            (4 x 4, world; the evaluation's knowledge, not the robot's) when S7 selected the
            grasp, when the approach began, when the fingers started closing, and when the lift
            began; None where unknown.
        touching_at_close: what the hand touched when the fingers started closing ("object",
            "table"; the evaluation's knowledge).
        carried_rise: how high the object's lowest point rose during the lift above where it
            was when the lift began (m); None without a lift.
        rise_after_lift: the object's height above where it rested when the lift ended (m);
            None when it did not end.
        rise_at_end: the same at the end of the run (m).
        run_error: the run raised before it ended (`failure` then holds the error).
    """

    lifted: bool
    failure: str = ""
    X_WG: np.ndarray | None = None
    events: Sequence[tuple[float, int, str]] = ()
    controller_failure: str | None = None
    force_stop: bool = False
    X_WG_at_close: np.ndarray | None = None
    held_load: float | None = None
    min_held_load: float = 0.1
    X_WO_at_selection: np.ndarray | None = None
    X_WO_at_approach: np.ndarray | None = None
    X_WO_at_close: np.ndarray | None = None
    X_WO_at_lift: np.ndarray | None = None
    touching_at_close: tuple[str, ...] = ()
    carried_rise: float | None = None
    rise_after_lift: float | None = None
    rise_at_end: float = 0.0
    run_error: bool = False


@dataclass(frozen=True)
class LiftClassification:
    """A lift trial's failure class and the executed grasp against the planned one.

    position_error (m) and angle_error (deg): the grasp frame when the fingers started closing
    against the selected X_WG; approach_offset (m): the position error along the planned
    approach (negative: the hand stopped short, positive: it went past); object_shift (m): how
    far the object moved from the selection to the closing; closing_shift (m): how far it moved
    while the fingers closed (from their start to the lift's). NaN where not measured."""

    failure_class: str
    position_error: float = float("nan")
    angle_error: float = float("nan")
    approach_offset: float = float("nan")
    object_shift: float = float("nan")
    closing_shift: float = float("nan")
    notes: tuple[str, ...] = field(default_factory=tuple)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle (deg) of the rotation that takes frame a to frame b."""
    cosine = (np.trace(np.asarray(R_a).T @ np.asarray(R_b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def grasp_error(X_planned: np.ndarray, X_executed: np.ndarray) -> tuple[float, float, float]:
    """(position error [m], angle error [deg], offset along the planned approach [m]) of the
    executed grasp frame against the planned one."""
    X_planned, X_executed = np.asarray(X_planned, float), np.asarray(X_executed, float)
    offset = X_executed[:3, 3] - X_planned[:3, 3]
    return (float(np.linalg.norm(offset)), rotation_angle_deg(X_planned[:3, :3], X_executed[:3, :3]),
            float(offset @ X_planned[:3, 2]))


def _shift(X_from: np.ndarray | None, X_to: np.ndarray | None) -> tuple[float, float]:
    """(distance [m], turn [deg]) of a pose from one time to another; NaN when either is unknown."""
    if X_from is None or X_to is None:
        return float("nan"), float("nan")
    X_from, X_to = np.asarray(X_from, float), np.asarray(X_to, float)
    return float(np.linalg.norm(X_to[:3, 3] - X_from[:3, 3])), rotation_angle_deg(X_from[:3, :3], X_to[:3, :3])


def _reached(events: Sequence[tuple[float, int, str]], phase: Phase) -> bool:
    return any(int(event[1]) == phase for event in events)


def classify_lift(evidence: LiftEvidence) -> LiftClassification:
    """The failure class of one lift run (the module docstring's rules, in its order) with the
    executed grasp's error."""
    e = evidence
    errors = {}
    if e.X_WG is not None and e.X_WG_at_close is not None:
        errors["position_error"], errors["angle_error"], errors["approach_offset"] = grasp_error(e.X_WG,
                                                                                                 e.X_WG_at_close)
    shift, turn = _shift(e.X_WO_at_selection, e.X_WO_at_close)
    errors["object_shift"] = shift
    errors["closing_shift"] = _shift(e.X_WO_at_close, e.X_WO_at_lift)[0]

    def named(failure_class: str, *notes: str) -> LiftClassification:
        return LiftClassification(failure_class, **errors, notes=notes)

    failure = e.failure or ""
    if e.lifted:
        return named(LIFTED)
    if e.run_error:
        return named(RUN_ERROR, failure)
    if failure.startswith("timeout") or e.controller_failure == "timeout":
        return named(TIMEOUT, failure)
    if e.X_WG is None:
        return named(NO_GRASP, failure)
    if e.controller_failure == "unreachable":
        return named(UNREACHABLE, "during the lift" if _reached(e.events, Phase.CLOSE) else "before closing")
    closed = e.X_WG_at_close is not None or _reached(e.events, Phase.CLOSE)
    if not closed:
        return named(OTHER, failure or "the hand never closed")
    offset = errors.get("approach_offset", float("nan"))
    if e.force_stop and offset < -EARLY_STOP_TOLERANCE:
        met = f" on the {' and the '.join(e.touching_at_close)}" if e.touching_at_close else ""
        return named(COLLISION, f"stopped{met} {-offset * 100:.1f} cm short of the planned pose")
    if shift > PUSH_TOLERANCE or turn > PUSH_TURN_TOLERANCE:
        before_approach = _shift(e.X_WO_at_selection, e.X_WO_at_approach)[0]
        when = ("" if not np.isfinite(before_approach) else
                f", {before_approach * 100:.1f} cm of it before the approach (the arm on its way to the pregrasp)")
        return named(PUSHED, f"the object moved {shift * 100:.1f} cm and turned {turn:.0f} deg before closing{when}")
    if e.carried_rise is None:
        return named(OTHER, failure or "no lift after the closing")
    held = "" if e.held_load is None else f"; held load {e.held_load:.2f} N after the hold"
    off_table = e.carried_rise >= CARRIED_RISE
    held_empty = e.held_load is not None and e.held_load < e.min_held_load
    if not off_table and (held_empty or e.held_load is None):
        return named(CLOSED_ON_NOTHING, f"the object rose {e.carried_rise * 1000:.0f} mm in the lift" + held)
    if e.rise_after_lift is None or e.rise_after_lift < SUCCESS_HEIGHT:
        on_edge = ("" if off_table else
                   f", its lowest point {e.carried_rise * 1000:.0f} mm: turned in the hand on an edge")
        return named(SLIP, "the lift did not end" if e.rise_after_lift is None else
                     f"the object {e.rise_after_lift * 100:.1f} cm up at the lift's end{on_edge}" + held)
    if not held_empty and e.rise_at_end >= SUCCESS_HEIGHT:
        return named(OTHER, failure or "held and up, yet not lifted")
    return named(DROPPED, f"the object {e.rise_at_end * 100:.1f} cm up at the end" + held)
