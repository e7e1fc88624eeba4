"""The structured-light depth noise model (vhgrasp/perception/depth_noise.py)."""

import dataclasses
import math

import numpy as np
import pytest

from vhgrasp.perception.depth_noise import (DepthNoiseConfig, DepthNoiseError, axial_sigma, incidence_angles,
                                            noisy_depth)

INTRINSICS = (500.0, 500.0, 79.5, 59.5)  # a 160 x 120 image
SENSOR = DepthNoiseConfig(enabled=True)
AXIAL_ONLY = DepthNoiseConfig(enabled=True, lateral_sigma_px=0.0, quantisation=0.0)


def plane(depth_at_centre: float, tilt_deg: float = 0.0, shape=(120, 160)) -> np.ndarray:
    """The depth image of a plane through (0, 0, d), turned by tilt about the camera's y axis."""
    fx, _, cx, _ = INTRINSICS
    u = np.arange(shape[1], dtype=float)[None, :].repeat(shape[0], axis=0)
    slope = math.tan(math.radians(tilt_deg))
    # Points (x, y, z) = z ((u - cx) / fx, ., 1) with z = d + slope * x.
    return depth_at_centre / (1.0 - slope * (u - cx) / fx)


def test_axial_noise_grows_with_the_square_of_the_distance():
    rng = np.random.default_rng(0)
    for z in (0.5, 1.0, 2.0):
        noisy = noisy_depth(plane(z), INTRINSICS, rng, AXIAL_ONLY)
        expected = axial_sigma(np.array(z), np.array(0.0), AXIAL_ONLY)
        assert np.std(noisy - z) == pytest.approx(expected, rel=0.05)
        assert abs(np.mean(noisy - z)) < 0.1 * expected
    assert axial_sigma(np.array(2.0), np.array(0.0), AXIAL_ONLY) > 3 * axial_sigma(np.array(0.5), np.array(0.0),
                                                                                    AXIAL_ONLY)


def test_depth_is_quantised_in_disparity_steps():
    config = DepthNoiseConfig(enabled=True, lateral_sigma_px=0.0)
    noisy = noisy_depth(plane(1.0), INTRINSICS, np.random.default_rng(1), config)
    step = config.quantisation * 1.0**2
    assert step == pytest.approx(0.0029, abs=0.0001)
    # Around 1 m the readings are a few levels 2.9 mm apart.
    levels = np.unique(np.round(noisy, 7))
    assert 3 <= len(levels) < 12
    np.testing.assert_allclose(np.diff(levels), step, rtol=0.02)


def test_grazing_surfaces_give_no_return():
    rng = np.random.default_rng(2)
    steep = noisy_depth(plane(1.0, tilt_deg=85.0), INTRINSICS, rng, SENSOR)
    assert np.isinf(steep[5:-5, 70:90]).all()  # about the optical axis, 83-87 degrees
    facing = noisy_depth(plane(1.0, tilt_deg=30.0), INTRINSICS, rng, SENSOR)
    assert np.isfinite(facing[2:-2, 2:-2]).all()
    theta = incidence_angles(plane(1.0, tilt_deg=30.0), *INTRINSICS)
    assert np.nanmedian(theta) == pytest.approx(math.radians(30.0), abs=math.radians(3.0))


def test_lateral_noise_frays_depth_edges_only():
    depth = np.full((120, 160), 1.0)
    depth[:, 80:] = 1.5  # a step edge between columns 79 and 80
    config = DepthNoiseConfig(enabled=True, axial_base=0.0, axial_quadratic=0.0, axial_angle=0.0, quantisation=0.0)
    noisy = noisy_depth(depth, INTRINSICS, np.random.default_rng(3), config)
    changed = noisy != depth
    assert changed[:, 77:83].mean() > 0.1  # pixels beside the edge read the other side
    assert not changed[:, :70].any() and not changed[:, 90:].any()


def test_no_return_stays_no_return_and_disabled_is_the_rendering():
    depth = plane(1.0)
    depth[:10] = np.inf
    depth[-10:] = 0.0
    noisy = noisy_depth(depth, INTRINSICS, np.random.default_rng(4), AXIAL_ONLY)
    assert np.isinf(noisy[:10]).all() and np.isinf(noisy[-10:]).all()
    off = noisy_depth(depth, INTRINSICS, np.random.default_rng(4), dataclasses.replace(AXIAL_ONLY, enabled=False))
    np.testing.assert_array_equal(off, depth)


def test_one_seed_one_image():
    depth = plane(0.8).astype(np.float32)
    a = noisy_depth(depth, INTRINSICS, np.random.default_rng(5), SENSOR)
    b = noisy_depth(depth, INTRINSICS, np.random.default_rng(5), SENSOR)
    c = noisy_depth(depth, INTRINSICS, np.random.default_rng(6), SENSOR)
    assert a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()


@pytest.mark.parametrize("field, value", [("axial_base", -0.001), ("max_incidence_deg", 95.0), ("seed", -1),
                                          ("lateral_sigma_px", float("nan"))])
def test_bad_settings_are_named(field, value):
    assert DepthNoiseConfig().enabled  # the sensor as it is, unless perfect depth is asked for
    with pytest.raises(DepthNoiseError, match=field):
        DepthNoiseConfig(**{field: value})
    with pytest.raises(DepthNoiseError, match="H, W"):
        noisy_depth(np.zeros(5), INTRINSICS, np.random.default_rng(0))
