"""Speed of S1 perception (vhgrasp.perception.surface) on a 640x480 world-frame cloud.

Prints one line per figure, ``name: value unit``, medians over repeats.
Target (issue 3, 2 cores): S1 <= 100 ms. Also timed in the same process: the
Drake PointCloud operations that S1 does not use on the full cloud (Crop,
VoxelizedDownSample) against the numpy mask that replaces Crop.

Run: .venv/bin/python benchmarks/bench_perception.py
"""

from __future__ import annotations


import numpy as np
from pydrake.perception import PointCloud

from timing import median_seconds
from vhgrasp.geometry import SyntheticCamera, ellipsoid_mesh, render_point_cloud
from vhgrasp.perception.surface import PerceptionConfig, observe_surface_with_report


def main() -> None:
    camera = SyntheticCamera(position=(-0.45, 0.1, 0.40), target=(0.0, 0.0, 0.04))
    truth = ellipsoid_mesh((0.05, 0.035, 0.04), (0.0, 0.0, 0.04), subdivisions=3)
    cloud = render_point_cloud(truth, camera, seed=0)
    params = PerceptionConfig()
    _, report = observe_surface_with_report(cloud, camera.position, params)
    print(f"s1_input_points: {cloud.shape[1]} points")
    print(f"s1_finite_points: {report.counts['finite']} points")
    print(f"s1_object_points_after_plane: {report.counts['above_plane']} points")
    s1 = median_seconds(lambda: observe_surface_with_report(cloud, camera.position, params), 20)
    print(f"s1_observe_surface_640x480: {1000 * s1:.1f} ms")

    drake_cloud = PointCloud(cloud.shape[1])
    drake_cloud.mutable_xyzs()[:] = cloud
    lower = np.asarray(params.roi_lower, dtype=np.float32)
    upper = np.asarray(params.roi_upper, dtype=np.float32)
    crop = median_seconds(lambda: drake_cloud.Crop(lower, upper), 10)
    print(f"drake_crop_640x480: {1000 * crop:.1f} ms")
    points = cloud.T

    def numpy_crop():
        finite = points[np.all(np.isfinite(points), axis=1)]
        return finite[np.all((finite >= lower) & (finite <= upper), axis=1)]

    mask = median_seconds(numpy_crop, 10)
    print(f"numpy_crop_640x480: {1000 * mask:.1f} ms")
    print(f"drake_crop_over_numpy: {crop / mask:.1f} x")
    voxel = median_seconds(lambda: drake_cloud.VoxelizedDownSample(params.voxel_size), 5)
    print(f"drake_voxelized_downsample_640x480: {1000 * voxel:.1f} ms")


if __name__ == "__main__":
    main()
