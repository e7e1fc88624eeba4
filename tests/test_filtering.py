"""S5 geometric filtering: from above, table collision, reachability (map checked against IK)."""

from __future__ import annotations


import numpy as np
import pytest

from vhgrasp.grasping.filtering import (
    FilterConfig,
    FilterReport,
    ReachabilityGrid,
    ReachabilityMap,
    approach_angles_from_down,
    filter_hypotheses,
    ik_reachable,
    plan_and_filter,
    table_clearances,
)
from vhgrasp.scene.objects import ObjectLibrary
from vhgrasp.grasping.planners import (GraspHypothesis, PlannerInputError, plan_grasps, plan_surface_grasps,
                                       stack_poses)
from vhgrasp.grasping.planners.common import frames_from_approach_and_axis
from vhgrasp.grasping.quality import InvalidPoseError
from vhgrasp.robot.kinematics import ArmKinematics, RobotPlacement

OBJECT_XY = (0.66, -0.20)  # where the station puts the object (StationConfig.object_xy)


def _pose(approach, y_axis, position) -> np.ndarray:
    return frames_from_approach_and_axis(np.asarray(approach, float), np.asarray(y_axis, float),
                                         np.asarray(position, float))[0]


def _top_down(position, yaw: float = 0.0) -> np.ndarray:
    return _pose([0, 0, -1], [np.cos(yaw), np.sin(yaw), 0], position)


@pytest.fixture(scope="module")
def can_hypotheses(hand_geometry):
    mesh = ObjectLibrary().load("cylinder").mesh.apply_translation([*OBJECT_XY, 0.0])
    return plan_surface_grasps(mesh, hand_geometry=hand_geometry)


NO_REACH = FilterConfig(reachability="none")


@pytest.fixture(scope="module")
def free_arm() -> ArmKinematics:
    """The arm alone, no table: the map's agreement with IK is a property of the map, and the
    unconstrained IK keeps these tests short (the station's arm: tests/test_planning_system.py)."""
    return ArmKinematics(RobotPlacement(), obstacles=())


def test_planted_hypotheses_below_the_table_are_removed(hand_geometry):
    x, y = OBJECT_XY
    above = GraspHypothesis(_top_down([x, y, 0.25]))
    below = GraspHypothesis(_top_down([x, y, -0.02]))                   # GCP under the table top
    grazing = GraspHypothesis(_top_down([x, y, 0.074]))                  # open thumb tip 1 mm into it
    sideways_low = GraspHypothesis(_pose([1, 0, 0], [0, 0, 1], [x, y, 0.01]))  # palm/fingers dip below z = 0
    kept, report = filter_hypotheses([above, below, grazing, sideways_low],
                                     FilterConfig(reachability="none", from_above=False), hand_geometry)
    assert kept == [above]
    assert report == FilterReport(total=4, removed_direction=0, removed_table=3, removed_unreachable=0, kept=1)


def test_every_kept_hand_is_above_the_table(can_hypotheses, hand_geometry):
    kept, report = filter_hypotheses(can_hypotheses, FilterConfig(reachability="none", from_above=False),
                                     hand_geometry)
    assert report.removed_table > 0 and report.kept > 0
    assert table_clearances(stack_poses(kept), hand_geometry).min() >= 0.005
    removed = [h for h in can_hypotheses if not any(h is k for k in kept)]
    assert table_clearances(stack_poses(removed), hand_geometry).max() < 0.005


def test_kept_hands_do_not_cut_the_table_by_the_kinematic_hand(can_hypotheses, hand_geometry):
    from vhgrasp.robot.hand import KinematicHand

    hand = KinematicHand()
    kept, _ = filter_hypotheses(can_hypotheses, FilterConfig(reachability="none", from_above=False),
                                hand_geometry)
    points = hand.hand_surface_points(np.zeros(14), stack_poses(kept))
    assert points[..., 2].min() > 0.0


def test_from_above_keeps_the_cone_around_down():
    x, y = OBJECT_XY
    tilt = np.deg2rad(50)
    poses = [_top_down([x, y, 0.3]),
             _pose([np.sin(tilt), 0, -np.cos(tilt)], [0, 1, 0], [x, y, 0.3]),  # 50 deg off down
             _pose([1, 0, 0], [0, 0, 1], [x, y, 0.3]),                         # horizontal
             _pose([0, 0, 1], [1, 0, 0], [x, y, 0.3])]                         # from below
    np.testing.assert_allclose(np.rad2deg(approach_angles_from_down(np.stack(poses))), [0, 50, 90, 180], atol=1e-9)
    hypotheses = [GraspHypothesis(X) for X in poses]
    kept, report = filter_hypotheses(hypotheses, NO_REACH)
    assert kept == hypotheses[:2] and report.removed_direction == 2
    kept, report = filter_hypotheses(hypotheses, FilterConfig(reachability="none", max_approach_angle_deg=30))
    assert kept == hypotheses[:1] and report.removed_direction == 3
    kept, report = filter_hypotheses(hypotheses, FilterConfig(reachability="none", from_above=False))
    assert len(kept) == 4 and report.removed_direction == 0


def test_all_filtered_gives_an_empty_result_and_the_counts(free_arm):
    x, y = OBJECT_XY
    hypotheses = [GraspHypothesis(_pose([1, 0, 0], [0, 0, 1], [x, y, 0.3])),  # horizontal
                  GraspHypothesis(_top_down([x, y, -0.05])),                    # in the table
                  GraspHypothesis(_top_down([3.0, 3.0, 0.3]))]                  # 3 m away
    kept, report = filter_hypotheses(hypotheses, FilterConfig(reachability="ik"), reachability=free_arm)
    assert kept == []
    assert (report.removed_direction, report.removed_table, report.removed_unreachable) == (1, 1, 1)
    assert report.total == 3 and report.kept == 0
    assert "0/3 kept" in str(report)
    assert filter_hypotheses([], FilterConfig(), reachability=free_arm)[1] == FilterReport()


def test_reachability_by_ik_or_map_needs_the_arm():
    """No obstacle-free arm is built behind the caller's back: the modes that ask IK need one."""
    x, y = OBJECT_XY
    for mode in ("ik", "map"):
        with pytest.raises(ValueError, match="needs the arm"):
            filter_hypotheses([GraspHypothesis(_top_down([x, y, 0.25]))], FilterConfig(reachability=mode))
    with pytest.raises(TypeError, match="ArmKinematics"):
        ReachabilityMap(RobotPlacement(), persistent=False)


def test_bad_input_is_refused():
    hypothesis = GraspHypothesis(_top_down([0.6, -0.2, 0.2]))
    hypothesis.X_WG = hypothesis.X_WG * 1.5  # edited after construction: no longer rigid
    with pytest.raises(InvalidPoseError):
        filter_hypotheses([hypothesis], NO_REACH)
    with pytest.raises(PlannerInputError, match="not a GraspHypothesis"):
        filter_hypotheses([np.eye(4)], NO_REACH)
    with pytest.raises(ValueError, match="reachability"):
        FilterConfig(reachability="maybe")


# --------------------------------------------------------------------------
# Reachability
# --------------------------------------------------------------------------


def test_cells_round_trip_through_their_centre_poses(tmp_path, free_arm):
    reach = ReachabilityMap(free_arm, cache_path=tmp_path / "map.npz", persistent=False)
    rng = np.random.default_rng(0)
    cells = rng.integers(0, np.prod(reach.grid.shape) * reach.grid.num_directions * reach.grid.num_rolls, 50)
    centres = np.stack([reach.cell_pose(c) for c in cells])
    np.testing.assert_array_equal(reach.cells(centres), cells)
    assert reach.cells(_top_down([5.0, 0.0, 0.0])[None])[0] == -1


def _random_grasp_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """Grasps as the pipeline makes them: around the object, approach within 60 deg of down."""
    poses = []
    for _ in range(n):
        p = np.array([*OBJECT_XY, 0.0]) + rng.uniform([-0.12, -0.12, 0.03], [0.12, 0.12, 0.25])
        tilt, azimuth, roll = np.arccos(rng.uniform(0.5, 1.0)), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
        approach = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
        helper = np.cross(approach, [1.0, 0, 0])
        helper /= np.linalg.norm(helper)
        y = np.cos(roll) * helper + np.sin(roll) * np.cross(approach, helper)
        poses.append(_pose(approach, y, p))
    return np.stack(poses)


def test_reachability_map_agrees_with_direct_ik(tmp_path, free_arm):
    kinematics = free_arm
    reach = ReachabilityMap(kinematics, cache_path=tmp_path / "map.npz")
    poses = _random_grasp_poses(60, np.random.default_rng(7))
    from_map = reach.reachable(poses)
    direct = np.array([ik_reachable(kinematics, X) for X in poses])
    agreement = (from_map == direct).mean()
    assert agreement >= 0.9, f"map/IK agreement {agreement:.2f}"
    assert 0 < direct.sum() < len(direct)  # the sample has both kinds: agreement is informative
    # The cells were saved atomically: a fresh map reads them and computes no cell again (IK
    # only for query poses in boundary cells).
    again = ReachabilityMap(kinematics, cache_path=tmp_path / "map.npz")
    assert again.known_cells == reach.known_cells > 0
    np.testing.assert_array_equal(again.reachable(poses), from_map)
    assert again.ik_calls == again.boundary_queries < len(poses) / 2
    assert not list(tmp_path.glob("*.tmp*"))


def test_reachability_map_key_depends_on_the_placement_and_the_obstacles(tmp_path, free_arm):
    from systems.station import StationConfig, station_kinematics

    a = ReachabilityMap(free_arm, persistent=False)
    b = ReachabilityMap(ArmKinematics(RobotPlacement(base_xyz=(0.1, 0.0, -0.8)), obstacles=()), persistent=False)
    c = ReachabilityMap(free_arm, grid=ReachabilityGrid(position_step=0.05), persistent=False)
    # The same placement with the table: other IK answers, so another cache file.
    d = ReachabilityMap(station_kinematics(StationConfig()), persistent=False)
    assert d.placement == a.placement
    assert len({a.key(), b.key(), c.key(), d.key()}) == 4


def test_filter_with_the_map_removes_unreachable_grasps(tmp_path, can_hypotheses, hand_geometry, free_arm):
    reach = ReachabilityMap(free_arm, cache_path=tmp_path / "map.npz")
    kept, report = filter_hypotheses(can_hypotheses, FilterConfig(reachability="map"), hand_geometry, reach)
    assert report.kept == len(kept) > 0
    assert report.removed_unreachable > 0  # some rolls of top grasps put the wrist out of range
    assert report.total == report.kept + report.removed_direction + report.removed_table + report.removed_unreachable
    assert reach.reachable(stack_poses(kept)).all()
    # Direct IK (the default mode) keeps nearly the same set.
    kept_ik, _ = filter_hypotheses(can_hypotheses, FilterConfig(), hand_geometry, reach.kinematics)
    same = len({id(h) for h in kept} & {id(h) for h in kept_ik})
    assert same >= 0.8 * max(len(kept), len(kept_ik))


@pytest.mark.parametrize("name, angle", [("drill", 65.0), ("spray_bottle", 30.0), ("box", 90.0)])
def test_the_direction_rule_inside_s4_keeps_what_filtering_afterwards_keeps(name, angle, hand_geometry):
    """plan_and_filter skips the start poses outside the cone before their back-off: the kept
    hypotheses (poses, planners, metadata, order) are those of planning everything, then S5."""
    mesh = ObjectLibrary().load(name).mesh.apply_translation([*OBJECT_XY, 0.0])
    config = FilterConfig(max_approach_angle_deg=angle, reachability="none")
    kept, report = plan_and_filter(mesh, config, hand_geometry=hand_geometry, seed=3)
    everything = plan_grasps(mesh, hand_geometry=hand_geometry, seed=3)
    expected, full_report = filter_hypotheses(everything, config, hand_geometry)
    assert full_report.removed_direction > 0 and report.removed_direction == 0
    assert len(kept) == len(expected) == report.kept > 0
    np.testing.assert_array_equal(stack_poses(kept), stack_poses(expected))
    assert [h.planner for h in kept] == [h.planner for h in expected]
    assert {h.planner for h in everything} == {"surface", "skeleton"}  # both planners' skipping is checked
    for ours, theirs in zip(kept, expected):
        assert ours.metadata.keys() == theirs.metadata.keys()
        for key in ours.metadata:
            np.testing.assert_array_equal(ours.metadata[key], theirs.metadata[key])


def test_the_reachability_rule_answers_the_filter_and_s7_in_each_mode(monkeypatch):
    """What answers S5's reachability in each mode: the arm for the filter's IK (and in "lazy",
    where the filter leaves it to S7), a map built on the arm in "map", nothing in "none"; and S7's
    question, the IK in "lazy" alone (built once), True in the other modes, where the filter
    already applied the rule or it is off."""
    from types import SimpleNamespace

    from vhgrasp.grasping import filtering
    from vhgrasp.grasping.filtering import ReachabilityRule

    arm = SimpleNamespace(name="the station's arm")  # the rule hands it on and never asks it itself
    built = []
    monkeypatch.setattr(filtering, "ik_reachability", lambda kinematics: built.append(kinematics) or
                        (lambda X_WG: X_WG[2, 3] > 0.1))
    maps = []
    monkeypatch.setattr(filtering, "ReachabilityMap", lambda kinematics: maps.append(kinematics) or "map")
    high, low = np.eye(4), np.eye(4)
    high[2, 3], low[2, 3] = 0.2, 0.05
    assert ReachabilityRule("none", arm).for_filter() is None
    assert ReachabilityRule("ik", arm).for_filter() is arm and ReachabilityRule("lazy", arm).for_filter() is arm
    by_map = ReachabilityRule("map", arm)
    assert by_map.for_filter() == "map" and by_map.for_filter() == "map" and maps == [arm]  # built once
    for mode in ("none", "ik", "map"):
        assert ReachabilityRule(mode, arm).admissible(low)
    assert built == []
    lazy = ReachabilityRule("lazy", arm)
    assert lazy.admissible(high) and not lazy.admissible(low) and built == [arm]
    with pytest.raises(ValueError, match="reachability must be"):
        ReachabilityRule("sometimes", arm)
    with pytest.raises(ValueError, match="built on"):
        ReachabilityRule("map", arm, reachability_map=SimpleNamespace(kinematics=SimpleNamespace()))
