"""Small geometry helpers shared by perception, GPIS fusion and their tests.

* `chamfer_distance`: the symmetric shape error used throughout the project.
* `SyntheticCamera` + `render_point_cloud`: a depth-camera stand-in that gives a
  world-frame point cloud shaped like Drake's `DepthImageToPointCloud` output
  (3, W*H) float32 with NaN for pixels without a return. It lets S1..S3 be
  built and tested without the Drake station.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def as_points(shape_or_points, n_samples: int = 20000, seed: int = 0) -> np.ndarray:
    """(N, 3) float array from a point array or a mesh (sampled evenly on its surface).

    Args:
        shape_or_points: an (N, 3) array, or a `trimesh.Trimesh`.
        n_samples: number of surface samples when a mesh is given.
        seed: random seed for the surface sampling.
    """
    if isinstance(shape_or_points, trimesh.Trimesh):
        if len(shape_or_points.faces) == 0:
            raise ValueError("as_points: the mesh has no faces; nothing to sample")
        points, _ = trimesh.sample.sample_surface_even(
            shape_or_points, n_samples, seed=seed
        )
        if len(points) < n_samples // 2:  # sample_surface_even may reject many
            points, _ = trimesh.sample.sample_surface(
                shape_or_points, n_samples, seed=seed
            )
        return np.asarray(points, dtype=float)
    points = np.asarray(shape_or_points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"expected an (N, 3) point array, got shape {points.shape}")
    if len(points) == 0:
        raise ValueError("expected at least one point, got an empty array")
    if not np.all(np.isfinite(points)):
        raise ValueError("points contain NaN or inf; drop them first")
    return points


def chamfer_distance(a, b, n_samples: int = 20000, seed: int = 0) -> float:
    """Symmetric Chamfer distance in metres.

    The mean over both directions of the nearest-neighbour distance:
    0.5 * (mean_a min_b |a - b| + mean_b min_a |a - b|). Meshes are sampled
    evenly on their surface with `n_samples` points (fixed `seed`).
    """
    pa = as_points(a, n_samples, seed)
    pb = as_points(b, n_samples, seed + 1)
    d_ab, _ = cKDTree(pb).query(pa)
    d_ba, _ = cKDTree(pa).query(pb)
    return float(0.5 * (d_ab.mean() + d_ba.mean()))


def fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly evenly spread unit vectors (the golden-angle spiral), shape (n, 3)."""
    if n < 1:
        raise ValueError(f"fibonacci_sphere needs n >= 1, got {n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    radius = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    angle = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), z])


@dataclass
class SyntheticCamera:
    """A pinhole depth camera looking from `position` at `target` (world frame).

    Args:
        position: p_WC, camera centre in the world frame [m].
        target: a world point on the optical axis [m].
        width, height: image size in pixels (the station's head camera: 640x480).
        fov_y: vertical field of view [rad].
        depth_noise: standard deviation of Gaussian noise along each ray [m].
        max_range: rays longer than this give no return (NaN) [m].
        table_half_extent: half size (x, y) of the table top at z = 0 around
            the target's (x, y) [m]; None for no table.
    """

    position: tuple = (-0.6, 0.0, 0.45)
    target: tuple = (0.0, 0.0, 0.05)
    width: int = 640
    height: int = 480
    fov_y: float = np.radians(45.0)
    depth_noise: float = 0.001
    max_range: float = 3.0
    table_half_extent: tuple | None = (0.6, 0.6)

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Camera centre and its forward, right, down unit axes (Drake/OpenCV
        camera: x right, y down, z forward) in the world frame, and the focal
        length in pixels."""
        p_WC = np.asarray(self.position, dtype=float)
        forward = np.asarray(self.target, dtype=float) - p_WC
        forward /= np.linalg.norm(forward)
        up_hint = np.array([0.0, 0.0, 1.0])
        if abs(forward @ up_hint) > 0.999:  # looking straight down or up
            up_hint = np.array([1.0, 0.0, 0.0])
        right = np.cross(forward, up_hint)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        focal = 0.5 * self.height / np.tan(0.5 * self.fov_y)
        return p_WC, forward, right, down, focal

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Ray origin (3,) and unit directions (H*W, 3) in row-major pixel order."""
        p_WC, forward, right, down, focal = self.frame()
        u = np.arange(self.width) - 0.5 * (self.width - 1)
        v = np.arange(self.height) - 0.5 * (self.height - 1)
        uu, vv = np.meshgrid(u, v)
        dirs = (
            forward[None, :] * focal
            + right[None, :] * uu.reshape(-1, 1)
            + down[None, :] * vv.reshape(-1, 1)
        )
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return p_WC, dirs


def render_point_cloud(
    meshes: trimesh.Trimesh | list[trimesh.Trimesh],
    camera: SyntheticCamera = SyntheticCamera(),
    seed: int = 0,
) -> np.ndarray:
    """World-frame point cloud (3, H*W) float32 of what `camera` sees, NaN where no return.

    Only the visible side of each mesh is returned (first hit along each
    pixel ray, so occlusion is exact). Each return gets Gaussian depth noise
    along its ray. The table top (z = 0) is intersected analytically.
    """
    rng = np.random.default_rng(seed)
    if isinstance(meshes, trimesh.Trimesh):
        meshes = [meshes]
    origin, dirs = camera.rays()
    n_rays = len(dirs)
    depth = np.full(n_rays, np.inf)

    if camera.table_half_extent is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t_table = -origin[2] / dirs[:, 2]
        hit = np.isfinite(t_table) & (t_table > 0)
        p = origin + t_table[:, None] * dirs
        half = np.asarray(camera.table_half_extent, dtype=float)
        centre = np.asarray(camera.target, dtype=float)[:2]
        hit &= np.all(np.abs(p[:, :2] - centre) <= half, axis=1)
        depth[hit] = t_table[hit]

    # Meshes: a z-buffer of dense surface samples finds the front-most triangle
    # at each pixel, then the pixel ray is intersected with that triangle's
    # plane, so each return lies exactly on its pixel ray and on the surface.
    # (trimesh's pure-Python ray casting takes seconds per image.)
    _, forward, right, down, focal = camera.frame()
    for mesh in meshes:
        _splat_mesh_depth(mesh, camera, origin, dirs, forward, right, down, focal, depth, seed)

    valid = np.isfinite(depth) & (depth <= camera.max_range)
    depth = depth + rng.normal(0.0, camera.depth_noise, n_rays)
    xyz = origin[None, :] + depth[:, None] * dirs
    xyz[~valid] = np.nan
    return xyz.T.astype(np.float32)


def ellipsoid_mesh(semi_axes, centre=(0.0, 0.0, 0.0), subdivisions: int = 4) -> trimesh.Trimesh:
    """An ellipsoid with the given semi-axes [m] centred at `centre` (a scaled icosphere)."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    mesh.apply_scale(np.asarray(semi_axes, dtype=float))
    mesh.apply_translation(np.asarray(centre, dtype=float))
    return mesh


def visible_surface_samples(
    mesh: trimesh.Trimesh,
    camera_position,
    n: int,
    noise: float = 0.0,
    seed: int = 0,
    check_occlusion: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """n surface points of `mesh` seen from `camera_position`, with true outward normals.

    Points are sampled evenly over the surface; a point is visible when its
    face normal faces the camera and (with `check_occlusion`) the ray from the
    camera meets the mesh first at that point. Gaussian noise of std `noise`
    [m] is added to the positions (normals stay exact).

    Raises:
        ValueError: fewer than n visible samples.
    """
    camera_position = np.asarray(camera_position, dtype=float).reshape(3)
    rng = np.random.default_rng(seed)
    points, faces = trimesh.sample.sample_surface_even(mesh, 20 * n, seed=seed)
    normals = mesh.face_normals[faces]
    visible = np.einsum("ij,ij->i", normals, camera_position - points) > 0
    points, normals = points[visible], normals[visible]
    if check_occlusion and len(points):
        directions = points - camera_position
        distance = np.linalg.norm(directions, axis=1)
        locations, ray_index, _ = mesh.ray.intersects_location(
            np.tile(camera_position, (len(points), 1)),
            directions / distance[:, None],
            multiple_hits=False,
        )
        first_hit = np.full(len(points), np.inf)
        first_hit[ray_index] = np.linalg.norm(locations - camera_position, axis=1)
        unoccluded = first_hit >= distance - 1e-6
        points, normals = points[unoccluded], normals[unoccluded]
    if len(points) < n:
        raise ValueError(f"only {len(points)} visible samples, asked for {n}")
    chosen = rng.choice(len(points), size=n, replace=False)
    return points[chosen] + rng.normal(0.0, noise, (n, 3)), normals[chosen]


def _splat_mesh_depth(mesh, camera, origin, dirs, forward, right, down, focal, depth, seed):
    """Lower `depth` (per pixel ray length) where `mesh` is in front (in place)."""
    distance = np.linalg.norm(mesh.vertices - origin, axis=1).min()
    pixel_size = max(distance, 1e-3) / focal  # footprint of a pixel on the nearest surface
    n_samples = int(min(4e6, max(1e4, 8.0 * mesh.area / pixel_size**2)))
    samples, face = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    normals = mesh.face_normals[face]
    to_sample = samples - origin
    facing = np.einsum("ij,ij->i", normals, to_sample) < 0  # back faces cannot be seen
    samples, face, to_sample = samples[facing], face[facing], to_sample[facing]
    z = to_sample @ forward
    in_front = z > 1e-6
    to_sample, face, z = to_sample[in_front], face[in_front], z[in_front]
    col = np.rint(to_sample @ right / z * focal + 0.5 * (camera.width - 1)).astype(np.int64)
    row = np.rint(to_sample @ down / z * focal + 0.5 * (camera.height - 1)).astype(np.int64)
    inside = (col >= 0) & (col < camera.width) & (row >= 0) & (row < camera.height)
    pixel = (row * camera.width + col)[inside]
    face = face[inside]
    ray_length = np.linalg.norm(to_sample[inside], axis=1)
    order = np.lexsort((ray_length, pixel))
    first = order[np.r_[True, pixel[order][1:] != pixel[order][:-1]]]
    pixel, face, sample_length = pixel[first], face[first], ray_length[first]
    n = mesh.face_normals[face]
    a0 = mesh.vertices[mesh.faces[face, 0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", n, a0 - origin) / np.einsum("ij,ij->i", n, dirs[pixel])
    # Near silhouettes the pixel ray can miss the sample's triangle and meet its
    # plane far away (grazing): there the sample's own distance is used.
    off = ~np.isfinite(t) | (np.abs(t - sample_length) > 2.0 * sample_length / focal)
    t = np.where(off, sample_length, t)
    np.minimum.at(depth, pixel, t)
