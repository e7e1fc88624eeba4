"""The head camera's depth noise as a Drake system: rendered depth image -> the sensor's reading.

A thin adapter of `vhgrasp.perception.depth_noise.noisy_depth`. Each frame's noise is drawn from a generator
seeded by the noise's seed, the scene's seed and the frame's simulated time (in microseconds), so
a run is reproducible and two frames, or two scenes, do not share one noise pattern.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from vhgrasp.perception.depth_noise import DepthNoiseConfig, noisy_depth


class DepthNoiseSystem(LeafSystem):
    """depth_image (ImageDepth32F, perfect) -> depth_image (ImageDepth32F, as the sensor reads it)."""

    def __init__(self, config: DepthNoiseConfig, intrinsics: tuple[float, float, float, float], width: int,
                 height: int, scene_seed: int = 0):
        super().__init__()
        self.set_name("depth_noise")
        self._config = config
        self._intrinsics = tuple(float(v) for v in intrinsics)
        self._scene_seed = int(scene_seed)
        self._depth_in = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)),
                                       self._calc, prerequisites_of_calc={self.time_ticket(),
                                                                          self._depth_in.ticket()})

    def _calc(self, context, output):
        depth = self._depth_in.Eval(context)
        frame = np.asarray(depth.data)[:, :, 0]
        rng = np.random.default_rng([self._config.seed, self._scene_seed, int(round(context.get_time() * 1e6))])
        reading = output.get_mutable_value()
        reading.resize(depth.width(), depth.height())
        reading.mutable_data[:, :, 0] = noisy_depth(frame, self._intrinsics, rng, self._config)
