"""`vhgrasp world`: the scripted grasp in contact, its replay, and its errors."""

import dataclasses

import pytest

from apps.cli import main
from apps.world import UnreachableError, run_world
from systems.station import StationConfig
from vhgrasp.robot import armar6


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    replay = tmp_path_factory.mktemp("replay") / "world.html"
    return run_world(StationConfig(), replay=replay)


def test_hand_closes_fully_in_the_air_and_wraps_the_can(world):
    assert min(world.hand_closed_in_air) > armar6.FINGER_CLOSED - 0.05
    # On the can, contact stops some proximal joints well before the limit.
    proximal = [world.hand_closed_on_object[armar6.HAND_JOINT_NAMES.index(f"{f}_joint_1")]
                for f in ("index", "middle", "ring")]
    assert min(proximal) < 1.2


def test_scripted_grasp_lifts_and_holds_the_can(world):
    assert world.held
    assert world.lift_height > 0.10


def test_replay_holds_the_animation(world):
    html = world.replay.read_text()
    assert len(html) > 100_000
    assert "<html" in html.lower()
    # The recorded animation is inlined: Meshcat's "set_animation" command with keyframes.
    assert "set_animation" in html


def test_unreachable_object_is_reported():
    # The table's far corner: even the scripted grasp near the can's top is out of reach there.
    far = dataclasses.replace(StationConfig(), object_xy=(1.21, 0.4))
    with pytest.raises(UnreachableError, match="out of the arm's reach"):
        run_world(far)


def test_cli_unknown_object_lists_the_available_ones(capsys):
    assert main(["world", "--object", "teapot"]) == 2
    err = capsys.readouterr().err
    assert "unknown object 'teapot'" in err and "cylinder" in err


def test_cli_lists_objects(capsys):
    assert main(["objects"]) == 0
    assert "spray_bottle" in capsys.readouterr().out.split()
