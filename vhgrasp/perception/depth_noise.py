"""The depth noise of a structured-light RGB-D sensor (Kinect / PrimeSense class, as in ARMAR-6's
head), applied to a rendered depth image.

`noisy_depth(depth, intrinsics, rng, config)` turns a perfect rendering into what such a sensor
returns, in this order:

1. **No return at grazing incidence**: where the surface is seen at more than
   `max_incidence_deg` from its normal (the projected pattern is too stretched to decode), the
   pixel holds no return.
2. **Lateral noise**: every pixel reads the depth of a neighbour displaced by a Gaussian of
   `lateral_sigma_px` pixels (rounded), which frays depth edges as the sensor's correlation window does.
3. **Axial noise** (Nguyen, Izadi and Lovell 2012, the Kinect): a Gaussian of
   sigma_z = a + b (z - z0)^2 + c theta^2 / (sqrt(z) (pi/2 - theta)^2), theta the incidence angle
   (a = 1.2 mm, b = 1.9 mm/m^2, z0 = 0.4 m, c = 0.1 mm m^0.5).
4. **Quantisation**: depth comes from disparity in 1/8 pixel steps, so it takes only the depths
   of whole steps, `quantisation * z^2` apart (focal length 580 px, baseline 7.5 cm: 2.9 mm at 1 m).

Pixels without a return are +inf (Drake's "too far"), as the renderer marks them. The noise is a
function of the image and the generator alone: one seed, one image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DepthNoiseConfig", "DepthNoiseError", "noisy_depth", "axial_sigma", "incidence_angles"]


class DepthNoiseError(ValueError):
    """Unusable depth-noise settings or input; the message says which."""


@dataclass(frozen=True)
class DepthNoiseConfig:
    """The sensor's noise, on by default; `enabled: False` gives the perfect rendering (the
    named scenario configs/perfect_depth.yaml).

    Args:
        enabled: apply the noise (what ARMAR-6's head camera gives; off only to separate the
            sensor's share of an effect from the rest).
        axial_base, axial_quadratic, axial_reference, axial_angle: a [m], b [m^-1], z0 [m] and
            c [m^1.5] of the axial standard deviation (module docstring).
        lateral_sigma_px: standard deviation of the lateral displacement [pixels].
        max_incidence_deg: beyond this angle between the ray and the surface normal, no return.
        quantisation: depth step per squared metre of depth [1/m] (0: no quantisation).
        seed: the noise's seed; a frame's noise also depends on its time (DepthNoiseSystem).
    """

    enabled: bool = True
    axial_base: float = 0.0012
    axial_quadratic: float = 0.0019
    axial_reference: float = 0.4
    axial_angle: float = 0.0001
    lateral_sigma_px: float = 0.8
    max_incidence_deg: float = 80.0
    quantisation: float = 0.125 / (580.0 * 0.075)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("axial_base", "axial_quadratic", "axial_angle", "lateral_sigma_px", "quantisation"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise DepthNoiseError(f"'depth_noise.{name}' must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.axial_reference, (int, float)) and math.isfinite(self.axial_reference)):
            raise DepthNoiseError(f"'depth_noise.axial_reference' must be a finite depth [m], got {self.axial_reference!r}")
        if not 0 < self.max_incidence_deg <= 90:
            raise DepthNoiseError(f"'depth_noise.max_incidence_deg' must lie in (0, 90], got {self.max_incidence_deg!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DepthNoiseError(f"'depth_noise.seed' must be an integer >= 0, got {self.seed!r}")


def incidence_angles(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(H, W) angle [rad] between each pixel's ray and the surface normal there (from the depth
    image's central differences; NaN where a neighbour has no return)."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    with np.errstate(invalid="ignore"):
        points = np.stack([(u - cx) / fx * depth, (v - cy) / fy * depth, depth], axis=-1)
        points[~np.isfinite(depth)] = np.nan
        du = np.full_like(points, np.nan)
        dv = np.full_like(points, np.nan)
        du[:, 1:-1] = points[:, 2:] - points[:, :-2]
        dv[1:-1, :] = points[2:, :] - points[:-2, :]
        normal = np.cross(du, dv)
        ray = points / np.linalg.norm(points, axis=-1, keepdims=True)
        cosine = np.abs(np.einsum("hwk,hwk->hw", normal, ray)) / np.linalg.norm(normal, axis=-1)
    return np.arccos(np.clip(cosine, 0.0, 1.0))


def axial_sigma(z: np.ndarray, theta: np.ndarray, config: DepthNoiseConfig) -> np.ndarray:
    """Axial standard deviation [m] at depth z [m] and incidence theta [rad] (Nguyen et al. 2012)."""
    theta = np.minimum(theta, math.radians(89.0))
    return (config.axial_base + config.axial_quadratic * (z - config.axial_reference) ** 2
            + config.axial_angle * theta**2 / (np.sqrt(z) * (math.pi / 2 - theta) ** 2))


def noisy_depth(depth: np.ndarray, intrinsics: tuple[float, float, float, float], rng: np.random.Generator,
                config: DepthNoiseConfig = DepthNoiseConfig()) -> np.ndarray:
    """The sensor's reading of a perfect depth image (H, W) [m]; +inf: no return.

    Args:
        intrinsics: (fx, fy, cx, cy) in pixels.
        rng: the frame's generator.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise DepthNoiseError(f"a depth image is (H, W), got shape {depth.shape}")
    if not config.enabled:
        return depth.copy()
    z = depth.astype(float)
    returned = np.isfinite(z) & (z > 0)
    z[~returned] = np.inf
    theta = incidence_angles(z, *intrinsics)
    grazing = returned & (theta > math.radians(config.max_incidence_deg))
    height, width = z.shape
    if config.lateral_sigma_px > 0:
        rows = np.clip(np.arange(height)[:, None] + np.rint(rng.normal(0.0, config.lateral_sigma_px, (height, width))),
                       0, height - 1).astype(int)
        cols = np.clip(np.arange(width)[None, :] + np.rint(rng.normal(0.0, config.lateral_sigma_px, (height, width))),
                       0, width - 1).astype(int)
        z, theta = z[rows, cols], theta[rows, cols]
        grazing = grazing[rows, cols]
    finite = np.isfinite(z)
    sigma = axial_sigma(z[finite], np.nan_to_num(theta[finite], nan=0.0), config)
    z[finite] += rng.normal(0.0, 1.0, sigma.shape) * sigma
    if config.quantisation > 0:
        # Depth is fb / disparity; in units of 1 / (quantisation z) one disparity step is one
        # unit, so the readings are the depths of whole steps (quantisation z^2 apart).
        steps = np.maximum(np.rint(1.0 / (config.quantisation * z[finite])), 1.0)
        z[finite] = 1.0 / (config.quantisation * steps)
    z[grazing] = np.inf
    return z.astype(depth.dtype, copy=False)
