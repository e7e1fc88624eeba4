"""The settings of the voxel-grid features (`FeatureConfig`) and their channel names.

Apart from `vhgrasp.learning.features` (numba, torch, scipy) so that what only needs the settings (a
checkpoint's metadata, `TrainConfig`, the options of `vhgrasp train`) imports numpy alone;
`vhgrasp.learning.features` re-exports everything here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

CHANNEL_ISP = "isp"
CHANNEL_OBSERVED_DISTANCE = "observed_distance"
KNOWN_CHANNELS = (CHANNEL_ISP, CHANNEL_OBSERVED_DISTANCE)


class FeatureError(ValueError):
    """Bad input to the feature computation (shapes, NaNs, settings)."""


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of the voxel-grid features; a checkpoint carries them.

    Args:
        grid_size: voxels per edge of the grasp-aligned grid (paper: 32).
        side: edge length of the grid in metres (paper: 0.30 m).
        channels: which features, in order, per voxel centre; names from
            ``KNOWN_CHANNELS`` (paper: both, ISP first).
        cache_spacing: spacing in metres of the world-aligned lattice on which
            the ISP is evaluated once per scene near the object (within
            `cache_near_margin` of its bounds). A GP mean is smooth on the
            scale of its kernel length (several cm), so 12.5 mm evaluated and
            cubic-spline upsampled loses little; the error against direct
            evaluation is measured in tests/test_features.py and
            benchmarks/bench_scorer.py. Lower it for a GPIS with a short
            length scale.
        cache_upsample: the evaluated ISP is upsampled by this integer factor
            (separable cubic splines, no further ISP calls) to the lattice the
            grids are trilinearly interpolated from; the distance field is
            computed directly on that finer lattice.
        cache_near_margin: the finely evaluated region reaches this far (m)
            beyond the object bounds; farther out, where the ISP decays to
            its far field, it is evaluated `cache_far_factor` times coarser.
        cache_far_factor: integer coarsening of the evaluation lattice beyond
            `cache_near_margin` (1: evaluate everything at `cache_spacing`;
            default 4, i.e. every 5 cm, enough for the slowly varying far
            field of the thin-plate GPIS).
        cache_margin: how far in metres the cache reaches beyond the bounds of
            the observed points (or the bounds given to the extractor) on each
            side; beyond it the ISP takes `isp_far_value`, so it should reach
            where the GPIS has fallen to about -1 (the thin-plate GPIS of
            vhgrasp.perception.gpis reaches -1 about one bounding-box half-diagonal
            beyond the object). Must be at least `distance_clip` so the
            distance outside the cache is exactly the clip value. The object
            bounds grow (by 1, 2, 4 margins) on any side where the ISP is
            still inside the object (f > 0) at the cache boundary.
        isp_far_value: the ISP value outside the cache (the GPIS far field).
        isp_scale: the ISP is multiplied by this before clipping.
        isp_clip: the scaled ISP is clipped to [-isp_clip, isp_clip].
        distance_clip: the observed distance is clipped at this many metres
            and then divided by it, so the channel lies in [0, 1].
        max_cache_points: refuse caches larger than this (a sign of observed
            points spread far beyond one object).
    """

    grid_size: int = 32
    side: float = 0.30
    channels: tuple[str, ...] = (CHANNEL_ISP, CHANNEL_OBSERVED_DISTANCE)
    cache_spacing: float = 0.0125
    cache_upsample: int = 2
    cache_near_margin: float = 0.03
    cache_far_factor: int = 4
    cache_margin: float = 0.20
    isp_far_value: float = -1.0
    isp_scale: float = 1.0
    isp_clip: float = 1.0
    distance_clip: float = 0.05
    max_cache_points: int = 8_000_000

    def __post_init__(self) -> None:
        # YAML / JSON round trips give lists; keep the dataclass hashable.
        object.__setattr__(self, "channels", tuple(self.channels))
        if int(self.grid_size) != self.grid_size or self.grid_size < 2:
            raise FeatureError(f"grid_size must be an integer >= 2, got {self.grid_size!r}")
        for name in ("side", "cache_spacing", "isp_scale", "isp_clip", "distance_clip"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise FeatureError(f"FeatureConfig.{name} must be a positive number, got {value!r}")
        if not np.isfinite(self.isp_far_value):
            raise FeatureError(f"isp_far_value must be finite, got {self.isp_far_value!r}")
        if not self.channels:
            raise FeatureError("FeatureConfig.channels is empty; use e.g. ('isp', 'observed_distance')")
        unknown = [c for c in self.channels if c not in KNOWN_CHANNELS]
        if unknown or len(set(self.channels)) != len(self.channels):
            raise FeatureError(
                f"FeatureConfig.channels {self.channels!r} must be distinct names from {KNOWN_CHANNELS}"
            )
        for name in ("cache_upsample", "cache_far_factor"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise FeatureError(f"FeatureConfig.{name} must be an integer >= 1, got {value!r}")
        if not 0 <= self.cache_near_margin <= self.cache_margin:
            raise FeatureError(
                f"cache_near_margin ({self.cache_near_margin} m) must lie in [0, cache_margin "
                f"({self.cache_margin} m)]"
            )
        if self.cache_margin < self.distance_clip:
            raise FeatureError(
                f"cache_margin ({self.cache_margin} m) must be >= distance_clip "
                f"({self.distance_clip} m) so distances outside the cache are exact; raise the margin"
            )

    @property
    def voxel_pitch(self) -> float:
        """Distance between neighbouring voxel centres in metres."""
        return self.side / self.grid_size

    @property
    def num_channels(self) -> int:
        return len(self.channels)

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["channels"] = list(self.channels)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> "FeatureConfig":
        from vhgrasp.config import dataclass_from_dict

        return dataclass_from_dict(cls, data, FeatureError)

    def differences(self, other: "FeatureConfig") -> dict[str, tuple]:
        """Fields whose values differ, as {name: (self value, other value)}."""
        mine, theirs = self.to_dict(), other.to_dict()
        return {k: (mine[k], theirs[k]) for k in mine if mine[k] != theirs[k]}
