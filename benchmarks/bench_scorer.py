"""Features plus scoring of 100 grasp hypotheses (issue 5, target <= 0.3 s on 2 cores).

The ISP stand-in is a real GP posterior mean (squared-exponential kernel,
length scale 4 cm, prior mean -1) fitted to 300 points on and around an
ellipsoid, so one `mean` call costs what a GPIS without gradient terms costs.
A GPIS with normals as gradient observations has ~4x as many terms; its cache
build costs scale with that (printed separately as `cache_build_s`).

Prints `name: value unit`, medians over repeats.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vhgrasp.learning.features import FeatureConfig, FeatureExtractor, voxel_centres_W
from vhgrasp.learning.scorer import GraspScorer, ScorerConfig, cpu_has_fast_bfloat16, score


class KernelSumIsp:
    """GP mean f(x) = -1 + k(x, C) alpha over fixed centres C (M, 3)."""

    def __init__(self, centres: np.ndarray, targets: np.ndarray, length_scale: float = 0.04):
        self.centres = centres
        self.length_scale = length_scale
        gram = self._kernel(centres)
        self.alpha = np.linalg.solve(gram + 1e-6 * np.eye(len(centres)), targets + 1.0)
        self.calls = 0
        self.points = 0

    def _kernel(self, points: np.ndarray) -> np.ndarray:
        sq = (
            (points**2).sum(1)[:, None]
            + (self.centres**2).sum(1)[None, :]
            - 2.0 * points @ self.centres.T
        )
        return np.exp(-np.maximum(sq, 0.0) / (2.0 * self.length_scale**2))

    def mean(self, points: np.ndarray) -> np.ndarray:
        self.calls += 1
        self.points += len(points)
        out = np.empty(len(points))
        for start in range(0, len(points), 8192):
            out[start : start + 8192] = self._kernel(points[start : start + 8192]) @ self.alpha - 1.0
        return out


def make_scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    centre = np.array([0.0, 0.0, 0.08])
    radii = np.array([0.06, 0.04, 0.08])
    directions = rng.normal(size=(250, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    surface = centre + directions * radii
    outside = centre + rng.normal(size=(50, 3)) / 1.0
    outside = centre + (outside - centre) / np.linalg.norm(outside - centre, axis=1, keepdims=True) * 0.2
    isp = KernelSumIsp(np.vstack([surface, outside]), np.r_[np.zeros(250), -np.ones(50)])
    # The camera sees the side facing -x and the top; five touches elsewhere.
    seen = surface[(directions[:, 0] < 0.2) | (directions[:, 2] > 0.5)][:100]
    touches = surface[rng.choice(len(surface), 5, replace=False)]
    observed = np.vstack([seen, touches])
    poses = np.tile(np.eye(4), (100, 1, 1))
    poses[:, :3, :3] = Rotation.random(100, random_state=seed).as_matrix()
    poses[:, :3, 3] = centre + rng.normal(scale=0.05, size=(100, 3))
    return isp, observed, poses, np.stack([surface.min(axis=0), surface.max(axis=0)])


CPU_TIMES: dict[str, float] = {}


def median_time(fn, repeats: int, name: str | None = None) -> float:
    """Median wall seconds; the median CPU seconds of this process go to CPU_TIMES[name].

    On a shared machine the wall time includes waiting for other jobs; the
    CPU time (all threads together) does not, so it bounds what two idle cores
    need from above (for the single-threaded parts) and from below (x 1/2, for
    the two-threaded ones).
    """
    fn()  # warm-up (thread pools, allocator)
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    if name:
        CPU_TIMES[name] = statistics.median(cpus)
    return statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (the target is for 2 cores)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    config = FeatureConfig()
    isp, observed, poses, object_bounds = make_scene()
    model = GraspScorer(ScorerConfig.for_features(config))
    print(f"scorer_parameters: {model.parameter_count()} count")

    isp.points = 0
    extractor = FeatureExtractor(isp, observed, config)
    isp_points_per_build = isp.points
    grids, codes = extractor.extract(poses)
    score(model, grids, codes, device="cpu")  # moves the model once

    t_build = median_time(lambda: FeatureExtractor(isp, observed, config), args.repeats, "cache_build")
    t_extract = median_time(lambda: extractor.extract(poses), args.repeats, "extract_100_compiled")
    extractor.interpolation = "scipy"
    t_extract_scipy = median_time(lambda: extractor.extract(poses), max(1, args.repeats // 2))
    extractor.interpolation = "compiled"
    t_network = median_time(lambda: score(model, grids, codes, device="cpu"), args.repeats, "network_100")
    t_network_fp32 = median_time(
        lambda: score(model, grids, codes, device="cpu", precision="float32"), args.repeats, "network_100_float32"
    )
    p_auto = score(model, grids, codes, device="cpu")
    p_fp32 = score(model, grids, codes, device="cpu", precision="float32")

    def whole():
        fx = FeatureExtractor(isp, observed, config)
        g, c = fx.extract(poses)
        return score(model, g, c, device="cpu")

    t_total = median_time(whole, args.repeats, "features_plus_scoring_100")
    print(f"cache_points: {int(np.prod(extractor.cache_shape))} count")
    print(f"isp_points_per_cache_build: {isp_points_per_build} count")
    print(f"cache_build_s: {t_build:.4f} s")
    print(f"extract_100_compiled_s: {t_extract:.4f} s")
    print(f"extract_100_scipy_s: {t_extract_scipy:.4f} s")
    print(f"extract_compiled_speedup_over_scipy: {t_extract_scipy / t_extract:.1f} x")
    print(f"network_100_s: {t_network:.4f} s")
    print(f"network_100_float32_s: {t_network_fp32:.4f} s")
    print(f"network_auto_precision_is_bfloat16: {int(cpu_has_fast_bfloat16())} bool")
    print(f"network_auto_vs_float32_max_abs_diff: {np.abs(p_auto - p_fp32).max():.5f} P_G")
    print(f"features_plus_scoring_100_s: {t_total:.4f} s")
    for name, seconds in CPU_TIMES.items():
        print(f"{name}_cpu_s: {seconds:.4f} s")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f} jobs")
    print(f"features_plus_scoring_100_target_ratio: {t_total / 0.3:.2f} x_of_0.3s")

    # Direct evaluation of the ISP at every voxel centre, timed on 4 grids.
    centres = voxel_centres_W(poses[:4], config).reshape(-1, 3)
    t_direct4 = median_time(lambda: isp.mean(centres), 1)
    print(f"direct_isp_100_estimated_s: {t_direct4 * 25:.3f} s")
    print(f"direct_over_cached_ratio: {t_direct4 * 25 / t_total:.1f} x")

    # Interpolation error against direct evaluation on those 4 grids.
    direct = extractor.direct(centres)
    cached = grids[:4].transpose(0, 2, 3, 4, 1).reshape(-1, config.num_channels)
    error = np.abs(direct - cached)
    isp_c = config.channels.index("isp")
    dist_c = config.channels.index("observed_distance")
    near = np.abs(direct[:, isp_c]) < 0.5
    print(f"isp_interp_error_p99: {np.quantile(error[:, isp_c], 0.99):.4f} isp_units")
    print(f"isp_interp_error_max: {error[:, isp_c].max():.4f} isp_units")
    print(f"isp_interp_error_max_near_surface: {error[near, isp_c].max():.4f} isp_units")
    clip_mm = config.distance_clip * 1000
    print(f"distance_interp_error_p99: {np.quantile(error[:, dist_c], 0.99) * clip_mm:.2f} mm")
    print(f"distance_interp_error_max: {error[:, dist_c].max() * clip_mm:.2f} mm")

    # The stand-in's surface extends past the observed points (the unseen
    # back); passing the reconstruction's bounds evaluates it finely there too.
    isp.points = 0
    bounded = FeatureExtractor(isp, observed, config, bounds=object_bounds)
    print(f"isp_points_per_cache_build_with_bounds: {isp.points} count")
    bounded_grids, _ = bounded.extract(poses[:4])
    cached = bounded_grids.transpose(0, 2, 3, 4, 1).reshape(-1, config.num_channels)
    error = np.abs(direct - cached)[:, isp_c]
    print(f"isp_interp_error_p99_with_bounds: {np.quantile(error, 0.99):.4f} isp_units")
    print(f"isp_interp_error_max_with_bounds: {error.max():.4f} isp_units")
    print(f"isp_interp_error_max_near_surface_with_bounds: {error[near].max():.4f} isp_units")


if __name__ == "__main__":
    main()
