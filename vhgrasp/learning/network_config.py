"""The grasp scorer's layer sizes as a training setting (`NetworkConfig`, `TrainConfig.network`).

Apart from `vhgrasp.learning.scorer` (torch) so that `TrainConfig`, a train YAML and the options of
`vhgrasp train` import numpy alone. The grid the network reads (its size and extent) is not here:
it is the features' (`FeatureConfig.grid_size`, `FeatureConfig.side`), and `vhgrasp.learning.train`
builds the network's `ScorerConfig` from both. The defaults are the paper's Fig. 3 network, the
one shipped in models/scorer/ (`configs/networks/` holds it and the other candidates).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from vhgrasp.config import ConfigError, check_ranges, counted

# Beyond this a layer size is a mistake: 4096 filters of a 3D convolution on a 32^3 grid are
# terabytes of activations for a batch.
MAX_LAYER_SIZE = 4096


def pooled_size(grid_size: int, conv1: tuple[int, int, int], conv2: tuple[int, int, int], pool: int) -> int:
    """Voxels per edge after conv1, conv2 (kernel, stride, filters; no padding) and the max-pool; 0
    when a layer has nothing left to slide over."""
    d1, s1, _ = conv1
    d2, s2, _ = conv2
    n1 = (grid_size - d1) // s1 + 1
    n2 = (n1 - d2) // s2 + 1
    return n2 // pool if n1 >= 1 and n2 >= 1 else 0


@dataclass(frozen=True)
class NetworkConfig:
    """The layer sizes of the grasp scorer (`vhgrasp.learning.scorer.ScorerConfig`'s, whose docstring
    describes each layer).

    Args:
        pose_hidden: widths of the two fully connected pose layers.
        conv1: (kernel size, stride, filters) of the first 3D convolution.
        conv2: (kernel size, stride, filters) of the second.
        pool: max-pooling window (and stride) after the second convolution; 1: none (a strided
            second convolution can take its place).
        fusion_hidden: width of the first fusion layer.
    """

    pose_hidden: tuple[int, int] = counted((64, 64), 1, MAX_LAYER_SIZE)
    conv1: tuple[int, int, int] = counted((5, 2, 32), 1, MAX_LAYER_SIZE)
    conv2: tuple[int, int, int] = counted((3, 1, 32), 1, MAX_LAYER_SIZE)
    pool: int = counted(2, 1, MAX_LAYER_SIZE)
    fusion_hidden: int = counted(128, 1, MAX_LAYER_SIZE)

    def __post_init__(self) -> None:
        lengths = {"pose_hidden": 2, "conv1": 3, "conv2": 3}
        for name, length in lengths.items():
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != length:
                what = "2 widths" if length == 2 else "(kernel, stride, filters)"
                raise ConfigError(f"network.{name} must be {what}, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        check_ranges(self)

    def pooled_size(self, grid_size: int) -> int:
        """Voxels per edge of the grid branch's output on a grid of `grid_size`^3."""
        return pooled_size(grid_size, self.conv1, self.conv2, self.pool)

    def check_grid(self, grid_size: int) -> None:
        """ConfigError unless the convolutions and the pool fit a grid of `grid_size`^3."""
        if self.pooled_size(grid_size) < 1:
            raise ConfigError(f"network conv1 {list(self.conv1)}, conv2 {list(self.conv2)} and pool {self.pool} "
                              f"leave nothing of a {grid_size}^3 grid (feature_config.grid_size); use smaller "
                              "kernels or strides, or a larger grid")

    def layers(self) -> dict:
        """The fields as `ScorerConfig` keyword arguments."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def to_dict(self) -> dict:
        return {name: list(value) if isinstance(value, tuple) else value for name, value in self.layers().items()}

    @classmethod
    def of(cls, scorer_config) -> "NetworkConfig":
        """The layer sizes of a `ScorerConfig` (e.g. a checkpoint's)."""
        return cls(**{f.name: getattr(scorer_config, f.name) for f in dataclasses.fields(cls)})

    def differences(self, other: "NetworkConfig") -> dict[str, tuple]:
        """Fields whose values differ, as {name: (self value, other value)}."""
        mine, theirs = self.to_dict(), other.to_dict()
        return {k: (mine[k], theirs[k]) for k in mine if mine[k] != theirs[k]}
