"""The whole visuo-haptic grasping pipeline, S1..S8, as one Drake Diagram and one Simulator run.

    station.camera ──> PerceptionSystem (S1) ──> PipelineSequencer ──observed surface, contacts──>
    FusionSystem (S3) ──gpis──> ExplorationSystem (S2) ──touches──> PipelineSequencer
    FusionSystem ──gpis──> PlanningSystem (S4, S5) ──hypotheses──> ScoringSystem (S6, S7)
    ──selected grasp──> PipelineSequencer ──task plans──> ArmHandController (touches, S8 grasp)
    ──arm and hand commands──> station; station.wrist, arm ──> ArmHandController

Every stage is its own system; the sequencer is the pipeline's clock and chooses
nothing itself. It lets the object settle, latches what the camera saw (so later
frames, with the arm in view, do not change the model), reads S2's touches and hands
them to the controller, looks again once the arm is back home (a touch that pushed the
object makes its contacts stale: they are dropped, the new view replaces the old),
feeds the touch contacts to the fusion, reads S7's selected grasp and hands it to the
controller, and records each stage's time. A grasp that fails with attempts left
(`PipelineConfig.attempts`; the wrist's load check says so) ends with the hand open and the
arm home; the sequencer looks again (the new view replaces the old; the touches' contacts
stay where the object did not move), keeps the contacts the closed fingers felt that lie on
the new view's estimate (stage retry, one update after the view: the fusion's refit), and
S7 selects again, passing over the failed grasps' neighbourhood (`excluded_grasps`).
What the arm can do is asked of one place,
the controller's motion planning (`ArmHandController.motion`, through one
`vhgrasp.robot.arm_queries.ArmQueries`): S2 plans only touches it
can make with the fingertip leading (no other finger meets the estimate first, to push the
object and record a contact in the air), S7 selects only a grasp it can execute. The camera's cloud is
self-filtered (`systems.station.RobotSelfFilter`), so the arm in view never becomes
part of the object. The pipeline reads only what the robot can know (camera, joint
angles, wrist wrench); the true object pose is used afterwards, by `run_pipeline`, to
say whether the object was lifted.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from systems.control import ArmHandController, ControllerConfig, ControllerReport, GraspTask, Phase, TaskPlan
from systems.exploration import ExplorationSystem
from systems.fusion import FusionSystem
from systems.layers import RunKnowledge
from systems.perception import PerceptionSystem, perception_config_for
from systems.planning import PlanningSystem
from systems.replay import ReplayRecorder, make_meshcat
from systems.scoring import ScoringSystem
from systems.station import Station, StationConfig, build_station, station_kinematics
from vhgrasp.grasping.decision import SELECTION_KEY, PlanningConfig, Selection
from vhgrasp.grasping.filtering import FilterReport
from vhgrasp.grasping.selection import GraspExclusion
from vhgrasp.evaluation.lift_failures import SUCCESS_HEIGHT, LiftEvidence, classify_lift
from vhgrasp.evaluation.report import NOT_LIFTED
from vhgrasp.perception.exploration import ExplorationConfig, TouchCandidate
from vhgrasp.perception.gpis import GpisConfig
from vhgrasp.perception.surface import ObservedSurface, PerceptionError, surface_motion, surface_shift
from vhgrasp.grasping.planners import stack_poses
from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT
from vhgrasp.robot.arm_queries import LED_BY, ArmQueries, touch_task


class SimulationDiverged(RuntimeError):
    """The closed loop's state went non-finite: the run fails with this reason (as a RuntimeError,
    a failed trial of a lift evaluation)."""


# How a stage note says what became of the touches' contacts when a touch moved the object.
CONTACTS_DROPPED = "dropped"
CONTACTS_MOVED = "moved with it"
FELT_CHECK_RESOLUTION = 48  # marching-cubes grid of the estimate the felt contacts are checked on


class Stage(enum.IntEnum):
    SETTLE = 0
    PERCEIVE = 1
    TOUCH = 2
    PLAN = 3
    GRASP = 4
    FINISHED = 5
    FAILED = 6
    RETRY = 7  # after a failed grasp: the new view latched, the felt contacts not yet checked


@dataclass(frozen=True)
class PipelineConfig:
    """One run of the pipeline.

    Args:
        station: the world (object, table, robot).
        touches: number of exploration touches (S2), 0..5.
        scorer: "dnn" (the learned scorer), "dnn+check" (the learned scorer, its best few
            checked on the estimate before S7: `vhgrasp.grasping.selection`) or "baseline" (the
            planner's wrench-space score).
        checkpoint: the DNN's checkpoint (None: the shipped models/scorer/scorer.pt).
        settle_time: simulated time before the camera looks (s).
        timeout: simulated time after which the run is ended (s): a run of one touch and one
            grasp takes 30-55 s, a failed grasp's recovery about 15 s and the second grasp 15-25 s.
        controller: speeds and thresholds of touches and grasps.
        gpis: the GPIS settings.
        exploration: S2 settings (its seed is replaced by `seed`).
        seed: seed of S1's sampling and S2's candidates (`exploration_config`).
        select_top_k: how many of the best-scored grasps S7 checks for execution by the arm
            (20: since the check also keeps the forearm off the table it refuses more of them;
            at 10, 1 of 48 lift runs had found none).
        select_deeper_top_k: where none of the best `select_top_k` can be executed, S7 checks on
            down to this many before the run gives up (the best-scored grasps can all lie on a
            side the arm cannot reach: 4 of 120 lift runs on the paper's kinds found none among
            20, with 353-698 grasps left). A run that finds one among the best `select_top_k`
            is the same with it.
        planning: S4 planners, S5 filter and the baseline score.
        moved_tolerance: after the touches the camera looks again; when the seen surface moved
            more than this (m), a touch pushed the object: the new view replaces the old one,
            and the contacts, which describe the object where it was, move with it when the
            views differ by a motion on the table (`surface_motion`: slid, turned or rolled),
            else are dropped.
        attempts: grasps tried in all (1: the first grasp's outcome is the run's). After a
            failed one the hand opens and the arm goes home, the camera looks again, the
            contacts the closed fingers felt join the GPIS, and S7 selects again, passing over
            the failed grasps' neighbourhood (`exclusion`).
        felt_contact_tolerance: a felt contact joins the GPIS only within this distance (m) of
            the estimate of the new view (a finger stopped by something else, or an object the
            failed grasp moved, felt a point off the object as it is now).
        exclusion: which grasps count as the failed ones again.
        keep_out_margin: the arm's free-space moves (to a touch, to a pre-grasp) keep out of the
            estimate's box grown by this (m), no deeper than where they end
            (`MotionPlanner.path_keeps_out`); None: they keep clear of the table only, and an
            arm swinging to or from a touch pushes the object (the 1.5 kg cereal box moved
            4.5 cm, its contact then dropped; docs/results.md, "Closed-loop lift").
    """

    station: StationConfig = field(default_factory=StationConfig)
    touches: int = 1
    scorer: str = "dnn"
    checkpoint: str | None = None
    settle_time: float = 0.5
    timeout: float = 150.0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    gpis: GpisConfig = field(default_factory=GpisConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    seed: int = 0
    select_top_k: int = 20
    select_deeper_top_k: int = 100
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    moved_tolerance: float = 0.01
    attempts: int = 2
    felt_contact_tolerance: float = 0.02
    exclusion: GraspExclusion = field(default_factory=GraspExclusion)
    keep_out_margin: float | None = 0.01


@dataclass
class StageRecord:
    stage: str
    sim_start: float
    sim_end: float | None = None
    wall: float = 0.0  # wall-clock seconds of the stage's computation (perception, planning, ...)
    note: str = ""


@dataclass
class FailedAttempt:
    """A grasp that failed: its pose (4 x 4), the controller's reason, the simulated time it was
    known to have failed, the contacts its closed fingers felt (K, 3), their distances (K,, m)
    to the new view's estimate and how many of them were on it and joined the GPIS."""

    X_WG: np.ndarray
    failure: str
    time: float
    felt: np.ndarray
    felt_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kept: int = 0


@dataclass
class PipelineReport:
    stage: Stage = Stage.SETTLE
    stages: list[StageRecord] = field(default_factory=list)
    touches: list[TouchCandidate] = field(default_factory=list)
    contacts: list[np.ndarray] = field(default_factory=list)
    hypotheses: int = 0
    selected: object = None  # the GraspHypothesis chosen by S7 (of the last attempt)
    examined: int = 0  # the grasps S7 asked the arm about for that selection (`Selection.examined`)
    failed_attempts: list[FailedAttempt] = field(default_factory=list)  # the grasps before the last
    grasps: int = 0  # grasps handed to the controller (attempts made)
    failure: str | None = None
    controller: ControllerReport | None = None
    knowledge: RunKnowledge = field(default_factory=RunKnowledge)  # what was known when (the replay's layers)


@dataclass
class _SequencerState:
    report: PipelineReport = field(default_factory=PipelineReport)
    surface: ObservedSurface | None = None
    plan: TaskPlan = field(default_factory=TaskPlan)


class PipelineSequencer(LeafSystem):
    """Moves the pipeline from stage to stage (see the module docstring).

    Inputs: observed_surface_live (S1's surface of the current frame), gpis (S3), touches (S2's
    TouchCandidate list), refused_touches (why S2 refused candidates), scored_hypotheses (S6),
    selected_grasp (S7's `Selection`), filter_report (S5's), controller.report. Outputs: observed_surface (the
    latched view), contacts (the touches' and the felt ones kept), controller.tasks (a TaskPlan),
    excluded_grasps (the failed grasps' X_WG), pipeline.report.
    """

    def __init__(self, config: PipelineConfig, arm: ArmQueries | None = None, period: float = 0.05):
        super().__init__()
        self.set_name("pipeline_sequencer")
        self.config = config
        # The tasks it hands the controller are the ones S2 and S7 checked (their keep-out box).
        self._arm = arm
        empty_surface = ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
        self._surface_in = self.DeclareAbstractInputPort("observed_surface_live", AbstractValue.Make(empty_surface))
        self._gpis_in = self.DeclareAbstractInputPort("gpis", AbstractValue.Make(object()))
        self._touches_in = self.DeclareAbstractInputPort("touches", AbstractValue.Make([]))
        # Why S2 refused candidates (`touch_refusal`): the touch stage's note counts the leaders.
        self._refused_in = self.DeclareAbstractInputPort("refused_touches", AbstractValue.Make([]))
        self._scored_in = self.DeclareAbstractInputPort("scored_hypotheses", AbstractValue.Make([]))
        self._selected_in = self.DeclareAbstractInputPort("selected_grasp", AbstractValue.Make(Selection(None, 0)))
        self._filter_in = self.DeclareAbstractInputPort("filter_report", AbstractValue.Make(FilterReport()))
        self._controller_in = self.DeclareAbstractInputPort("controller.report",
                                                            AbstractValue.Make(ControllerReport()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_SequencerState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        state_only = {self.all_state_ticket()}
        self.DeclareAbstractOutputPort("observed_surface", lambda: AbstractValue.Make(empty_surface),
                                       self._calc_surface, prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("contacts", lambda: AbstractValue.Make([]), self._calc_contacts,
                                       prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("controller.tasks", lambda: AbstractValue.Make(TaskPlan()),
                                       self._calc_plan, prerequisites_of_calc=state_only)
        # The failed grasps (4 x 4 each): S7 of the next attempt passes over their neighbourhood.
        self.DeclareAbstractOutputPort("excluded_grasps", lambda: AbstractValue.Make([]), self._excluded,
                                       prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("pipeline.report", lambda: AbstractValue.Make(PipelineReport()),
                                       self._calc_report, prerequisites_of_calc=state_only)

    def _state(self, context) -> _SequencerState:
        return context.get_abstract_state(self._state_index).get_value()

    def _calc_surface(self, context, output):
        surface = self._state(context).surface
        if surface is None:
            raise RuntimeError("the observed surface is read before S1 ran (pipeline stage < perceive)")
        output.set_value(surface)

    def _calc_contacts(self, context, output):
        output.set_value(list(self._state(context).report.contacts))

    def _calc_plan(self, context, output):
        output.set_value(self._state(context).plan)

    def _calc_report(self, context, output):
        output.set_value(copy.deepcopy(self._state(context).report))

    def _enter(self, state: _SequencerState, stage: Stage, t: float, wall: float = 0.0, note: str = ""):
        records = state.report.stages
        if records and records[-1].sim_end is None:
            records[-1].sim_end = t
        state.report.stage = stage
        records.append(StageRecord(stage.name.lower(), t, wall=wall, note=note))

    def _fail(self, state: _SequencerState, t: float, reason: str):
        state.report.failure = reason
        self._enter(state, Stage.FAILED, t, note=reason)
        state.report.stages[-1].sim_end = t

    def _update(self, context, state_out):
        # What this update latches (the surface, the contacts) reaches the fusion system only
        # once it is in the context, so a stage that needs the GPIS of new data runs one update
        # after the data were latched.
        # The update's output already holds Drake's own (deep) copy of the context's state:
        # it is changed in place, not copied again.
        state = state_out.get_mutable_abstract_state(self._state_index).get_mutable_value()
        t = context.get_time()
        stage = state.report.stage
        if stage == Stage.SETTLE and t >= self.config.settle_time:
            self._perceive(state, context, t)
        elif stage == Stage.PERCEIVE:
            self._plan_touches(state, context, t)
        elif stage == Stage.TOUCH:
            report = self._controller_in.Eval(context)
            if report.plan_id == state.plan.plan_id and report.phase in (Phase.DONE, Phase.FAILED):
                self._touches_ended(state, context, t, report)
        elif stage == Stage.PLAN:
            self._plan_grasp(state, context, t)
        elif stage == Stage.RETRY:
            self._keep_felt_contacts(state, context, t)
        elif stage == Stage.GRASP:
            report = self._controller_in.Eval(context)
            state.report.controller = copy.deepcopy(report)
            if report.plan_id == state.plan.plan_id and report.phase in (Phase.DONE, Phase.FAILED):
                if report.phase == Phase.FAILED and report.recovered:
                    self._grasp_failed(state, context, t, report)
                elif report.phase == Phase.FAILED:
                    self._fail(state, t, report.failure or "grasp failed")
                else:
                    self._enter(state, Stage.FINISHED, t)
                    state.report.stages[-1].sim_end = t
        state_out.get_mutable_abstract_state(self._state_index).set_value(state)

    def _perceive(self, state: _SequencerState, context, t: float):
        start = time.perf_counter()
        try:
            state.surface = self._surface_in.Eval(context)
        except PerceptionError as error:
            self._enter(state, Stage.PERCEIVE, t, wall=time.perf_counter() - start)
            self._fail(state, t, f"no object found on the table ({error})")
            return
        self._enter(state, Stage.PERCEIVE, t, wall=time.perf_counter() - start,
                    note=f"{len(state.surface)} surface points")
        self._learned_surface(state, t)

    @staticmethod
    def _learned_surface(state: _SequencerState, t: float):
        state.report.knowledge = state.report.knowledge.learned(
            surface_points=np.asarray(state.surface.points), surface_normals=np.asarray(state.surface.normals),
            surface_time=t)

    @staticmethod
    def _learned_contacts(state: _SequencerState, t: float):
        state.report.knowledge = state.report.knowledge.learned(
            contacts=np.asarray(state.report.contacts, float).reshape(-1, 3), contacts_time=t)

    def _touches_ended(self, state: _SequencerState, context, t: float, report):
        state.report.contacts = [np.asarray(c) for c in report.contacts]
        self._learned_contacts(state, t)
        if report.phase == Phase.FAILED:
            self._fail(state, t, f"touch failed: {report.failure}")
            return
        try:
            moved = self._look_again(state, context)
        except PerceptionError as error:
            self._fail(state, t, f"the object is out of view after the touches: a touch pushed it away ({error})")
            return
        self._enter(state, Stage.PLAN, t, note=f"{len(state.report.contacts)} contacts" + moved)

    def _look_again(self, state: _SequencerState, context) -> str:
        """After the touches: when the object moved, the new view and no contacts (a note on it).

        Raises:
            PerceptionError: nothing stands on the table in view any more. The arm is home and
                the camera drops the robot's own pixels, so the object has gone: a touch pushed
                it (a ball rolls 40 cm), and a grasp planned on the first view would close on air.
        """
        surface = self._surface_in.Eval(context)
        shift = surface_shift(state.surface, surface)
        if shift <= self.config.moved_tolerance:
            return ""
        # A touch's force rises as the object starts to move (a ball, struck, rolls on after
        # the fingertip stopped), so a contact is where the object was: one that slid, turned
        # or rolled on the table takes its contacts along; one that tipped over leaves them.
        motion = surface_motion(state.surface, surface) if state.report.contacts else None
        state.surface = surface
        self._learned_surface(state, context.get_time())
        moved = f"; the object moved {shift * 100:.1f} cm during the touches: seen again, contacts"
        if motion is None:
            state.report.contacts = []
            return moved + " " + CONTACTS_DROPPED
        state.report.contacts = [motion[:3, :3] @ np.asarray(c, float) + motion[:3, 3] for c in state.report.contacts]
        self._learned_contacts(state, context.get_time())
        return moved + " " + CONTACTS_MOVED

    def _grasp_failed(self, state: _SequencerState, context, t: float, report: ControllerReport):
        """A grasp failed and the arm is home (the controller recovered): look again and, once the
        fusion has the new view, keep the felt contacts on it (`_keep_felt_contacts`)."""
        state.report.failed_attempts.append(FailedAttempt(
            np.asarray(state.report.selected.X_WG, float), report.failure or "grasp failed", t,
            np.asarray(report.felt_contacts, float).reshape(-1, 3)))
        try:
            surface = self._surface_in.Eval(context)
        except PerceptionError as error:
            self._fail(state, t, f"{report.failure}; then the object is out of view: the grasp moved it ({error})")
            return
        # The new view replaces the old (the hand was on the object); the touches' contacts stay
        # only where the object did not move since.
        shift = surface_shift(state.surface, surface)
        state.surface = surface
        note = f"{report.failure}: seen again"
        if shift > self.config.moved_tolerance:
            state.report.contacts = []
            note += f", the object moved {shift * 100:.1f} cm: earlier contacts dropped"
        self._learned_surface(state, t)
        self._enter(state, Stage.RETRY, t, note=note)

    def _keep_felt_contacts(self, state: _SequencerState, context, t: float):
        """The felt contacts within `felt_contact_tolerance` of the new view's estimate join the
        contacts; S7 then selects again (the failed grasps' neighbourhood passed over)."""
        attempt = state.report.failed_attempts[-1]
        gpis = self._gpis_in.Eval(context)
        kept = []
        if len(attempt.felt):
            # Distance to the estimate's 0-level surface (a first-order |f| / |grad f| overstates
            # it by centimetres away from the observations).
            surface = gpis.surface_mesh(FELT_CHECK_RESOLUTION)
            attempt.felt_distance = trimesh.proximity.closest_point(surface, attempt.felt)[1]
            kept = [p for p, d in zip(attempt.felt, attempt.felt_distance) if d <= self.config.felt_contact_tolerance]
        attempt.kept = len(kept)
        state.report.contacts = list(state.report.contacts) + kept
        state.report.knowledge = state.report.knowledge.with_estimate(t, gpis).learned(
            contacts=np.asarray(state.report.contacts, float).reshape(-1, 3), contacts_time=t,
            failed_grasps=state.report.knowledge.failed_grasps + ((attempt.time, attempt.X_WG, attempt.felt),))
        self._enter(state, Stage.PLAN, t, note=(f"attempt {len(state.report.failed_attempts) + 1}: "
                                                f"{len(kept)} of {len(attempt.felt)} felt contacts on the estimate, "
                                                f"{len(state.report.contacts)} contacts"))

    def _excluded(self, context, output):
        output.set_value([attempt.X_WG for attempt in self._state(context).report.failed_attempts])

    def _plan_touches(self, state: _SequencerState, context, t: float):
        if self.config.touches == 0:
            self._enter(state, Stage.PLAN, t, note="no touches asked for")
            return
        start = time.perf_counter()
        touches = list(self._touches_in.Eval(context))  # S2 on the camera view alone: no contacts yet
        gpis = self._gpis_in.Eval(context)
        state.report.touches = touches
        max_travel = self.config.exploration.max_travel
        state.report.knowledge = state.report.knowledge.with_estimate(t, gpis).learned(
            touch_lines=tuple((tc.start, tc.start + max_travel * np.asarray(tc.direction)) for tc in touches),
            touch_scores=tuple((tc.considered, tc.considered_scores) for tc in touches if tc.considered is not None),
            touch_rule=self.config.exploration.rule, touches_time=t)
        note = f"{len(touches)} of {self.config.touches} touches reachable"
        refused = self._refused_in.Eval(context)
        led = [reason.removeprefix(LED_BY) for reason in refused if reason.startswith(LED_BY)]
        if led:
            note += (f"; {len(led)} candidates refused: another finger would meet the object "
                     f"before the fingertip ({', '.join(sorted(set(led)))})")
        others = collections.Counter(reason for reason in refused if not reason.startswith(LED_BY))
        if others:
            note += "; refused: " + ", ".join(f"{reason} x{count}" for reason, count in sorted(others.items()))
        if not touches:
            self._enter(state, Stage.PLAN, t, wall=time.perf_counter() - start, note=note)
            return
        self._enter(state, Stage.TOUCH, t, wall=time.perf_counter() - start, note=note)
        keep_out = None if self._arm is None else self._arm.keep_out(gpis)
        state.plan = TaskPlan(1, [touch_task(tc, self.config.exploration.max_travel, keep_out) for tc in touches])

    def _plan_grasp(self, state: _SequencerState, context, t: float):
        start = time.perf_counter()
        try:
            scored = self._scored_in.Eval(context)
            selection = self._selected_in.Eval(context)  # S7, from the same evaluation as the scores
        except ValueError as error:  # e.g. the GPIS mesh could not be planned on
            self._fail(state, t, f"planning failed: {error}")
            return
        state.report.stages[-1].wall = time.perf_counter() - start
        state.report.hypotheses = len(scored)
        values = np.array([h.metadata[SELECTION_KEY] for h in scored])
        filtered = self._filter_in.Eval(context) if self._filter_in.HasValue(context) else None
        state.report.knowledge = state.report.knowledge.with_estimate(t, self._gpis_in.Eval(context)).learned(
            hypothesis_poses=stack_poses(scored), hypothesis_scores=values,
            score_name=self.config.scorer, hypotheses_time=t, filter_summary="" if filtered is None else str(filtered))
        if not scored:
            self._fail(state, t, "no grasp hypothesis survived the filter")
            return
        state.report.examined = selection.examined
        state.report.stages[-1].note += (f"; {len(scored)} hypotheses after filtering, "
                                         f"{selection.examined} checked for execution")
        if selection.grasp is None:
            self._fail(state, t, f"none of the {selection.examined} best grasps can be executed by the arm")
            return
        selected = selection.grasp
        state.report.selected = selected
        recover = len(state.report.failed_attempts) + 1 < self.config.attempts
        task = (GraspTask(selected.X_WG, recover=recover) if self._arm is None else
                self._arm.grasp_task(selected.X_WG, self._gpis_in.Eval(context), recover=recover))
        state.report.knowledge = state.report.knowledge.learned(
            selected_pose=np.asarray(selected.X_WG), pregrasp_distance=task.pregrasp_distance, selected_time=t)
        state.plan = TaskPlan(state.plan.plan_id + 1, [task])
        state.report.grasps += 1
        self._enter(state, Stage.GRASP, t)


def exploration_config(config: PipelineConfig) -> ExplorationConfig:
    """S2's settings for a run: the run's seed draws its touch candidates (as it draws S1's
    sampling), so one seed gives one run."""
    return dataclasses.replace(config.exploration, seed=config.seed)


@dataclass
class Pipeline:
    config: PipelineConfig
    diagram: object
    station: Station
    sequencer: PipelineSequencer
    controller: ArmHandController


def check_liftable(station: StationConfig) -> None:
    """ConfigError where the station holds its object in place (object_orientation "any"): the
    closed loop lifts the object, which a welded one cannot be."""
    if station.holds_object:
        from vhgrasp.config import ConfigError

        raise ConfigError(f"'station.object_orientation' {station.object_orientation!r} holds the object in place, "
                          "and the closed loop lifts it; use it with `vhgrasp evaluate --mode fc`, or the "
                          "default \"stable\" here")


def build_pipeline(config: PipelineConfig, meshcat=None) -> Pipeline:
    check_liftable(config.station)
    station = build_station(config.station, meshcat=meshcat)
    kinematics = station_kinematics(config.station)  # one arm, one table: the controller's and S5's
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    perception = builder.AddSystem(PerceptionSystem(
        params=dataclasses.replace(perception_config_for(config.station), seed=config.seed)))
    fusion = builder.AddSystem(FusionSystem(config.gpis))
    # The baseline score (a hull per grasp in force closure) is made only for its scorer.
    planning_config = config.planning if config.scorer == "baseline" else dataclasses.replace(config.planning,
                                                                                            baseline=None)
    planning = builder.AddSystem(PlanningSystem(planning_config, kinematics=kinematics))
    controller = builder.AddSystem(ArmHandController(None, kinematics, config.controller))
    # What the arm can do, asked of the controller's own motion planning by S2 and S7.
    arm = ArmQueries(controller.motion, config.exploration.max_travel, config.exploration.mesh_resolution,
                     keep_out_margin=config.keep_out_margin)
    exploration = builder.AddSystem(ExplorationSystem(config.touches, exploration_config(config),
                                                      refusal=arm.touch_refusal))
    # S7 selects only a grasp the controller can execute, and dnn+check compares only those.
    scoring = builder.AddSystem(ScoringSystem(
        scorer=config.scorer, checkpoint=config.checkpoint or DEFAULT_CHECKPOINT,
        eligible=arm.can_grasp, max_examined=config.select_top_k, deeper_examined=config.select_deeper_top_k,
        admissible=planning.admissible, exclusion=config.exclusion, eligible_on_estimate=True))
    sequencer = builder.AddSystem(PipelineSequencer(config, arm))

    s = station.diagram
    builder.Connect(s.GetOutputPort("camera.point_cloud"), perception.GetInputPort("camera.point_cloud"))
    builder.Connect(s.GetOutputPort("camera.pose"), perception.GetInputPort("camera.pose"))
    builder.Connect(perception.GetOutputPort("observed_surface"), sequencer.GetInputPort("observed_surface_live"))
    builder.Connect(sequencer.GetOutputPort("observed_surface"), fusion.GetInputPort("observed_surface"))
    builder.Connect(sequencer.GetOutputPort("contacts"), fusion.GetInputPort("contacts"))
    builder.Connect(fusion.GetOutputPort("gpis"), sequencer.GetInputPort("gpis"))
    builder.Connect(fusion.GetOutputPort("gpis"), exploration.GetInputPort("gpis"))
    builder.Connect(sequencer.GetOutputPort("observed_surface"), exploration.GetInputPort("observed_surface"))
    builder.Connect(exploration.GetOutputPort("touches"), sequencer.GetInputPort("touches"))
    builder.Connect(exploration.GetOutputPort("refused_touches"), sequencer.GetInputPort("refused_touches"))
    if config.exploration.rule == "grasp_contacts":  # S2 aims at S6's best on the camera's estimate
        builder.Connect(scoring.GetOutputPort("scored_hypotheses"), exploration.GetInputPort("scored_hypotheses"))
        builder.Connect(planning.GetOutputPort("estimate_mesh"), exploration.GetInputPort("estimate_mesh"))
    builder.Connect(fusion.GetOutputPort("gpis"), planning.GetInputPort("gpis"))
    builder.Connect(fusion.GetOutputPort("gpis"), scoring.GetInputPort("gpis"))
    builder.Connect(planning.GetOutputPort("hypotheses"), scoring.GetInputPort("hypotheses"))
    builder.Connect(planning.GetOutputPort("estimate_mesh"), scoring.GetInputPort("estimate_mesh"))
    builder.Connect(scoring.GetOutputPort("scored_hypotheses"), sequencer.GetInputPort("scored_hypotheses"))
    builder.Connect(scoring.GetOutputPort("selected_grasp"), sequencer.GetInputPort("selected_grasp"))
    builder.Connect(planning.GetOutputPort("filter_report"), sequencer.GetInputPort("filter_report"))
    builder.Connect(sequencer.GetOutputPort("excluded_grasps"), scoring.GetInputPort("excluded_grasps"))
    builder.Connect(sequencer.GetOutputPort("controller.tasks"), controller.GetInputPort("controller.tasks"))
    builder.Connect(controller.GetOutputPort("controller.report"), sequencer.GetInputPort("controller.report"))
    for name in ("arm.position_command", "hand.motor_command"):
        builder.Connect(controller.GetOutputPort(name), s.GetInputPort(name))
    for name in ("arm.position_measured", "wrist.force_torque", "hand.joint_positions"):
        builder.Connect(s.GetOutputPort(name), controller.GetInputPort(name))
    builder.ExportOutput(sequencer.GetOutputPort("pipeline.report"), "pipeline.report")
    builder.ExportOutput(controller.GetOutputPort("controller.report"), "controller.report")
    diagram = builder.Build()
    diagram.set_name("vhgrasp_pipeline")
    return Pipeline(config, diagram, station, sequencer, controller)


@dataclass
class GraspMoments:
    """The true object at the grasp's moments (evaluation only; the robot never knows it): its
    pose (4 x 4, world) when S7 selected the grasp, when the approach began (the arm at the
    pregrasp), when the fingers started closing and when the lift began; its height (m) when the
    lift ended; how high its lowest point rose during the lift above where it was when the lift
    began (m: whether the hand carried it at all); and what the hand touched ("object", "table")
    when the fingers started closing. None where the run did not get there."""

    X_WO_at_selection: np.ndarray | None = None
    X_WO_at_approach: np.ndarray | None = None
    X_WO_at_close: np.ndarray | None = None
    X_WO_at_lift: np.ndarray | None = None
    z_after_lift: float | None = None
    bottom_rise_in_lift: float | None = None
    touching_at_close: tuple[str, ...] = ()  # what the hand touched when the fingers started closing


class GraspWitness:
    """Takes `GraspMoments` while it runs the simulation, for telling afterwards how a grasp went
    (`vhgrasp.evaluation.lift_failures`); the controller does not read them. `advance_to` steps
    in the controller's period while the hand approaches, closes or lifts, so that each moment is
    caught within one control step of the phase change, and in one step otherwise. The plant and
    the controllers are discrete, so where the simulation stops between their updates changes
    nothing of the run."""

    _WATCHED = (Phase.APPROACH, Phase.CLOSE, Phase.LIFT)

    def __init__(self, station: Station, controller: ArmHandController, simulator, context):
        self._station, self._simulator, self._context = station, simulator, context
        self._phase_port = controller.GetOutputPort("controller.phase")
        self._controller_context = controller.GetMyContextFromRoot(context)
        self._period = controller.config.period
        self.moments = GraspMoments()
        # The lowest point of the object is one of its hull's vertices (object frame).
        self._hull = (None if station.object_body is None else
                      np.asarray(station.grasp_object.mesh.convex_hull.vertices, float))
        self._bottom_at_lift: float | None = None
        # Per controller phase: simulated and wall seconds spent in it (`phase_real_time_rates`).
        self.phase_seconds: dict[str, list[float]] = {}

    def _pose(self) -> np.ndarray | None:
        if self._station.object_body is None:
            return None
        return self._station.object_pose(self._context).GetAsMatrix4()

    def _bottom(self, X_WO: np.ndarray) -> float:
        return float(np.min(self._hull @ X_WO[2, :3] + X_WO[2, 3]))

    def _touching(self) -> tuple[str, ...]:
        """What the hand's bodies are in contact with: "object", "table" (in that order)."""
        station = self._station
        plant, inspector = station.plant, station.scene_graph.model_inspector()
        results = station.diagram.GetOutputPort("plant.contact_results").Eval(
            station.diagram.GetMyContextFromRoot(self._context))
        hand = set(plant.GetBodyIndices(station.hand))
        named = {station.object_body.index(): "object", plant.GetBodyByName("table").index(): "table"}
        pairs = [{plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
                  for g in (results.hydroelastic_contact_info(i).contact_surface().id_M(),
                            results.hydroelastic_contact_info(i).contact_surface().id_N())}
                 for i in range(results.num_hydroelastic_contacts())]
        pairs += [{results.point_pair_contact_info(i).bodyA_index(), results.point_pair_contact_info(i).bodyB_index()}
                  for i in range(results.num_point_pair_contacts())]
        touched = {named[b] for pair in pairs if pair & hand for b in pair if b in named}
        return tuple(name for name in ("object", "table") if name in touched)

    def _phase(self) -> Phase:
        return Phase(int(self._phase_port.Eval(self._controller_context)[0]))

    def selected(self) -> None:
        """A grasp was selected: the moments taken from here on are of it (of the last attempt)."""
        self.moments = GraspMoments(X_WO_at_selection=self._pose())
        self._bottom_at_lift = None

    def advance_to(self, t_end: float) -> None:
        context, moments = self._context, self.moments
        while context.get_time() < t_end - 1e-9:
            before = self._phase()
            step = self._period if before in self._WATCHED else t_end - context.get_time()
            sim_start, wall_start = context.get_time(), time.perf_counter()
            try:
                self._simulator.AdvanceTo(min(t_end, context.get_time() + step))
            except SystemExit as diverged:
                # A state gone non-finite (an object knocked off the table and flung) fails a
                # Drake check inside a Python system's output, which reaches here as SystemExit:
                # this run's failure, not the process's end (an evaluation's worker would die).
                raise SimulationDiverged(f"the simulation diverged at t = {context.get_time():.2f} s: "
                                         f"{diverged}") from None
            spent = self.phase_seconds.setdefault(before.name.lower(), [0.0, 0.0])
            spent[0] += context.get_time() - sim_start
            spent[1] += time.perf_counter() - wall_start
            phase = self._phase()
            if self._station.object_body is None or phase not in (Phase.APPROACH, Phase.CLOSE, Phase.LIFT,
                                                                  Phase.HOLD):
                continue
            X_WO = self._pose()
            if phase == Phase.APPROACH and moments.X_WO_at_approach is None:
                moments.X_WO_at_approach = X_WO
            elif phase == Phase.CLOSE and moments.X_WO_at_close is None:
                moments.X_WO_at_close, moments.touching_at_close = X_WO, self._touching()
            elif phase == Phase.LIFT:
                if moments.X_WO_at_lift is None:
                    moments.X_WO_at_lift, self._bottom_at_lift = X_WO, self._bottom(X_WO)
                rise = self._bottom(X_WO) - self._bottom_at_lift
                moments.bottom_rise_in_lift = max(rise, moments.bottom_rise_in_lift or 0.0)
            elif phase == Phase.HOLD and moments.z_after_lift is None:
                moments.z_after_lift = float(X_WO[2, 3])


def grasp_evidence(controller: ControllerReport | None, X_WG, moments: GraspMoments, *, lifted: bool,
                   failure: str = "", rise_at_end: float = 0.0, z_rest: float | None = None,
                   min_held_load: float = ControllerConfig().min_held_load) -> LiftEvidence:
    """The plain data `vhgrasp.evaluation.lift_failures.classify_lift` judges a grasp by: the
    controller's report of it (None: no grasp was handed over), the selected X_WG (None: none),
    the true object's `moments` and the run's verdict; `z_rest`: the object's resting height."""
    rise_after_lift = None
    if moments.z_after_lift is not None and z_rest is not None:
        rise_after_lift = moments.z_after_lift - z_rest
    common = dict(lifted=lifted, failure=failure, X_WG=None if X_WG is None else np.asarray(X_WG, float),
                  min_held_load=min_held_load, rise_at_end=rise_at_end, rise_after_lift=rise_after_lift,
                  X_WO_at_selection=moments.X_WO_at_selection, X_WO_at_approach=moments.X_WO_at_approach,
                  X_WO_at_close=moments.X_WO_at_close,
                  X_WO_at_lift=moments.X_WO_at_lift, carried_rise=moments.bottom_rise_in_lift,
                  touching_at_close=tuple(moments.touching_at_close))
    if controller is None or X_WG is None:
        return LiftEvidence(**common)
    return LiftEvidence(
        **common, events=tuple((e.time, int(e.phase), e.note) for e in controller.events),
        controller_failure=controller.failure, force_stop=controller.grasp_contact_time is not None,
        X_WG_at_close=controller.grasp_pose_at_close, held_load=controller.held_load)


def offset_object(offset) -> Callable[[Station, object], None]:
    """A `disturb_after_selection` that moves the object by `offset` (m, world) where it lies,
    as if it had been pushed between the camera's look and the grasp."""
    offset = np.asarray(offset, float)

    def disturb(station: Station, context) -> None:
        X_WO = station.object_pose(context)
        plant = station.plant
        plant.SetFreeBodyPose(station.plant_context(context), station.object_body,
                              type(X_WO)(X_WO.rotation(), X_WO.translation() + offset))

    return disturb


@dataclass
class PipelineResult:
    report: PipelineReport
    lifted: bool
    lift_height: float  # object's rise above its resting height at the end (m)
    sim_time: float
    wall_time: float
    replay: Path | None = None
    # The true object surface (world frame) when S7 selected the grasp, for judging that grasp
    # afterwards (the force-closure ground truth of a lift trial); None when nothing was selected.
    truth_at_selection: object = None
    moments: GraspMoments = field(default_factory=GraspMoments)
    # Per controller phase ("approach", "lift", ...): (simulated, wall) seconds spent in it.
    phase_seconds: dict = field(default_factory=dict)
    z_rest: float | None = None  # the object's resting height when the camera looked (m)
    min_held_load: float = ControllerConfig().min_held_load  # the controller's empty-hand load (N)

    def lift_evidence(self) -> LiftEvidence:
        """What the controller reported of the grasp and where the object was, as plain data
        for `vhgrasp.evaluation.lift_failures.classify_lift`."""
        selected = self.report.selected
        return grasp_evidence(self.report.controller, None if selected is None else selected.X_WG, self.moments,
                              lifted=self.lifted, failure=self.report.failure or "", rise_at_end=self.lift_height,
                              z_rest=self.z_rest, min_held_load=self.min_held_load)

    @property
    def attempts(self) -> int:
        """Grasps tried (0: none was selected)."""
        return self.report.grasps

    @property
    def real_time_rate(self) -> float:
        return self.sim_time / self.wall_time

    def phase_real_time_rates(self) -> dict[str, float]:
        """Simulated over wall seconds per controller phase (the computing of S1..S7 falls in
        the phase the arm holds still in while it runs, idle or done)."""
        return {phase: sim / wall for phase, (sim, wall) in self.phase_seconds.items() if wall > 0.0}

    @property
    def outcome(self) -> str:
        if self.lifted:
            return f"lifted: the object is {self.lift_height * 100:.1f} cm above the table and held"
        reason = self.report.failure or "the object is not in the hand"
        return f"{NOT_LIFTED}{reason}"

    def summary(self) -> str:
        lines = ["stage        sim start  sim end   compute  note"]
        for r in self.report.stages:
            end = f"{r.sim_end:8.2f}" if r.sim_end is not None else "       -"
            lines.append(f"{r.stage:<12} {r.sim_start:8.2f}  {end}  {r.wall:6.2f} s  {r.note}")
        lines.append(f"touch contacts: {len(self.report.contacts)}; hypotheses: {self.report.hypotheses}")
        for k, attempt in enumerate(self.report.failed_attempts):
            lines.append(f"attempt {k + 1} failed at {attempt.time:.1f} s: {attempt.failure}; "
                         f"{len(attempt.felt)} contacts felt "
                         f"({', '.join(f'{d * 1000:.0f}' for d in attempt.felt_distance)} mm from the new view's "
                         f"estimate), {attempt.kept} kept")
        lines.append(f"outcome: {self.outcome}" + (f" (attempt {self.attempts})" if self.attempts > 1 else ""))
        if self.report.selected is not None:
            # How the execution went, as the lift evaluation records it (`vhgrasp.evaluation.lift_failures`).
            classified = classify_lift(self.lift_evidence())
            note = f" ({'; '.join(classified.notes)})" if classified.notes else ""
            line = f"lift class: {classified.failure_class}{note}"
            if np.isfinite(classified.position_error):
                line += (f"; grasp at closing {classified.position_error * 1000:.0f} mm, "
                         f"{classified.angle_error:.1f} deg from the plan "
                         f"({classified.approach_offset * 1000:+.0f} mm along the approach)")
            lines.append(line)
        lines.append(f"simulated {self.sim_time:.1f} s in {self.wall_time:.1f} s "
                     f"(real-time rate {self.real_time_rate:.2f})")
        rates = self.phase_real_time_rates()
        if rates:
            lines.append("real-time rate by phase: "
                         + ", ".join(f"{phase} {rate:.2f}" for phase, rate in rates.items()))
        if self.replay:
            lines.append(f"replay: {self.replay}")
        return "\n".join(lines)


def run_pipeline(config: PipelineConfig, replay: str | Path | None = None, meshcat=None,
                 realtime: bool = False, disturb_after_selection=None) -> PipelineResult:
    """One run of the pipeline until it finishes, fails or times out.

    Args:
        replay: write an offline HTML replay here (with the layers of `systems.layers`).
        meshcat: a live Meshcat (`systems.replay.make_meshcat()`) to draw into as the run goes,
            the layers each as soon as it is known; None: one is made only for a replay.
        realtime: pace the simulation at real time (for watching it live).
        disturb_after_selection: `f(station, context)`, called once, within 0.1 s of the first
            selection (a test's fault: e.g. `offset_object`, the object moved under the plan).
    """
    from systems.layers import draw_knowledge, frame_the_work

    live = meshcat is not None
    if meshcat is None and replay:
        meshcat = make_meshcat()
    pipeline = build_pipeline(config, meshcat=meshcat)
    context = pipeline.diagram.CreateDefaultContext()
    simulator = Simulator(pipeline.diagram, context)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    recorder = ReplayRecorder(pipeline.station.visualizer, meshcat) if replay else None
    if recorder:
        recorder.start()
    report_port = pipeline.diagram.GetOutputPort("pipeline.report")
    start = time.perf_counter()
    station = pipeline.station

    def object_height() -> float:
        return 0.0 if station.object_body is None else float(station.object_pose(context).translation()[2])

    witness = GraspWitness(station, pipeline.controller, simulator, context)
    z_rest, truth_at_selection, drawn, judged = None, None, None, 0
    while context.get_time() < config.timeout:
        witness.advance_to(context.get_time() + 0.1)
        report = report_port.Eval(context)
        if live and report.knowledge is not drawn:
            if drawn is None or drawn.surface_time is None:
                frame_the_work(meshcat, report.knowledge)
            draw_knowledge(meshcat, report.knowledge)
            drawn = report.knowledge
        if z_rest is None and report.stage >= Stage.PERCEIVE:
            z_rest = object_height()
        if report.grasps > judged and station.object_body is not None:
            # Within 0.1 s of the selection: the hand is still on its way, the object at rest.
            judged = report.grasps
            truth_at_selection = station.object_mesh_in_world(context)
            witness.selected()
            if disturb_after_selection is not None and judged == 1:
                disturb_after_selection(station, context)
        if report.stage in (Stage.FINISHED, Stage.FAILED):
            break
    wall = time.perf_counter() - start
    report = report_port.Eval(context)
    if report.stage not in (Stage.FINISHED, Stage.FAILED):
        report.failure = f"timeout after {config.timeout:.0f} s of simulated time"
    lift = object_height() - (object_height() if z_rest is None else z_rest)
    lifted = report.stage == Stage.FINISHED and lift >= SUCCESS_HEIGHT
    saved = recorder.save(replay, knowledge=report.knowledge) if recorder else None
    return PipelineResult(report=report, lifted=lifted, lift_height=lift, sim_time=context.get_time(),
                          wall_time=wall, replay=saved, truth_at_selection=truth_at_selection,
                          moments=witness.moments,
                          phase_seconds={phase: tuple(spent) for phase, spent in witness.phase_seconds.items()},
                          z_rest=z_rest, min_held_load=config.controller.min_held_load)
