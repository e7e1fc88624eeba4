"""Signed distance grids of watertight meshes: the one distance the hand, planners and labels use.

`ObjectSdf.from_mesh(mesh)` samples the signed distance (negative inside) on a regular
grid around the mesh; `distance`, `gradient` and `normal` interpolate it trilinearly
(compiled kernels, one pass over the query points).

How the grid is built (`_build`), by measurement (BUILD.md, "Distance fields"):

1. exact signed distances (libigl's AABB tree, `igl.signed_distance` with the
   angle-weighted pseudonormal sign, exact for a watertight mesh) on every third node
   along each axis (a lattice of 1/27 of the nodes);
2. every node gets a lower bound of its distance from the eight coarse nodes around it
   (the field is 1-Lipschitz: |d(x)| >= |d(c)| - |x - c|), the sign of the corner that
   gives the bound (the ball of radius |d(c)| about c holds no surface, so x, inside it,
   lies on c's side) and the trilinear interpolation of the corners' |d|;
3. nodes whose bound is within `BAND_STEPS` grid steps of the surface (where contacts
   are decided; `band_steps` narrows it where only the level-0 surface is wanted) get
   their exact signed distance and closest surface point from the tree;
4. every other node gets the interpolation of step 2, clamped between the lower bound and
   an upper one, the distance to the closest surface point of its nearest band node
   (`scipy.ndimage.distance_transform_edt`'s indices), and at least the band's width.
   Off only across the medial kinks (up to two grid steps low there: interpolation cuts
   the kink), which is where these values only size the closing fingers' steps.

So the distances are exact in the band and on the coarse lattice, close to exact
elsewhere, the sign is exact at every node, and the exact queries are made only in the
band and on the coarse lattice (a quarter to a half of the nodes), the rest in compiled
loops. BUILD.md ("Distance fields") has what else was measured.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass, field

import numba
import numpy as np
import trimesh
from scipy import ndimage

__all__ = ["MeshError", "ObjectSdf", "BAND_STEPS", "SURFACE_BAND_STEPS", "distance_at"]

BAND_STEPS = 5
"""Nodes within this many grid steps of the surface hold exact distances."""

SURFACE_BAND_STEPS = 2
"""The narrowest band `ObjectSdf.from_mesh` builds: enough for the grid's level-0 surface."""

_COARSE_FACTOR = 3  # exact values on every third node: bounds and interpolation for the others


class MeshError(ValueError):
    """A mesh that cannot give a signed distance field (empty, not watertight, no volume)."""


_SDF_CACHE: "OrderedDict[tuple, ObjectSdf]" = OrderedDict()
_SDF_CACHE_SIZE = 64
# And at most this many bytes of grids (the least recently used go first): a 2 mm grid of a
# 30 cm box is about 130 MB with its gradients, and 64 of them held an evaluation worker at
# 11.6 GB until the kernel's OOM killer ended it.
_SDF_CACHE_BYTES = 1 << 30


@dataclass(frozen=True, eq=False)
class ObjectSdf:
    """A signed distance grid of one watertight object mesh (negative inside).

    Build with `ObjectSdf.from_mesh`. `distance` interpolates trilinearly inside
    the grid; outside it, the distance to the mesh's axis-aligned bounding box is
    returned, a lower bound of the true distance (so conservative advancement
    never steps through the object) and >= the grid margin. `gradient` is the
    (unnormalised) outward normal direction: trilinear interpolation of the
    grid's central differences inside, the direction away from the bounding box
    outside.

    Attributes:
        values: (nx, ny, nz) signed distances [m] at the grid nodes.
        origin: (3,) position of node (0, 0, 0) in the mesh frame [m].
        spacing: node spacing [m].
        bounds: (2, 3) the mesh's axis-aligned bounding box.
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: float
    bounds: np.ndarray
    gradients: np.ndarray = field(repr=False)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, spacing: float = 0.002, margin: float = 0.015,
                  cache: bool = True, band_steps: int = BAND_STEPS) -> "ObjectSdf":
        """The signed distance grid of a watertight mesh (its own frame, metres).

        Args:
            mesh: a closed (watertight) triangle mesh with outward-facing faces.
            spacing: grid node spacing [m] (default 2 mm: trilinear interpolation
                is then exact on planes and within ~0.1 mm on a 3 cm radius).
            margin: how far beyond the mesh's bounding box the grid extends [m]
                (default 15 mm; beyond it the distance to the bounding box is used).
            cache: reuse the grid of an identical mesh built before in this process.
            band_steps: the exact band's half-width in grid steps (default `BAND_STEPS`). 2 is
                enough for marching cubes at level 0 (`SURFACE_BAND_STEPS`): every corner of a
                cell the surface crosses lies within sqrt(3) steps of it, so those cells see
                the same values, and every node has its exact sign.

        Within `band_steps` grid steps of the surface the node values are exact signed
        point-mesh distances; farther out they are lower bounds (see the module docstring).

        Raises:
            MeshError: not a mesh, empty, NaN vertices, not watertight, no volume, or a
                mesh whose distances come out undefined (all faces degenerate).
        """
        if not isinstance(mesh, trimesh.Trimesh):
            raise MeshError(f"from_mesh needs a trimesh.Trimesh, got {type(mesh).__name__}")
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise MeshError("the mesh is empty (no faces): a signed distance field needs a closed surface")
        if not (np.isfinite(spacing) and spacing > 0):
            raise MeshError(f"spacing must be a positive length [m], got {spacing}")
        if not (np.isfinite(margin) and margin >= 2 * spacing):
            raise MeshError(f"margin must be >= 2 * spacing ({2 * spacing:g} m), got {margin}")
        if not (isinstance(band_steps, (int, np.integer)) and band_steps >= SURFACE_BAND_STEPS):
            raise MeshError(f"band_steps must be an integer >= {SURFACE_BAND_STEPS}, got {band_steps!r}")
        vertices = np.asarray(mesh.vertices, dtype=float)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        if not np.all(np.isfinite(vertices)):
            raise MeshError("the mesh has NaN or infinite vertices")
        key = (hashlib.sha1(vertices.tobytes() + faces.tobytes()).hexdigest(), float(spacing), float(margin),
               int(band_steps))
        if cache and key in _SDF_CACHE:
            _SDF_CACHE.move_to_end(key)
            return _SDF_CACHE[key]
        if not mesh.is_watertight:
            raise MeshError(
                "the mesh is not watertight (it has holes or open edges), so inside and outside are "
                "undefined; close it first (e.g. trimesh.repair.fill_holes, or the closed marching-cubes "
                "mesh of an implicit surface)")
        if not abs(mesh.volume) > 1e-9:
            raise MeshError(f"the mesh encloses no volume ({mesh.volume:.3g} m^3)")
        if mesh.volume < 0:
            faces = faces[:, ::-1]  # inward-facing winding: the sign needs outward normals
        sdf = cls._build(vertices, faces, float(spacing), float(margin), int(band_steps))
        if cache:
            _SDF_CACHE[key] = sdf
            while len(_SDF_CACHE) > 1 and (len(_SDF_CACHE) > _SDF_CACHE_SIZE or sum(
                    entry.values.nbytes + entry.gradients.nbytes for entry in _SDF_CACHE.values()) > _SDF_CACHE_BYTES):
                _SDF_CACHE.popitem(last=False)
        return sdf

    @classmethod
    def _build(cls, vertices: np.ndarray, faces: np.ndarray, spacing: float, margin: float,
               band_steps: int = BAND_STEPS) -> "ObjectSdf":
        bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)])
        origin = bounds[0] - margin
        shape = np.ceil((bounds[1] + margin - origin) / spacing).astype(int) + 1
        faces = _nondegenerate(vertices, faces)
        shape = tuple(int(n) for n in shape)

        # 1. Exact signed distances on the coarse lattice (it covers the grid).
        k = _COARSE_FACTOR
        coarse_shape = tuple((n - 1) // k + 2 for n in shape)
        coarse_axes = [origin[i] + k * spacing * np.arange(coarse_shape[i]) for i in range(3)]
        coarse = _signed_distances(_lattice_points(coarse_axes), vertices, faces).reshape(coarse_shape)

        # 2. Per node, from its coarse cell's eight corners: the best Lipschitz lower bound, the
        # sign of the corner that gives it, and the trilinear interpolation of |d|.
        bound, sign, interpolated = _coarse_estimates(coarse, k, shape, spacing)

        # 3. Exact values and closest surface points in the band (where contacts are decided).
        band_width = band_steps * spacing
        in_band = bound <= band_width
        band = np.flatnonzero(in_band)
        values = np.empty(shape)
        if len(band):
            ii, jj, kk = np.unravel_index(band, shape)
            nodes = origin + spacing * np.stack([ii, jj, kk], axis=1)
            exact, closest = _signed_distances(nodes, vertices, faces, closest=True)
            values.reshape(-1)[band] = exact
            # 4. Elsewhere: the interpolation of step 2, between the Lipschitz bound and the
            # distance to the closest surface point of the nearest band node (an upper bound,
            # exact wherever that point is the node's own closest one), at least the band's
            # width, with the node's sign.
            if len(band) < values.size:
                slot = np.full(shape, -1, np.int64)
                slot.reshape(-1)[band] = np.arange(len(band))
                nearest = ndimage.distance_transform_edt(~in_band, return_distances=False, return_indices=True)
                _far_values(values, slot, nearest, closest, origin, spacing, bound, sign, interpolated, band_width)
        else:  # a grid too coarse for any node to lie in the band
            values[:] = sign * np.maximum(bound, 0.0)
        values = values.reshape(tuple(shape))
        gradients = np.stack(np.gradient(values, spacing), axis=-1)  # (nx, ny, nz, 3)
        for array in (values, gradients, origin, bounds):
            array.setflags(write=False)
        return cls(values, origin, spacing, bounds, gradients)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    def _query(self, points) -> tuple[np.ndarray, tuple]:
        points = np.asarray(points, dtype=float)
        if points.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {points.shape}")
        return np.ascontiguousarray(points.reshape(-1, 3)), points.shape

    def distance(self, points) -> np.ndarray:
        """Signed distance [m] at points (..., 3) in the mesh frame; negative inside."""
        flat, shape = self._query(points)
        out = np.empty(len(flat))
        _interpolate_distance(self.values, self.origin, self.spacing, self.bounds, flat, out)
        return out.reshape(shape[:-1])

    def gradient(self, points) -> np.ndarray:
        """Outward normal direction (..., 3) at points (unit length near the surface)."""
        flat, shape = self._query(points)
        out = np.empty((len(flat), 3))
        _interpolate_gradient(self.gradients, self.origin, self.spacing, self.bounds, flat, out)
        return out.reshape(shape)

    def normal(self, points) -> np.ndarray:
        """Unit outward normals (..., 3)."""
        grads = self.gradient(points)
        length = np.linalg.norm(grads, axis=-1, keepdims=True)
        return grads / np.maximum(length, 1e-12)


def _lattice_points(axes) -> np.ndarray:
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _nondegenerate(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces with area (a zero-area face has no normal, and its edges belong to its
    neighbours too, so leaving it out changes no distance)."""
    triangles = vertices[faces]
    doubled_area = np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]),
                                  axis=1)
    keep = doubled_area > 1e-18
    if not keep.any():
        raise MeshError("every face of the mesh is degenerate (zero area): no surface to measure distances to")
    return np.ascontiguousarray(faces[keep])


def _signed_distances(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, closest: bool = False):
    """Exact signed distances (negative inside) of points to a watertight mesh (libigl), and
    with `closest` the closest surface points."""
    import igl

    distances, _, closest_points, _ = igl.signed_distance(np.ascontiguousarray(points, dtype=float), vertices, faces,
                                        igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    if not np.all(np.isfinite(distances)):
        raise MeshError("the mesh gives undefined distances (NaN): it has degenerate or duplicated faces; "
                        "repair it first (trimesh's mesh.process(validate=True))")
    return (distances, closest_points) if closest else distances


@numba.njit(cache=True)
def _coarse_estimates(coarse, k, shape, spacing):  # pragma: no cover (compiled)
    """Per node of the fine grid (`shape`, `spacing`) from the exact `coarse` values on every
    k-th node: the best bound max_c(|d(c)| - |x - c|) over the cell's corners, the sign of
    that corner, and the trilinear interpolation of |d|."""
    nx, ny, nz = shape
    cx, cy, cz = coarse.shape
    bound = np.empty(shape)
    sign = np.empty(shape)
    interpolated = np.empty(shape)
    for i in range(nx):
        i0 = i // k
        fx = (i - i0 * k) / k
        for j in range(ny):
            j0 = j // k
            fy = (j - j0 * k) / k
            for m in range(nz):
                m0 = m // k
                fz = (m - m0 * k) / k
                best = -np.inf
                best_sign = 1.0
                total = 0.0
                for dx in range(2):
                    a = min(i0 + dx, cx - 1)
                    wx = fx if dx else 1.0 - fx
                    ox = (i - k * a) * spacing
                    for dy in range(2):
                        b = min(j0 + dy, cy - 1)
                        wy = fy if dy else 1.0 - fy
                        oy = (j - k * b) * spacing
                        for dz in range(2):
                            c = min(m0 + dz, cz - 1)
                            wz = fz if dz else 1.0 - fz
                            oz = (m - k * c) * spacing
                            value = coarse[a, b, c]
                            magnitude = abs(value)
                            candidate = magnitude - np.sqrt(ox * ox + oy * oy + oz * oz)
                            if candidate > best:
                                best = candidate
                                best_sign = 1.0 if value >= 0 else -1.0
                            total += wx * wy * wz * magnitude
                bound[i, j, m] = best
                sign[i, j, m] = best_sign
                interpolated[i, j, m] = total
    return bound, sign, interpolated


@numba.njit(cache=True)
def _far_values(values, slot, nearest, closest, origin, spacing, bound, sign, interpolated,
                band_width):  # pragma: no cover (compiled)
    """Step 4 of the build for every node outside the band (`slot` < 0): `nearest` holds the
    indices of its nearest band node (scipy's feature transform), `closest` the band nodes'
    closest surface points, in band order."""
    nx, ny, nz = values.shape
    for i in range(nx):
        for j in range(ny):
            for m in range(nz):
                if slot[i, j, m] >= 0:
                    continue
                source = slot[nearest[0, i, j, m], nearest[1, i, j, m], nearest[2, i, j, m]]
                dx = origin[0] + spacing * i - closest[source, 0]
                dy = origin[1] + spacing * j - closest[source, 1]
                dz = origin[2] + spacing * m - closest[source, 2]
                upper = max(np.sqrt(dx * dx + dy * dy + dz * dz), bound[i, j, m])
                estimate = min(max(interpolated[i, j, m], bound[i, j, m]), upper)
                values[i, j, m] = sign[i, j, m] * max(estimate, band_width)


# ---------------------------------------------------------------------------
# Compiled trilinear interpolation (the same arithmetic, in the same order, as the
# vectorised numpy formula it replaced: same results, one pass, no temporaries).


@numba.njit(cache=True, inline="always")
def _cell(p, origin, spacing, n):  # pragma: no cover (compiled)
    scaled = (p - origin) / spacing
    inside = 0.0 <= scaled <= n - 1
    cell = min(max(np.floor(scaled), 0.0), n - 2.0)
    frac = min(max(scaled - cell, 0.0), 1.0)
    return int(cell), frac, inside


@numba.njit(cache=True, inline="always")
def _trilinear(table, ix, iy, iz, fx, fy, fz):  # pragma: no cover (compiled)
    """Trilinear interpolation of the 3D `table` in cell (ix, iy, iz) at fractions f."""
    c000 = table[ix, iy, iz]
    c001 = table[ix, iy, iz + 1]
    c010 = table[ix, iy + 1, iz]
    c011 = table[ix, iy + 1, iz + 1]
    c100 = table[ix + 1, iy, iz]
    c101 = table[ix + 1, iy, iz + 1]
    c110 = table[ix + 1, iy + 1, iz]
    c111 = table[ix + 1, iy + 1, iz + 1]
    c00 = c000 + (c001 - c000) * fz
    c01 = c010 + (c011 - c010) * fz
    c10 = c100 + (c101 - c100) * fz
    c11 = c110 + (c111 - c110) * fz
    c0 = c00 + (c01 - c00) * fy
    c1 = c10 + (c11 - c10) * fy
    return c0 + (c1 - c0) * fx


@numba.njit(cache=True)
def distance_at(values, origin, spacing, bounds, x, y, z):  # pragma: no cover (compiled)
    """`ObjectSdf.distance` of one point, for compiled callers (the hand's closing, the
    planners' back-off): ``distance_at(sdf.values, sdf.origin, sdf.spacing, sdf.bounds, x, y, z)``."""
    nx, ny, nz = values.shape
    ix, fx, in_x = _cell(x, origin[0], spacing, nx)
    iy, fy, in_y = _cell(y, origin[1], spacing, ny)
    iz, fz, in_z = _cell(z, origin[2], spacing, nz)
    if in_x and in_y and in_z:
        return _trilinear(values, ix, iy, iz, fx, fy, fz)
    if np.isnan(x + y + z):
        return np.nan
    gx = max(bounds[0, 0] - x, 0.0) + max(x - bounds[1, 0], 0.0)
    gy = max(bounds[0, 1] - y, 0.0) + max(y - bounds[1, 1], 0.0)
    gz = max(bounds[0, 2] - z, 0.0) + max(z - bounds[1, 2], 0.0)
    return np.sqrt(gx * gx + gy * gy + gz * gz)


@numba.njit(cache=True)
def _interpolate_distance(values, origin, spacing, bounds, points, out):  # pragma: no cover (compiled)
    for m in range(points.shape[0]):
        out[m] = distance_at(values, origin, spacing, bounds, points[m, 0], points[m, 1], points[m, 2])


@numba.njit(cache=True)
def _interpolate_gradient(gradients, origin, spacing, bounds, points, out):  # pragma: no cover (compiled)
    nx, ny, nz, _ = gradients.shape
    for m in range(points.shape[0]):
        ix, fx, in_x = _cell(points[m, 0], origin[0], spacing, nx)
        iy, fy, in_y = _cell(points[m, 1], origin[1], spacing, ny)
        iz, fz, in_z = _cell(points[m, 2], origin[2], spacing, nz)
        if in_x and in_y and in_z:
            for a in range(3):
                out[m, a] = _trilinear(gradients[:, :, :, a], ix, iy, iz, fx, fy, fz)
        elif np.isnan(points[m, 0] + points[m, 1] + points[m, 2]):
            out[m, :] = np.nan
        else:
            for a in range(3):
                out[m, a] = points[m, a] - min(max(points[m, a], bounds[0, a]), bounds[1, a])
