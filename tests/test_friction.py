"""The one friction table (vhgrasp/grasping/friction.py): pairs to geometry coefficients, the ground
truth's mu, YAML. The built station's combined coefficients: tests/test_station.py."""

import pytest
from pydrake.multibody.plant import CalcContactFrictionFromSurfaceProperties, CoulombFriction

from vhgrasp.grasping.baseline import BaselineConfig
from vhgrasp.config import ConfigError, load_config
from vhgrasp.grasping.friction import PAD_OBJECT_FRICTION, FrictionConfig, combined_friction
from vhgrasp.robot.hand import HAND_CONTACT_MODEL
from vhgrasp.robot.station_config import StationConfig


def drake_combined(mu1: float, mu2: float) -> float:
    combined = CalcContactFrictionFromSurfaceProperties(CoulombFriction(mu1, mu1), CoulombFriction(mu2, mu2))
    assert combined.static_friction() == pytest.approx(combined.dynamic_friction())
    return combined.static_friction()


@pytest.mark.parametrize("pairs", [(1.0, 0.8, 0.8), (1.0, 0.6, 0.8), (0.7, 0.5, 1.2), (1.0, 1.0, 1.0)])
def test_the_geometry_coefficients_combine_in_drake_to_the_three_pairs(pairs):
    config = FrictionConfig(*pairs)
    mu = config.geometry_coefficients()
    assert drake_combined(mu.pad, mu.object) == pytest.approx(config.pad_object, rel=1e-12)
    assert drake_combined(mu.object, mu.table) == pytest.approx(config.object_table, rel=1e-12)
    assert drake_combined(mu.pad, mu.table) == pytest.approx(config.pad_table, rel=1e-12)
    assert combined_friction(mu.pad, mu.object) == pytest.approx(drake_combined(mu.pad, mu.object), rel=1e-12)


def test_the_default_table_keeps_the_pads_and_moves_the_objects_and_the_table():
    """Pads keep the URDF's 1.0; objects go from 0.8 to 1.0 (pad-object 0.889 -> 1.0), the
    table from 0.8 to 2/3 (object-table stays 0.8)."""
    mu = FrictionConfig().geometry_coefficients()
    assert (mu.pad, mu.object, mu.table) == pytest.approx((1.0, 1.0, 2.0 / 3.0), rel=1e-12)


def test_the_ground_truth_takes_its_mu_from_the_tables_default_and_it_is_unchanged():
    # 1.0: the training labels and the shipped network were made with it.
    assert HAND_CONTACT_MODEL.mu == PAD_OBJECT_FRICTION == FrictionConfig().pad_object == 1.0
    assert BaselineConfig().model.mu == PAD_OBJECT_FRICTION
    assert StationConfig().friction == FrictionConfig()


@pytest.mark.parametrize("pairs, words", [
    ((1.0, 0.2, 1.0), "no pad coefficient gives these pairs"),  # 1/0.2 = 5 > 1/1 + 1/1
    ((0.2, 1.0, 1.0), "no table coefficient"),
    ((1.0, 0.8, 0.0), "'friction.pad_table' must be a positive number"),
    ((-1.0, 0.8, 0.8), "'friction.pad_object' must be a positive number"),
])
def test_pairs_no_geometries_give_are_refused_in_one_line(pairs, words):
    with pytest.raises(ConfigError, match=words) as error:
        FrictionConfig(*pairs)
    assert "\n" not in str(error.value)


def test_the_table_loads_from_a_station_file_and_the_old_table_friction_is_gone(tmp_path):
    path = tmp_path / "station.yaml"
    path.write_text("friction:\n  pad_table: 0.7\n")
    config = load_config(StationConfig, filename=path)
    assert config.friction == FrictionConfig(pad_table=0.7)
    path.write_text("table:\n  friction: 0.5\n")
    with pytest.raises(ConfigError, match="unknown setting 'table.friction'"):
        load_config(StationConfig, filename=path)
    path.write_text("friction:\n  object_table: 0.1\n")
    with pytest.raises(ConfigError, match="no pad coefficient"):
        load_config(StationConfig, filename=path)
