"""Speed of the GPIS (vhgrasp.perception.gpis): fit, grid mean, marching cubes, variance.

Prints one line per figure, ``name: value unit``, medians over repeats.
Targets (issue 3, 2 cores): fit of 100 surface points with normals + 5
contacts + the outside points <= 20 ms; mean on a 64^3 grid <= 0.5 s. The
generic (kernel-agnostic) mean path is timed in the same process as the
baseline of the thin-plate matrix-product path.

Run: .venv/bin/python benchmarks/bench_gpis.py
"""

from __future__ import annotations


import numpy as np
from skimage.measure import marching_cubes

from timing import median_seconds
from vhgrasp.geometry import ellipsoid_mesh, visible_surface_samples
from vhgrasp.perception.gpis import Gpis, GpisConfig


def main() -> None:
    truth = ellipsoid_mesh((0.06, 0.04, 0.03), (0.0, 0.0, 0.10), subdivisions=3)
    camera = np.array([-0.5, 0.1, 0.3])
    points, normals = visible_surface_samples(truth, camera, 100, noise=0.001, seed=0)
    contacts = truth.vertices[np.argsort(truth.vertices[:, 0])[-5:]]  # five on the back
    config = GpisConfig()
    gpis = Gpis.fit(points, normals, contacts, config)
    n_obs = len(gpis._L)

    print(f"gpis_observations: {n_obs} scalars")
    fit = median_seconds(lambda: Gpis.fit(points, normals, contacts, config), 30)
    print(f"gpis_fit_100pts_5contacts_{config.n_outside_points}outside: {1000 * fit:.2f} ms")

    bounds = gpis.bounds
    grid_points = gpis.sample_grid(bounds, 2).points()  # warm-up, tiny
    axes = [np.linspace(bounds[0, a], bounds[1, a], 64) for a in range(3)]
    grid_points = np.column_stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    mean_fast = median_seconds(lambda: gpis.mean(grid_points), 5)
    print(f"gpis_mean_grid_64^3: {mean_fast:.3f} s")
    X = gpis._normalise_queries(grid_points)
    step = config.chunk_size

    def generic():
        for start in range(0, len(X), step):
            gpis._mean_generic(X[start : start + step])

    mean_generic = median_seconds(generic, 3)
    print(f"gpis_mean_grid_64^3_generic_path: {mean_generic:.3f} s")
    print(f"gpis_mean_speedup_thin_plate_path: {mean_generic / mean_fast:.2f} x")

    grid = gpis.sample_grid(resolution=64)
    padded = np.pad(grid.values, 1, constant_values=-1.0)
    cubes = median_seconds(lambda: marching_cubes(padded, 0.0, spacing=tuple(grid.spacing)), 5)
    print(f"gpis_marching_cubes_64^3: {1000 * cubes:.1f} ms")
    mesh_time = median_seconds(lambda: gpis.surface_mesh(64), 3)
    print(f"gpis_surface_mesh_64_total: {mesh_time:.3f} s")

    queries = grid_points[:: len(grid_points) // 10000][:10000]
    variance = median_seconds(lambda: gpis.variance(queries), 5)
    print(f"gpis_variance_10k_points: {1000 * variance:.1f} ms")
    gradient = median_seconds(lambda: gpis.gradient(queries), 5)
    print(f"gpis_gradient_10k_points: {1000 * gradient:.1f} ms")

    se = GpisConfig(kernel="squared_exponential")
    fit_se = median_seconds(lambda: Gpis.fit(points, normals, contacts, se), 30)
    print(f"gpis_fit_squared_exponential: {1000 * fit_se:.2f} ms")
    se_model = Gpis.fit(points, normals, contacts, se)
    print(f"gpis_mean_grid_64^3_squared_exponential: {median_seconds(lambda: se_model.mean(grid_points), 3):.3f} s")


if __name__ == "__main__":
    main()
