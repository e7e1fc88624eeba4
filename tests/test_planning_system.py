"""systems/planning.py: the GPIS in, filtered and baseline-scored grasps out, in a Diagram."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from systems.planning import PlanningSystem
from systems.station import StationConfig, TableConfig, station_kinematics, station_obstacles
from vhgrasp.grasping.baseline import baseline_scores
from vhgrasp.grasping.decision import PlanningConfig
from vhgrasp.grasping.filtering import FilterConfig, FilterReport, filter_hypotheses
from vhgrasp.grasping.planners import SurfacePlannerConfig, plan_grasps, stack_poses

# Fewer surface samples than the default keep the IK of the filter short (~30 hypotheses).
CONFIG = PlanningConfig(surface=SurfacePlannerConfig(num_points=32, num_rolls=4))


@pytest.fixture(scope="module")
def gpis():
    from apps.reconstruct import observe

    return observe(StationConfig(), touches=1).gpis


@pytest.fixture(scope="module")
def kinematics():
    return station_kinematics(StationConfig())


def _evaluate(gpis, system: PlanningSystem):
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(gpis)))
    planning = builder.AddSystem(system)
    builder.Connect(source.get_output_port(0), planning.GetInputPort("gpis"))
    builder.ExportOutput(planning.GetOutputPort("hypotheses"), "hypotheses")
    builder.ExportOutput(planning.GetOutputPort("filter_report"), "filter_report")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return (diagram.GetOutputPort("hypotheses").Eval(context),
            diagram.GetOutputPort("filter_report").Eval(context))


def test_system_output_equals_the_functions_called_directly(gpis, kinematics):
    hypotheses, report = _evaluate(gpis, PlanningSystem(CONFIG, kinematics=kinematics))
    # By hand: the mesh, both planners on every direction, S5 with IK, the baseline on the same mesh.
    mesh = gpis.surface_mesh(CONFIG.mesh_resolution)
    planned = plan_grasps(mesh, CONFIG.surface, CONFIG.skeleton, seed=CONFIG.seed)
    kept, direct_report = filter_hypotheses(planned, CONFIG.filter, reachability=kinematics)
    # The system applies the direction rule inside S4 (plan_and_filter): the same hypotheses
    # are kept; those the rule removes are never planned.
    assert direct_report.removed_direction > 0 and report.removed_direction == 0
    assert report.total == direct_report.total - direct_report.removed_direction
    assert (report.removed_table, report.removed_unreachable, report.kept) == \
        (direct_report.removed_table, direct_report.removed_unreachable, direct_report.kept)
    assert len(hypotheses) == len(kept) >= 5, report
    np.testing.assert_array_equal(stack_poses(hypotheses), stack_poses(kept))
    scores = np.array([h.score for h in hypotheses])
    np.testing.assert_array_equal(scores, baseline_scores(kept, mesh, CONFIG.baseline))
    assert np.all(np.isfinite(scores)) and (scores > 0).any()
    # The filter's rules hold for what comes out: from above, reachable (IK ran).
    assert all(h.approach[2] <= -np.cos(np.deg2rad(CONFIG.filter.max_approach_angle_deg)) + 1e-9
               for h in hypotheses)
    assert [h.metadata.get("back_off") for h in hypotheses] == [h.metadata.get("back_off") for h in kept]


def test_all_filtered_gives_an_empty_list_and_the_report(gpis, kinematics):
    above_everything = dataclasses.replace(CONFIG, filter=FilterConfig(table_z=1.0, reachability="none"))
    hypotheses, report = _evaluate(gpis, PlanningSystem(above_everything, kinematics=kinematics))
    assert hypotheses == []
    assert isinstance(report, FilterReport) and report.kept == 0 and report.total > 0
    assert report.removed_direction + report.removed_table == report.total and report.removed_table > 0


def test_the_map_mode_answers_from_a_map_on_the_systems_own_arm(kinematics):
    by_map = dataclasses.replace(CONFIG, filter=FilterConfig(reachability="map"))
    planning = PlanningSystem(by_map, kinematics=kinematics)
    assert planning.reachability().kinematics is kinematics
    assert PlanningSystem(CONFIG, kinematics=kinematics).reachability() is kinematics
    with pytest.raises(TypeError, match="kinematics"):
        PlanningSystem(CONFIG)


def test_every_arm_of_a_pipeline_and_of_the_evaluation_sees_the_station_table(tmp_path, monkeypatch):
    """One robot: the controller's kinematics, the planning system's reachability (S5 and S7's
    lazy IK), the motion planning's (what S2 and S7 ask the controller can do) and the
    evaluation's IK are the station's arm, with its table.
    The table is moved off its default, so that an arm built from a default StationConfig()
    (a second table) fails here as an arm built without one does."""
    from apps.cli import main
    from systems.pipeline import PipelineConfig, build_pipeline
    from vhgrasp.evaluation import evaluate

    station = dataclasses.replace(StationConfig(), table=TableConfig(centre_xy=(0.80, -0.10)))
    table = station_obstacles(station)
    assert table != station_obstacles(StationConfig())
    pipeline = build_pipeline(PipelineConfig(station=station, touches=1, scorer="baseline"))
    planning = pipeline.diagram.GetSubsystemByName("planning")
    arms = {"controller": pipeline.controller.kinematics, "planning": planning.kinematics,
            "planning reachability": planning.reachability(), "motion planning": pipeline.controller.motion.kinematics}
    for name, arm in arms.items():
        assert arm.obstacles == table, f"the {name}'s arm does not see the station's table"
        assert arm.placement == station.robot, name
    assert len({id(arm) for arm in arms.values()}) == 1  # one arm, built once

    # `vhgrasp evaluate` (fc mode) hands the evaluation the station's kinematics.
    wired = {}

    def record(config, observe_fn, *, station_config_fn, kinematics_fn, **kwargs):
        wired.update(kinematics_fn=kinematics_fn, station_config_fn=station_config_fn)
        return 0

    monkeypatch.setattr(evaluate, "run_evaluate", record)
    assert main(["evaluate", "--mode", "fc", "--out", str(tmp_path / "report"), "--no-progress"]) == 0
    assert wired["station_config_fn"](object_name="box", objects_dir=None, object_seed=2) == dataclasses.replace(
        StationConfig(), object_name="box", object_seed=2)
    assert wired["kinematics_fn"](station).obstacles == table
    with pytest.raises(TypeError, match="kinematics_fn"):
        evaluate.evaluate_objects(["sphere"], lambda config, touches, seed=0: None, evaluate.EvaluationConfig(),
                                  station_config_fn=StationConfig, progress=False)
