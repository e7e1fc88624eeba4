"""The compiled loops of the kinematic hand (`vhgrasp.robot.hand`): the closing steps of
`KinematicHand.close` pose by pose, each link's distance to the object's signed distance field
(and the table), and the palm box's distance, coarse samples first. numba compiles them once
per machine (cached in this package's __pycache__); their arguments are the hand's arrays as
`KinematicHand` lays them out.
"""

from __future__ import annotations

import numba
import numpy as np

from vhgrasp.grasping.sdf import distance_at

__all__ = ["close_fingers", "link_distances", "palm_distances"]


@numba.njit(cache=True)
def close_fingers(q, moving, X_WP, fixed, parent, lengths, radius, sample_offset, sample_starts,
                   sample_counts, near_distance, finger_starts, finger_of_joint, moves, lever_bound, upper,
                   values, origin, spacing, bounds, table_z, tol, min_step, max_step,
                   max_iterations):  # pragma: no cover (compiled)
    """The closing steps of `KinematicHand.close` (its docstring), pose by pose: q (N, 14)
    is advanced in place from the preshape; `moving` (N, 14) marks the joints free to
    move. Returns the number of steps of the pose that took the most (the vectorised
    loop's count). Per pose and step: forward kinematics, each link's obstacle distance
    (object, and the table unless `table_z` is NaN), a finger whose last step went deeper
    than `tol` steps back and halves its smallest step, joints stop when their link or a
    distal one touches, and each finger advances by its conservative bound."""
    n, J = q.shape
    F = finger_starts.shape[0]
    finger_ends = np.empty(F, np.int64)
    for f in range(F):
        finger_ends[f] = finger_starts[f + 1] if f + 1 < F else J
    poses = np.empty((J, 3, 4))
    d = np.empty(J)
    q_prev = np.empty(J)
    d_prev = np.empty(J)
    moved = np.empty(J, np.bool_)
    floor_step = np.empty(F)
    lever = np.empty(J)
    live = np.empty(F, np.bool_)
    most = 0
    for i in range(n):
        for j in range(J):
            q_prev[j] = q[i, j]
            d_prev[j] = np.inf
            moved[j] = False
        for f in range(F):
            floor_step[f] = min_step
        steps = 0
        for _ in range(max_iterations):
            any_moving = False
            for j in range(J):
                any_moving = any_moving or moving[i, j]
            if not any_moving:
                break
            steps += 1
            # A finger none of whose joints moves or moved in the last step keeps its poses and
            # distances (and nothing below changes for it): only the others are recomputed.
            for f in range(F):
                live[f] = False
                for j in range(finger_starts[f], finger_ends[f]):
                    live[f] = live[f] or moving[i, j] or moved[j]
            # Forward kinematics: pose_j = pose_parent (or X_WP) @ fixed_j @ RotX(q_j).
            for j in range(J):
                if not live[finger_of_joint[j]]:
                    continue
                c, s_ = np.cos(q[i, j]), np.sin(q[i, j])
                for row in range(3):
                    for col in range(4):
                        if parent[j] < 0:
                            acc = 0.0
                            for k in range(4):
                                acc += X_WP[i, row, k] * _local(fixed, j, k, col, c, s_)
                        else:
                            acc = 0.0
                            for k in range(3):
                                acc += poses[parent[j], row, k] * _local(fixed, j, k, col, c, s_)
                            if col == 3:
                                acc += poses[parent[j], row, 3]
                        poses[j, row, col] = acc
            # Link distances: the centre bound, or the axis samples for near links.
            for j in range(J):
                if live[finger_of_joint[j]]:
                    d[j] = link_distance(poses[j, 0, 3], poses[j, 1, 3], poses[j, 2, 3], poses[j, 0, 1],
                                          poses[j, 1, 1], poses[j, 2, 1], j, lengths, radius, sample_offset,
                                          sample_starts, sample_counts, near_distance, False, table_z, values,
                                          origin, spacing, bounds)[0]
            # Overshoot: the finger steps back and halves its smallest step.
            for f in range(F):
                over = False
                for j in range(finger_starts[f], finger_ends[f]):
                    over = over or (d[j] < -tol and moved[j])
                if over:
                    for j in range(finger_starts[f], finger_ends[f]):
                        q[i, j] = q_prev[j]
                        d[j] = d_prev[j]
                    floor_step[f] = 0.5 * floor_step[f]
            # Joint j stops when its link or a link distal to it touches.
            for j in range(J):
                if moving[i, j]:
                    for k in range(J):
                        if moves[j, k] and d[k] <= tol:
                            moving[i, j] = False
                            break
            for k in range(J):
                total = 0.0
                for j in range(J):
                    if moving[i, j]:
                        total += lever_bound[j, k]
                lever[k] = total
            for f in range(F):
                finger_safe = np.inf
                finger_lever = 0.0
                for k in range(finger_starts[f], finger_ends[f]):
                    if lever[k] > 0:
                        finger_safe = min(finger_safe, (d[k] - 0.5 * tol) / lever[k])
                    finger_lever = max(finger_lever, lever[k])
                no_penetration = 0.5 * tol / finger_lever if finger_lever > 0 else max_step
                smallest = max(floor_step[f], no_penetration)
                step = min(max(finger_safe, smallest), max_step)
                for j in range(finger_starts[f], finger_ends[f]):
                    q_prev[j] = q[i, j]
                    d_prev[j] = d[j]
                    new = q[i, j] + min(step, upper[j] - q[i, j]) if moving[i, j] else q[i, j]
                    if new >= upper[j] - 1e-12:
                        new = upper[j]
                        moving[i, j] = False
                    q[i, j] = new
            for k in range(J):
                moved[k] = lever[k] > 0
        most = max(most, steps)
    return most


@numba.njit(cache=True, inline="always")
def _local(fixed, j, k, col, c, s):  # pragma: no cover (compiled)
    """Entry (k, col) of fixed_j @ RotX(q_j), with c = cos q_j, s = sin q_j."""
    if col == 1:
        return c * fixed[j, k, 1] + s * fixed[j, k, 2]
    if col == 2:
        return -s * fixed[j, k, 1] + c * fixed[j, k, 2]
    return fixed[j, k, col]


@numba.njit(cache=True)
def link_distance(ox, oy, oz, ux, uy, uz, j, lengths, radius, sample_offset, sample_starts, sample_counts,
                   near_distance, all_points, table_z, values, origin, spacing, bounds):  # pragma: no cover
    """One capsule's obstacle distance and its axis point nearest to the object: link j from
    (ox, oy, oz) along -(ux, uy, uz) (see `link_distances`)."""
    half = 0.5 * lengths[j]
    cx, cy, cz = ox - half * ux, oy - half * uy, oz - half * uz
    bound = distance_at(values, origin, spacing, bounds, cx, cy, cz) - half - radius
    if not (all_points or bound <= near_distance):
        if not np.isnan(table_z):
            bound = min(bound, min(oz, oz - lengths[j] * uz) - radius - table_z)
        return bound, cx, cy, cz
    best, bx, by, bz = np.inf, cx, cy, cz
    for k in range(sample_starts[j], sample_starts[j] + sample_counts[j]):
        t = sample_offset[k]
        px, py, pz = ox - t * ux, oy - t * uy, oz - t * uz
        value = distance_at(values, origin, spacing, bounds, px, py, pz)
        if not np.isnan(table_z):
            value = min(value, pz - table_z)
        if value < best:
            best, bx, by, bz = value, px, py, pz
    return best - radius, bx, by, bz


@numba.njit(cache=True)
def link_distances(origins, directions, lengths, radius, sample_offset, sample_starts, sample_counts,
                           near_distance, all_points, table_z, values, origin, spacing,
                           bounds):  # pragma: no cover (compiled)
    """`KinematicHand._link_distances` for link origins and axis directions (A, L, 3): the
    capsule-obstacle distances (A, L) and each link's axis sample nearest to the object
    (A, L, 3; the link centre where the axis was not sampled). A link whose centre bound
    sdf(centre) - length / 2 - radius exceeds `near_distance` keeps that bound (unless
    `all_points`); the table (`table_z`, NaN: none) bounds the axis samples, or the link's
    lower end for unsampled links."""
    A, L = origins.shape[0], origins.shape[1]
    distance = np.empty((A, L))
    best_points = np.empty((A, L, 3))
    for a in range(A):
        for j in range(L):
            distance[a, j], best_points[a, j, 0], best_points[a, j, 1], best_points[a, j, 2] = link_distance(
                origins[a, j, 0], origins[a, j, 1], origins[a, j, 2], directions[a, j, 0], directions[a, j, 1],
                directions[a, j, 2], j, lengths, radius, sample_offset, sample_starts, sample_counts,
                near_distance, all_points, table_z, values, origin, spacing, bounds)
    return distance, best_points


@numba.njit(cache=True)
def palm_distances(X_WP, coarse, samples, children, children_starts, children_counts, cover_radius, tol,
                          values, origin, spacing, bounds):  # pragma: no cover (compiled)
    """`KinematicHand._palm_distance`: the palm's smallest object distance (N,) and its
    point (N, 3); the fine samples of a coarse sample are evaluated only where the coarse
    distance is within their covering radius (+ tol)."""
    n = X_WP.shape[0]
    best = np.empty(n)
    best_point = np.empty((n, 3))
    for i in range(n):
        lowest = np.inf
        found = np.inf
        for c in range(coarse.shape[0]):
            x = X_WP[i, 0, 0] * coarse[c, 0] + X_WP[i, 0, 1] * coarse[c, 1] + X_WP[i, 0, 2] * coarse[c, 2] + X_WP[i, 0, 3]
            y = X_WP[i, 1, 0] * coarse[c, 0] + X_WP[i, 1, 1] * coarse[c, 1] + X_WP[i, 1, 2] * coarse[c, 2] + X_WP[i, 1, 3]
            z = X_WP[i, 2, 0] * coarse[c, 0] + X_WP[i, 2, 1] * coarse[c, 1] + X_WP[i, 2, 2] * coarse[c, 2] + X_WP[i, 2, 3]
            d = distance_at(values, origin, spacing, bounds, x, y, z)
            if d < lowest:
                lowest = d
                if found == np.inf:
                    best_point[i, 0], best_point[i, 1], best_point[i, 2] = x, y, z
            if d <= cover_radius + tol:
                for k in range(children_starts[c], children_starts[c] + children_counts[c]):
                    s = children[k]
                    fx = (X_WP[i, 0, 0] * samples[s, 0] + X_WP[i, 0, 1] * samples[s, 1] + X_WP[i, 0, 2] * samples[s, 2]
                          + X_WP[i, 0, 3])
                    fy = (X_WP[i, 1, 0] * samples[s, 0] + X_WP[i, 1, 1] * samples[s, 1] + X_WP[i, 1, 2] * samples[s, 2]
                          + X_WP[i, 1, 3])
                    fz = (X_WP[i, 2, 0] * samples[s, 0] + X_WP[i, 2, 1] * samples[s, 1] + X_WP[i, 2, 2] * samples[s, 2]
                          + X_WP[i, 2, 3])
                    fd = distance_at(values, origin, spacing, bounds, fx, fy, fz)
                    if fd < found:
                        found = fd
                        best_point[i, 0], best_point[i, 1], best_point[i, 2] = fx, fy, fz
        # No fine sample evaluated: farther than the cover radius, a lower bound > tol
        # (no contact, no collision), at the nearest coarse sample.
        best[i] = found if found < np.inf else max(lowest - cover_radius, 2 * tol)
    return best_point, best
