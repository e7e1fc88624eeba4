"""Skeleton grasp planner (S4), after Vahrenkamp et al. 2018 ("Planning high-quality grasps
using mean curvature object skeletons", RA-L 3(2)).

Curve skeleton (`curve_skeleton`)
---------------------------------
1. Isotropic remesh: the mesh's signed distance on a grid (`vhgrasp.robot.hand.ObjectSdf`),
   triangulated by marching cubes (scikit-image) at `remesh_pitch`. This gives
   the well-shaped, evenly sized triangles that the contraction needs (the
   procedural meshes have long slivers) and is what a GPIS mesh looks like anyway.
2. Mean-curvature-flow contraction by Laplacian smoothing with attraction
   (Au et al. 2008, the first phase of Tagliasacchi et al. 2012): solve, per
   iteration, the sparse least-squares system ``[W_L L; W_H] V' = [0; W_H V]``
   with the cotangent Laplacian L of the current positions (own scipy.sparse
   code), W_L growing by `contraction_growth`, W_H the attraction to the
   previous positions scaled by the shrinking one-ring areas; stop when the
   surface area fell below `area_ratio_stop` of the start.
3. Connectivity surgery, simplified: instead of Tagliasacchi's edge-collapse
   with medial re-centering, the contracted vertices are clustered into nodes
   (farthest-point sampling with spacing `node_spacing` on the contracted
   positions, each vertex to its nearest sample); two nodes are joined when a
   mesh edge joins their vertices; the node graph's minimum spanning tree gives
   a tree skeleton (simplification: loops, e.g. a mug handle, are cut open
   once); leaf branches shorter than `min_branch_length` are pruned (the
   corner spurs of boxes). A node's position is the mean of its contracted
   vertices; its radius is the mean distance of its vertices' ORIGINAL
   positions to it (the local thickness).
4. Segments: the tree split at branch nodes (degree > 2) into chains.

Grasps (`plan_skeleton_grasps`)
-------------------------------
Power grasps across a segment: at positions spaced `position_step` along it,
with d the local principal axis (PCA of the segment's nodes within
`axis_window` of the position), G's y = +-d (so the segment lies across the
fingers, which curl in G's x-z plane and wrap it) and the approach G's z at
`num_approach_angles` angles perpendicular to d. The GCP starts where the
approach ray through the skeleton point leaves the surface (`start_at_surface`;
sphere tracing on the distance field) and backs off along -approach until the
open hand is free of collision, as in the surface planner. At leaf nodes, end
grasps approach along the segment (the cap of a can from above). Segments
locally thicker than `max_radius` are skipped.

Measured with `vhgrasp.robot.hand` (P_G >= 0.8, no table): across grasps succeed
51 % on a 2 cm-radius rod, 23 % at 2.5 cm, 0 % at 3 cm (the open hand's
aperture between thumb and fingers); end grasps on the 3.38 cm `cylinder` 56 %.
Starting on the skeleton point instead gave 5 % on the rod.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import trimesh
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from vhgrasp.grasping.planners.common import (
    GraspHypothesis,
    OpenHandGeometry,
    PlannerInputError,
    back_off_open_hand,
    distance_function,
    frames_from_approach_and_axis,
    object_distance_field,
    validate_mesh,
    within_approach_cone,
)
from vhgrasp.grasping.sdf import SURFACE_BAND_STEPS

__all__ = ["SkeletonConfig", "Skeleton", "SkeletonPlannerConfig", "curve_skeleton", "contract_mesh",
           "cotangent_laplacian", "plan_skeleton_grasps"]


@dataclass(frozen=True)
class SkeletonConfig:
    """Args:
        remesh_pitch: marching-cubes grid spacing of the isotropic remesh [m]; None: 1/30 of
            the bounding box diagonal, clamped to [3 mm, 1 cm]. Default None.
        max_iterations: contraction iterations (Au et al. use 10-20). Default 20.
        initial_laplacian_weight: W_L at the start, in units of 1 / sqrt(mean face area)
            (scale-free; 1.0 collapses a can in one step, 0.1 in about four). Default 0.1.
        contraction_growth: W_L factor per iteration (s_L). Default 3.0.
        max_laplacian_weight_ratio: W_L stops growing at this multiple of its start. Default 2048.
        area_ratio_stop: stop when the area fell below this share of the start. Default 1e-3.
        max_attraction: cap of W_H = sqrt(A_0 / A) per vertex; high, so that collapsed
            one-rings (the skeleton) hold while the Laplacian weight still grows. Default 1e6.
        node_spacing: cluster spacing of skeleton nodes [m]; None: 1/12 of the bounding
            box diagonal, at least 5 mm. Default None.
        min_branch_length: leaf branches shorter than this are pruned [m]; None: three
            node spacings (removes the corner spurs of a box, keeps a drill's handle).
            Default None.
    """

    remesh_pitch: float | None = None
    max_iterations: int = 20
    initial_laplacian_weight: float = 0.1
    contraction_growth: float = 3.0
    max_laplacian_weight_ratio: float = 2048.0
    area_ratio_stop: float = 1e-3
    max_attraction: float = 1e6
    node_spacing: float | None = None
    min_branch_length: float | None = None


@dataclass
class Skeleton:
    """A tree curve skeleton.

    Attributes:
        nodes: (K, 3) node positions [m].
        radii: (K,) mean distance of each node's surface vertices to it [m].
        edges: (E, 2) node index pairs (a tree: E = K - 1 for a connected mesh).
        segments: node index chains between branch/leaf nodes (each >= 2 nodes, or one
            node for a skeleton that is a single point, e.g. a ball).
        contracted_vertices: (n, 3) the contracted remesh vertices (for inspection).
    """

    nodes: np.ndarray
    radii: np.ndarray
    edges: np.ndarray
    segments: list[list[int]] = field(default_factory=list)
    contracted_vertices: np.ndarray | None = None

    def degrees(self) -> np.ndarray:
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes)) if len(self.edges) else \
            np.zeros(len(self.nodes), int)

    def segment_length(self, segment: list[int]) -> float:
        points = self.nodes[segment]
        return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


# --------------------------------------------------------------------------
# Contraction
# --------------------------------------------------------------------------


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray, max_cot: float = 1e4) -> sp.csr_matrix:
    """The cotangent Laplacian L (n x n, L_ij = (cot a_ij + cot b_ij) / 2, rows sum to 0).

    L @ V approximates -2 A H n (A: vertex area, H: mean curvature). Cotangents of
    degenerate (zero-area) triangles are clamped to +-max_cot so that a collapsed
    face does not make the system singular.
    """
    n = len(vertices)
    rows, cols, weights = [], [], []
    for corner in range(3):
        i, j, k = faces[:, corner], faces[:, (corner + 1) % 3], faces[:, (corner + 2) % 3]
        # The angle at corner i is opposite the edge (j, k).
        u, v = vertices[j] - vertices[i], vertices[k] - vertices[i]
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(cross, 1e-20)
        cot = np.clip(cot, -max_cot, max_cot) / 2
        rows += [j, k]
        cols += [k, j]
        weights += [cot, cot]
    rows, cols, weights = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    off = sp.coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()


def _one_ring_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    areas = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                          vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)
    return np.bincount(faces.ravel(), np.repeat(areas, 3), minlength=len(vertices))


def _solve_spd(lhs: sp.spmatrix, rhs: np.ndarray) -> np.ndarray:
    """Solve lhs @ X = rhs for a sparse symmetric positive definite lhs, all columns at once.

    One factorisation for the three coordinates, in SuperLU's symmetric mode (a minimum-degree
    ordering of lhs + lhs^T and diagonal pivots, which an SPD matrix allows): about ten times
    faster than a general LU per column, to within 1e-8 m of it on the planners' meshes."""
    lu = splu(sp.csc_matrix(lhs), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    return lu.solve(np.ascontiguousarray(rhs, dtype=float))


def contract_mesh(vertices: np.ndarray, faces: np.ndarray, config: SkeletonConfig = SkeletonConfig()) -> np.ndarray:
    """Contracted vertex positions (Au et al. 2008 Laplacian contraction), same order as vertices."""
    V = np.asarray(vertices, float).copy()
    faces = np.asarray(faces)
    n = len(V)
    area0 = _one_ring_areas(V, faces)
    total0 = area0.sum() / 3
    mean_face_area = total0 / len(faces)
    w_l = config.initial_laplacian_weight / np.sqrt(mean_face_area)
    w_l_max = w_l * config.max_laplacian_weight_ratio
    w_h = np.ones(n)
    previous_area = total0
    for _ in range(config.max_iterations):
        L = cotangent_laplacian(V, faces)
        lhs = (L.T @ L) * w_l**2 + sp.diags(w_h**2)
        rhs = (w_h**2)[:, None] * V
        V_new = _solve_spd(lhs, rhs)
        if not np.all(np.isfinite(V_new)):
            break  # numerically collapsed: keep the last good positions
        area = _one_ring_areas(V_new, faces)
        if area.sum() / 3 > previous_area:
            # The area grew: cotangents of near-degenerate triangles have taken over (what
            # Tagliasacchi's edge collapses prevent); the next steps would shrink the
            # skeleton itself, so stop at the last shrinking step.
            break
        V, previous_area = V_new, area.sum() / 3
        if previous_area < config.area_ratio_stop * total0:
            break
        # Capped growth (as Au et al.'s implementation): beyond it the Laplacian swamps the
        # attraction and the skeleton itself collapses towards a point.
        w_l = min(w_l * config.contraction_growth, w_l_max)
        w_h = np.sqrt(area0 / np.maximum(area, 1e-20 * area0.max()))
        w_h = np.minimum(w_h, config.max_attraction)  # collapsed rings stay put; the system stays finite
    return V


# --------------------------------------------------------------------------
# Skeleton graph
# --------------------------------------------------------------------------


def _isotropic_remesh(mesh: trimesh.Trimesh, pitch: float) -> trimesh.Trimesh:
    from skimage.measure import marching_cubes

    # Only the level-0 surface is wanted: the narrowest exact band gives the same triangles.
    field_ = object_distance_field(mesh, pitch, band_steps=SURFACE_BAND_STEPS)
    verts, faces, _, _ = marching_cubes(field_.values, level=0.0, spacing=(pitch,) * 3)
    remeshed = trimesh.Trimesh(verts + field_.origin, faces[:, ::-1], process=True)
    # Marching cubes on a field that is > 0 outside gives faces whose winding points inward
    # for skimage's convention; make the volume positive either way.
    if remeshed.volume < 0:
        remeshed.invert()
    components = remeshed.split(only_watertight=False)
    if len(components) > 1:
        remeshed = max(components, key=lambda m: len(m.faces))
    return remeshed


def _farthest_point_clusters(points: np.ndarray, spacing: float) -> np.ndarray:
    """Cluster label of each point: farthest-point seeds at least `spacing` apart, nearest seed."""
    seeds = [0]
    nearest = np.linalg.norm(points - points[0], axis=1)
    while nearest.max() > spacing:
        index = int(np.argmax(nearest))
        seeds.append(index)
        nearest = np.minimum(nearest, np.linalg.norm(points - points[index], axis=1))
    return cKDTree(points[seeds]).query(points)[1]


def _prune_short_leaves(nodes: np.ndarray, edges: list[tuple[int, int]], min_length: float) -> set[int]:
    """Nodes to drop: leaf branches (leaf .. first branch node) shorter than min_length, repeated."""
    removed: set[int] = set()
    changed = True
    while changed:
        changed = False
        adjacency: dict[int, set[int]] = {}
        for a, b in edges:
            if a in removed or b in removed:
                continue
            adjacency.setdefault(a, set()).add(b)
            adjacency.setdefault(b, set()).add(a)
        leaves = [v for v, nb in adjacency.items() if len(nb) == 1]
        for leaf in leaves:
            chain, length, previous, current = [leaf], 0.0, None, leaf
            while True:
                nexts = [v for v in adjacency[current] if v != previous]
                if len(nexts) != 1:
                    break
                nxt = nexts[0]
                length += float(np.linalg.norm(nodes[nxt] - nodes[current]))
                if len(adjacency[nxt]) != 2:
                    break  # nxt is the branch node (or the other leaf): stop before it
                chain.append(nxt)
                previous, current = current, nxt
            ends_at_branch = len(adjacency[nxt]) > 2 if nexts else False
            if ends_at_branch and length < min_length and not (set(chain) & removed):
                removed.update(chain)
                changed = True
                break  # adjacency changed: recompute
    return removed


def _split_segments(num_nodes: int, edges: np.ndarray) -> list[list[int]]:
    if len(edges) == 0:
        return [[i] for i in range(num_nodes)]
    adjacency: dict[int, list[int]] = {i: [] for i in range(num_nodes)}
    for a, b in edges:
        adjacency[int(a)].append(int(b))
        adjacency[int(b)].append(int(a))
    stops = {v for v, nb in adjacency.items() if len(nb) != 2}
    segments, used = [], set()
    for start in sorted(stops):
        for nxt in adjacency[start]:
            if (start, nxt) in used:
                continue
            chain = [start, nxt]
            used.update({(start, nxt), (nxt, start)})
            while chain[-1] not in stops:
                a, b = chain[-2], chain[-1]
                c = next(v for v in adjacency[b] if v != a)
                used.update({(b, c), (c, b)})
                chain.append(c)
            segments.append(chain)
    if not segments and num_nodes:  # a closed loop without stops (cannot occur in a tree)
        segments.append(list(range(num_nodes)))
    return segments


def curve_skeleton(mesh: trimesh.Trimesh, config: SkeletonConfig = SkeletonConfig()) -> Skeleton:
    """The tree curve skeleton of a watertight mesh (see the module docstring for the steps)."""
    mesh = validate_mesh(mesh)
    diagonal = float(np.linalg.norm(mesh.extents))
    pitch = config.remesh_pitch or float(np.clip(diagonal / 30, 0.003, 0.01))
    spacing = config.node_spacing or max(diagonal / 12, 0.005)
    min_branch = config.min_branch_length if config.min_branch_length is not None else 3.0 * spacing
    remeshed = _isotropic_remesh(mesh, pitch)
    original = np.asarray(remeshed.vertices, float)
    faces = np.asarray(remeshed.faces)
    contracted = contract_mesh(original, faces, config)

    labels = _farthest_point_clusters(contracted, spacing)
    count = labels.max() + 1
    members = [np.flatnonzero(labels == c) for c in range(count)]
    nodes = np.array([contracted[m].mean(axis=0) for m in members])
    edge_labels = labels[remeshed.edges_unique]
    edge_labels = edge_labels[edge_labels[:, 0] != edge_labels[:, 1]]
    graph = sp.coo_matrix((np.linalg.norm(nodes[edge_labels[:, 0]] - nodes[edge_labels[:, 1]], axis=1) + 1e-9,
                           (edge_labels[:, 0], edge_labels[:, 1])), shape=(count, count)).tocsr()
    graph = graph.maximum(graph.T)
    tree = csgraph.minimum_spanning_tree(graph).tocoo()
    edges = [(int(a), int(b)) for a, b in zip(tree.row, tree.col)]

    removed = _prune_short_leaves(nodes, edges, min_branch) if count > 2 else set()
    keep = np.array([i for i in range(count) if i not in removed])
    new_index = -np.ones(count, int)
    new_index[keep] = np.arange(len(keep))
    edges = np.array([(new_index[a], new_index[b]) for a, b in edges
                      if a not in removed and b not in removed], dtype=int).reshape(-1, 2)
    # Pruned vertices join the nearest kept node for the radius estimate.
    kept_nodes = nodes[keep]
    owner = cKDTree(kept_nodes).query(contracted)[1]
    radii = np.array([np.linalg.norm(original[owner == i] - kept_nodes[i], axis=1).mean()
                      if np.any(owner == i) else 0.0 for i in range(len(keep))])
    return Skeleton(kept_nodes, radii, edges, _split_segments(len(keep), edges), contracted)


# --------------------------------------------------------------------------
# Grasps
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class SkeletonPlannerConfig:
    """Args:
        skeleton: how the skeleton is built (`SkeletonConfig`).
        position_step: spacing of grasp positions along a segment [m]. Default 1 cm.
        num_approach_angles: approach directions per position, evenly around the segment.
            Default 8.
        both_hand_sides: also the pose turned 180 degrees about the approach (thumb on the
            other side of the segment). Default True.
        end_grasps: add grasps at leaf nodes approaching along the segment. Default True.
        num_end_rolls: rolls about the approach of each end grasp. Default 8.
        axis_window: half-length of the skeleton piece whose PCA gives the local axis [m].
            Default 2 cm.
        max_radius: segments locally thicker than this are not grasped across [m] (the
            ARMAR-6 hand wraps up to about 5 cm). Default 0.06.
        start_at_surface: start the back-off with the GCP where the approach ray through the
            skeleton point enters the surface (True, default), or on the skeleton point
            (False). With the ARMAR-6 hand the GCP on the surface is where power grasps
            close well: a can's across-grasps started on the axis all had P_G < 0.8.
        back_off_step, max_back_off, clearance, distance_resolution: as in
            `SurfacePlannerConfig` (5 mm, 0.15 m, 3 mm, 4 mm).
    """

    skeleton: SkeletonConfig = SkeletonConfig()
    position_step: float = 0.01
    num_approach_angles: int = 8
    both_hand_sides: bool = True
    end_grasps: bool = True
    num_end_rolls: int = 8
    axis_window: float = 0.02
    max_radius: float = 0.06
    start_at_surface: bool = True
    back_off_step: float = 0.005
    max_back_off: float = 0.15
    clearance: float = 0.003
    distance_resolution: float = 0.004

    def __post_init__(self) -> None:
        for name in ("num_approach_angles", "num_end_rolls"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise PlannerInputError(f"{name} must be an integer >= 1, got {value}")
        for name in ("position_step", "axis_window", "max_radius", "back_off_step", "distance_resolution"):
            if not getattr(self, name) > 0:
                raise PlannerInputError(f"{name} must be > 0, got {getattr(self, name)}")


def _perpendicular_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _local_axis(points: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    centred = points - points.mean(axis=0)
    if len(points) < 2 or np.linalg.norm(centred) < 1e-9:
        return fallback
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    return axis / np.linalg.norm(axis)


def _positions_along(polyline: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every `step` along a polyline (centred, at least one) and their arc lengths."""
    lengths = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    total = cumulative[-1]
    count = max(1, int(np.floor(total / step)) + 1)
    arcs = (total - (count - 1) * step) / 2 + step * np.arange(count)
    points = np.column_stack([np.interp(arcs, cumulative, polyline[:, c]) for c in range(3)])
    return points, arcs


def _surface_exit_distances(distance_field, points: np.ndarray, directions: np.ndarray,
                            max_iterations: int = 100) -> np.ndarray:
    """Distance from inside points along unit directions to where the ray leaves the object.

    Sphere tracing on the signed distance: inside, a step of |d| cannot cross the
    surface (the ball of radius |d| is inside), so the march stops at the exit point.
    """
    t = np.zeros(len(points))
    for _ in range(max_iterations):
        d = distance_field(points + t[:, None] * directions)
        inside = d < 0
        if not inside.any():
            break
        t[inside] += np.maximum(-d[inside], 5e-4)
    return t


def plan_skeleton_grasps(
    mesh: trimesh.Trimesh,
    config: SkeletonPlannerConfig = SkeletonPlannerConfig(),
    hand_geometry: OpenHandGeometry | None = None,
    distance_field=None,
    skeleton: Skeleton | None = None,
    max_approach_angle_deg: float | None = None,
) -> list[GraspHypothesis]:
    """Power-grasp hypotheses across the curve-skeleton segments of a watertight mesh.

    Args:
        mesh: the (estimated) object surface, watertight.
        config: skeleton and sampling parameters.
        hand_geometry: the open hand in G (default `OpenHandGeometry.from_model()`).
        distance_field: an `ObjectSdf` or a signed distance (> 0 outside) callable; default
            `object_distance_field(mesh, config.distance_resolution)`.
        skeleton: a precomputed `curve_skeleton(mesh)` (default: computed here).
        max_approach_angle_deg: when given, S5's direction rule on the start poses
            (`within_approach_cone`): those approaching farther from straight down are not
            backed off nor returned, the rest come out as without it.
    Returns:
        Hypotheses (planner "skeleton", preshape "power"); metadata: segment (index),
        skeleton_point, axis, local_radius, kind ("across" or "end"), back_off [m] (from
        the skeleton point, the way out to the surface included).
    """
    mesh = validate_mesh(mesh)
    hand_geometry = hand_geometry or OpenHandGeometry.from_model()
    distance_field = distance_field or object_distance_field(mesh, config.distance_resolution)
    skeleton = skeleton or curve_skeleton(mesh, config.skeleton)
    radius_tree = cKDTree(skeleton.nodes)

    starts, metadata = [], []
    angles = np.arange(config.num_approach_angles) * (2 * np.pi / config.num_approach_angles)
    sides = (1.0, -1.0) if config.both_hand_sides else (1.0,)
    principal = _local_axis(np.asarray(mesh.vertices), np.array([0.0, 0.0, 1.0]))
    for segment_index, segment in enumerate(skeleton.segments):
        polyline = skeleton.nodes[segment]
        positions, _ = _positions_along(polyline, config.position_step)
        for p in positions:
            near = skeleton.nodes[radius_tree.query_ball_point(p, config.axis_window)]
            # A single-node segment (a ball's skeleton) has no direction: the mesh's principal axis.
            fallback = _local_axis(polyline, principal)
            d = _local_axis(near, fallback) if len(near) >= 2 else fallback
            local_radius = float(skeleton.radii[radius_tree.query(p)[1]])
            if local_radius > config.max_radius:
                continue
            e1, e2 = _perpendicular_basis(d)
            for angle in angles:
                approach = np.cos(angle) * e1 + np.sin(angle) * e2
                for side in sides:
                    starts.append(frames_from_approach_and_axis(approach, side * d, p)[0])
                    metadata.append({"segment": segment_index, "skeleton_point": p.copy(), "axis": d.copy(),
                                     "local_radius": local_radius, "kind": "across", "approach_angle": float(angle)})
    if config.end_grasps:
        degrees = skeleton.degrees()
        rolls = np.arange(config.num_end_rolls) * (2 * np.pi / config.num_end_rolls)
        for segment_index, segment in enumerate(skeleton.segments):
            if len(segment) < 2:
                continue
            for end, inner in ((segment[0], segment[1:]), (segment[-1], segment[-2::-1])):
                if degrees[end] != 1:
                    continue
                p = skeleton.nodes[end]
                window = skeleton.nodes[[end] + list(inner)]
                window = window[np.linalg.norm(window - p, axis=1) <= max(config.axis_window, 1e-9)]
                tangent = skeleton.nodes[inner[0]] - p if len(window) < 2 else _local_axis(window, None)
                tangent = tangent / np.linalg.norm(tangent)
                if np.dot(tangent, skeleton.nodes[inner[0]] - p) < 0:
                    tangent = -tangent  # approach into the object, from the end
                e1, e2 = _perpendicular_basis(tangent)
                for roll in rolls:
                    y_axis = np.cos(roll) * e1 + np.sin(roll) * e2
                    starts.append(frames_from_approach_and_axis(tangent, y_axis, p)[0])
                    metadata.append({"segment": segment_index, "skeleton_point": p.copy(), "axis": tangent.copy(),
                                     "local_radius": float(skeleton.radii[end]), "kind": "end",
                                     "roll": float(roll)})
    if not starts:
        return []
    starts = np.stack(starts)
    if max_approach_angle_deg is not None:
        candidates = np.flatnonzero(within_approach_cone(starts, max_approach_angle_deg))
        starts, metadata = starts[candidates], [metadata[index] for index in candidates]
        if not len(starts):
            return []
    exit_distance = np.zeros(len(starts))
    if config.start_at_surface:
        exit_distance = _surface_exit_distances(distance_function(distance_field), starts[:, :3, 3],
                                                -starts[:, :3, 2])
        starts[:, :3, 3] -= exit_distance[:, None] * starts[:, :3, 2]
    poses, distances, free = back_off_open_hand(starts, hand_geometry, distance_field, config)
    kept = np.flatnonzero(free)
    return GraspHypothesis.batch(
        poses[kept], [dict(metadata[index], back_off=float(distances[index] + exit_distance[index])) for index in kept],
        preshape="power", planner="skeleton")
