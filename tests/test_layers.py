"""What the robot knows, drawn in Meshcat (systems/layers.py) and the live view's flags."""

import argparse

import numpy as np
import pytest

from systems.layers import LAYERS, RunKnowledge, draw_knowledge, layer_path, legend_html
from systems.replay import make_meshcat
from vhgrasp.geometry import fibonacci_sphere
from vhgrasp.perception.gpis import Gpis

CENTRE = np.array([0.6, -0.1, 0.05])


@pytest.fixture(scope="module")
def knowledge():
    directions = fibonacci_sphere(80)
    seen = directions[:, 0] < 0.2  # the camera's side of a ball
    points, normals = CENTRE + 0.05 * directions[seen], directions[seen]
    camera_only = Gpis.fit(points, normals)
    contact = CENTRE + [0.05, 0.0, 0.0]
    with_touch = Gpis.fit(points, normals, contacts=[contact])
    poses = np.repeat(np.eye(4)[None], 6, axis=0)
    poses[:, :3, 3] = CENTRE + np.linspace(-0.02, 0.02, 6)[:, None] * [1.0, 0.0, 0.0] + [0.0, 0.0, 0.06]
    poses[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (z) downwards
    return RunKnowledge(
        surface_points=points, surface_normals=normals, surface_time=0.5,
        touch_lines=((contact + [0.1, 0.0, 0.0], contact - [0.02, 0.0, 0.0]),), touches_time=0.55,
        touch_scores=((CENTRE + 0.05 * directions[~seen], np.linspace(-1.0, 2.0, int((~seen).sum()))),
                      (CENTRE + 0.05 * directions[~seen][:3], np.array([0.0, 0.5, 1.0]))),
        touch_rule="variance",
        contacts=contact[None], contacts_time=8.0,
        estimates=((0.55, camera_only), (8.0, with_touch)),
        hypothesis_poses=poses, hypothesis_scores=np.linspace(0.1, 0.9, 6), score_name="dnn", hypotheses_time=8.1,
        selected_pose=poses[-1], pregrasp_distance=0.15, selected_time=8.1)


def test_every_layer_is_drawn_under_its_path(knowledge):
    meshcat = make_meshcat()
    shown = draw_knowledge(meshcat, knowledge)
    for layer in LAYERS:
        assert meshcat.HasPath(layer_path(layer)), layer
    for path in ("camera_points/points", "camera_points/normals", "touches/planned", "touches/contacts/0",
                 "estimate/0", "estimate/1", "hypotheses/top/0", "selected/pregrasp"):
        assert meshcat.HasPath(f"/vhgrasp/{path}"), path
    assert not meshcat.HasPath("/vhgrasp/touches/contacts/1")  # one contact, one marker
    assert shown["/vhgrasp/estimate/1"] == 8.0 and shown["/vhgrasp/selected"] == 8.1
    assert shown["score_range"] == pytest.approx((0.1, 0.9))
    lo, hi = shown["std_range"]
    assert 0.0 <= lo < hi  # the unseen side is less certain than the seen one


def test_the_animation_shows_each_layer_from_its_time_and_replaces_the_estimate(knowledge):
    from pydrake.geometry import MeshcatAnimation

    animation = MeshcatAnimation(64.0)
    calls = []

    class Recording:
        def frame(self, t):
            return animation.frame(t)

        def SetProperty(self, frame, path, name, value):  # noqa: N802 (Drake's name)
            calls.append((frame, path, name, value))

    draw_knowledge(make_meshcat(), knowledge, Recording())
    keys = {}
    for frame, path, name, value in calls:
        assert name == "visible"
        keys.setdefault(path, []).append((frame, value))
    assert keys["/vhgrasp/estimate/0"] == [(0, False), (animation.frame(0.55), True), (animation.frame(8.0), False)]
    assert keys["/vhgrasp/estimate/1"] == [(0, False), (animation.frame(8.0), True)]
    assert keys["/vhgrasp/camera_points"] == [(0, False), (animation.frame(0.5), True)]
    assert keys["/vhgrasp/touches/contacts"] == [(0, False), (animation.frame(8.0), True)]
    # The rule's scores of the first touch while it is planned; the second touch's toggled on by hand.
    assert keys["/vhgrasp/touches/rule_score/0"] == [(0, False), (animation.frame(0.55), True),
                                                     (animation.frame(8.0), False)]
    assert keys["/vhgrasp/touches/rule_score/1"] == [(0, False)]


def test_the_touch_rules_scores_are_drawn_and_named_in_the_legend(knowledge):
    meshcat = make_meshcat()
    shown = draw_knowledge(meshcat, knowledge)
    assert meshcat.HasPath("/vhgrasp/touches/rule_score/0") and meshcat.HasPath("/vhgrasp/touches/rule_score/1")
    assert shown["touch_score_range"] == pytest.approx((-1.0, 2.0))
    legend = legend_html(shown)
    assert "rule 'variance'" in legend and "-1.00" in legend and "2.00" in legend
    assert "rule '" not in legend_html(draw_knowledge(make_meshcat(), RunKnowledge(touch_lines=knowledge.touch_lines)))


def test_nothing_known_draws_nothing():
    meshcat = make_meshcat()
    assert draw_knowledge(meshcat, RunKnowledge()) == {}
    assert not meshcat.HasPath("/vhgrasp/estimate")


def test_knowledge_is_shared_not_copied_and_replaced_not_changed(knowledge):
    import copy

    assert copy.deepcopy(knowledge) is knowledge
    later = knowledge.learned(selected_time=9.0)
    assert later is not knowledge and knowledge.selected_time == 8.1
    assert knowledge.with_estimate(9.0, knowledge.estimates[-1][1]) is knowledge  # the same estimate again


def test_legend_names_the_colour_scales(knowledge):
    html = legend_html({"std_range": (0.01, 0.5), "score_range": (0.2, 0.9)})
    assert "0.01" in html and "0.50" in html and "0.20" in html and "0.90" in html


def test_the_live_view_is_opt_in_and_prints_its_url(capsys):
    from apps.cli import _live_meshcat, build_parser

    assert _live_meshcat(argparse.Namespace(meshcat=False)) is None
    meshcat = _live_meshcat(argparse.Namespace(meshcat=True))
    assert meshcat is not None and f"{meshcat.web_url()}" in capsys.readouterr().out
    assert "localhost" in meshcat.web_url()
    for command in ("run", "demo", "world"):
        args = build_parser().parse_args([command, "--meshcat", "--realtime"])
        assert args.meshcat and args.realtime
        assert not build_parser().parse_args([command]).meshcat
