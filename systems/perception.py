"""S1 as a Drake LeafSystem: point cloud in, `ObservedSurface` out.

Ports:
    input  camera.point_cloud  (abstract pydrake.perception.PointCloud, world
                                frame, as DepthImageToPointCloud outputs it)
    input  camera.pose         (abstract RigidTransform X_WC, as the station's
                                camera.pose port gives it; optional: when
                                unconnected the constructor's camera position is used)
    output observed_surface    (abstract vhgrasp.perception.surface.ObservedSurface)

The output is computed on demand (and cached by Drake until the inputs
change); a `PerceptionError` ("no object found") raised by S1 propagates out
of the output evaluation.

`perception_config_for(station_config)`: S1's parameters for the station's table top (the
pipeline's and `vhgrasp reconstruct`'s).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from vhgrasp.perception.surface import ObservedSurface, PerceptionConfig, observe_surface
from vhgrasp.robot.station_config import StationConfig


def perception_config_for(config: StationConfig, height: float = 0.5) -> PerceptionConfig:
    """S1 parameters whose region of interest is the station's table top (up to `height`)."""
    cx, cy = config.table.centre_xy
    sx, sy, _ = config.table.size
    return PerceptionConfig(roi_lower=(cx - sx / 2, cy - sy / 2, -0.05), roi_upper=(cx + sx / 2, cy + sy / 2, height))


class PerceptionSystem(LeafSystem):
    """Wraps `vhgrasp.perception.surface.observe_surface`.

    Args:
        camera_position: p_WC used when the `camera.pose` port is
            unconnected (a fixed head camera); None requires the port.
        params: S1 parameters.
    """

    def __init__(self, camera_position=None, params: PerceptionConfig = PerceptionConfig()):
        super().__init__()
        self.set_name("perception")
        self._camera_position = (
            None if camera_position is None else np.asarray(camera_position, dtype=float).reshape(3)
        )
        self._params = params
        self._cloud_port = self.DeclareAbstractInputPort(
            "camera.point_cloud", AbstractValue.Make(PointCloud())
        )
        self._camera_port = self.DeclareAbstractInputPort("camera.pose", AbstractValue.Make(RigidTransform()))
        empty = ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
        self.DeclareAbstractOutputPort(
            "observed_surface", lambda: AbstractValue.Make(empty), self._calc_observed_surface
        )

    def _calc_observed_surface(self, context, output):
        cloud = self._cloud_port.Eval(context)
        if self._camera_port.HasValue(context):
            camera_position = self._camera_port.Eval(context).translation()
        elif self._camera_position is not None:
            camera_position = self._camera_position
        else:
            raise ValueError(
                "PerceptionSystem: connect the camera.pose input or pass camera_position"
            )
        output.set_value(observe_surface(cloud, camera_position, self._params))
