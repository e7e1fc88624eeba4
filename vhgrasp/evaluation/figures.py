"""Fig. 7-style pictures (after Ottenhaus et al.): grasps on the variance-coloured GPIS.

`grasp_figure` draws, from plain arrays, two 3D views of the GPIS 0-level surface (one from the
camera's side, one from the side it could not see) coloured by the posterior standard
deviation of f (viridis: dark = certain), the camera's points, the touch lines and the felt
contacts, the best hypotheses as approach arrows ending at the grasp centre and coloured by
score, each marked by its ground-truth success where that is known, and the selected grasp;
below, the same hypotheses ranked by score, so which of the high scorers truly succeed reads
at a glance. `knowledge_figure` does the same for a `systems.layers.RunKnowledge` (any object
with its fields).

Pure matplotlib on the Agg backend, imported inside the functions: importing this module costs
nothing (the command line's start-up stays light).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vhgrasp.atomic import atomic_save_figure

STD_COLOURMAP = "viridis"
SCORE_COLOURMAP = "plasma"
POINT_COLOUR = "#ff8c00"
TOUCH_COLOUR = "#1a66ff"
SUCCESS_COLOUR = "#1a9641"
FAILURE_COLOUR = "#d7191c"
SELECTED_COLOUR = "#ff33cc"
ARROW_LENGTH = 0.05  # [m] of a hypothesis' approach arrow
DEFAULT_TOP = 10
DEFAULT_SIZE_PX = (1500, 950)
MESH_RESOLUTION = 40  # marching cubes of the drawn estimate (as the replay's)


@dataclass(frozen=True)
class GraspFigure:
    """What `grasp_figure` wrote: the PNG, its colour scales and which hypotheses it drew."""

    path: Path
    size_px: tuple[int, int]  # (width, height)
    std_range: tuple[float, float]  # posterior std of f on the mesh's vertices: min, max
    score_range: tuple[float, float] | None  # of the drawn hypotheses; None without any
    drawn: np.ndarray  # indices into the given poses, best score first (the selected one last when outside the top)


def _points(name: str, values, allow_none: bool = True) -> np.ndarray | None:
    if values is None:
        if allow_none:
            return None
        raise ValueError(f"{name} is required")
    array = np.asarray(values, float)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3) points, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has NaN or infinite entries")
    return array


def _touch_segments(touch_lines) -> np.ndarray:
    lines = np.asarray([np.asarray(line, float) for line in touch_lines], float) if len(touch_lines) else np.zeros((0, 2, 3))
    if lines.ndim != 3 or lines.shape[1:] != (2, 3):
        raise ValueError(f"touch_lines must be pairs (start (3,), end (3,)), got shape {lines.shape}")
    return lines


def clipped_to_box(segments: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The parts of segments (S, 2, 3) inside the box [lower, upper] (Liang-Barsky), and which of
    them keep their start; segments that miss the box are left out."""
    starts, deltas = segments[:, 0], segments[:, 1] - segments[:, 0]
    enter, leave = np.zeros(len(segments)), np.ones(len(segments))
    for axis in range(3):
        d = deltas[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_low, t_high = (lower[axis] - starts[:, axis]) / d, (upper[axis] - starts[:, axis]) / d
        parallel = np.abs(d) < 1e-15
        near, far = np.minimum(t_low, t_high), np.maximum(t_low, t_high)
        enter = np.where(parallel, enter, np.maximum(enter, near))
        leave = np.where(parallel, leave, np.minimum(leave, far))
    hits = leave >= enter
    clipped = np.stack([starts + enter[:, None] * deltas, starts + leave[:, None] * deltas], axis=1)
    return clipped[hits], (enter <= 0.0)[hits]


def drawn_hypotheses(scores, top: int = DEFAULT_TOP, selected: int | None = None) -> np.ndarray:
    """The indices a figure draws: the `top` best scores, best first, then `selected` when it is
    not among them (S7 takes the best the arm can reach, which may rank lower)."""
    order = np.argsort(-np.asarray(scores, float), kind="stable")[:max(int(top), 0)]
    if selected is not None and selected not in order:
        order = np.append(order, int(selected))
    return order.astype(int)


def _viewer_azimuth(points, normals, camera_position) -> float:
    """The azimuth [deg] of the camera's side around the object: from the camera's position, or
    the mean outward normal of the points it saw (they face it)."""
    if points is None or not len(points):
        return -60.0
    if camera_position is not None:
        direction = np.asarray(camera_position, float) - points.mean(axis=0)
    elif normals is not None and len(normals):
        direction = normals.mean(axis=0)
    else:
        return -60.0
    if np.hypot(direction[0], direction[1]) < 1e-9:
        return -60.0
    return math.degrees(math.atan2(direction[1], direction[0]))


def _towards_viewer(elevation: float, azimuth: float) -> np.ndarray:
    """Unit vector from the scene to matplotlib's 3D viewer at (elevation, azimuth) [deg]."""
    e, a = math.radians(elevation), math.radians(azimuth)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _shaded(colours: np.ndarray, face_normals: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Face colours lit from `light`, only gently (0.7..1.0 of the colour): the colour carries the
    std, the light only the shape."""
    lit = 0.7 + 0.3 * np.clip(face_normals @ light, 0.0, 1.0)
    shaded = colours.copy()
    shaded[:, :3] *= lit[:, None]
    return shaded


def _equal_limits(ax, points: np.ndarray) -> None:
    lower, upper = points.min(axis=0), points.max(axis=0)
    centre, half = (lower + upper) / 2, 0.55 * float((upper - lower).max())
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.1)


def grasp_figure(path, gpis, *, points=None, normals=None, touch_lines=(), contacts=None, poses=None,
                 scores=None, success=None, selected: int | None = None, top: int = DEFAULT_TOP,
                 title: str = "", score_name: str = "score", ranks=None, hypothesis_count: int | None = None,
                 camera_position=None, mesh=None, size_px: tuple[int, int] = DEFAULT_SIZE_PX, dpi: float = 100.0) -> GraspFigure:
    """A Fig. 7-style PNG at `path`, written atomically; returns what it drew.

    Args:
        gpis: the estimate (`vhgrasp.perception.gpis.Gpis`): its 0-level mesh coloured by posterior std.
        points, normals: (N, 3) the camera's object points and their outward normals (world frame).
        touch_lines: ((start, end), ...) the planned touches.
        contacts: (K, 3) the contact points felt.
        poses, scores: (H, 4, 4) hypotheses (grasp centre at the origin, approach along z) and
            (H,) their scores; the best `top` are drawn.
        success: (H,) bool, the ground truth of each hypothesis (only the drawn ones are read).
        selected: index into poses of the selected grasp, drawn even outside the top.
        title: the figure's title (name the object, the touches and the scorer).
        ranks, hypothesis_count: when `poses` are a part of a run's hypotheses, their ranks by
            score there (1 = best) and how many there were (default: their own order and count).
        camera_position: (3,) where the camera stood; without it, the side the normals face.
        mesh: the estimate's mesh when the caller has it (else `gpis.surface_mesh(40)`).
        size_px: (width, height) of the PNG in pixels.
    """
    # The Agg canvas of a bare Figure, not pyplot: a caller's backend (a notebook's inline one) stays as it is.
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    path = Path(path)
    points = _points("points", points)
    normals = _points("normals", normals)
    if normals is not None and (points is None or len(normals) != len(points)):
        raise ValueError(f"normals ({len(normals)}) must match points "
                         f"({0 if points is None else len(points)}) one to one")
    touches = _touch_segments(touch_lines)
    contacts = _points("contacts", contacts)
    if poses is None:
        poses = np.zeros((0, 4, 4))
    poses = np.asarray(poses, float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (H, 4, 4), got shape {poses.shape}")
    scores = np.zeros(0) if scores is None else np.asarray(scores, float).reshape(-1)
    if len(scores) != len(poses):
        raise ValueError(f"scores ({len(scores)}) must match poses ({len(poses)}) one to one")
    if success is not None:
        success = np.asarray(success, bool).reshape(-1)
        if len(success) != len(poses):
            raise ValueError(f"success ({len(success)}) must match poses ({len(poses)}) one to one")
    ranks = np.argsort(np.argsort(-scores, kind="stable"), kind="stable") + 1 if ranks is None else \
        np.asarray(ranks, int).reshape(-1)
    if len(ranks) != len(poses):
        raise ValueError(f"ranks ({len(ranks)}) must match poses ({len(poses)}) one to one")
    hypothesis_count = len(poses) if hypothesis_count is None else int(hypothesis_count)
    if selected is not None and not 0 <= int(selected) < len(poses):
        raise ValueError(f"selected index {selected} is not one of the {len(poses)} poses")
    width, height = (int(v) for v in size_px)
    if width < 200 or height < 200:
        raise ValueError(f"size_px must be at least 200 x 200, got {size_px}")

    mesh = mesh if mesh is not None else gpis.surface_mesh(MESH_RESOLUTION)
    vertices = np.asarray(mesh.vertices, float)
    faces = np.asarray(mesh.faces, int)
    vertex_std = np.sqrt(np.maximum(gpis.variance(vertices), 0.0))
    std_range = (float(vertex_std.min()), float(vertex_std.max()))
    std_norm = Normalize(*std_range) if std_range[1] > std_range[0] else Normalize(std_range[0], std_range[0] + 1e-9)
    face_colours = colormaps[STD_COLOURMAP](std_norm(vertex_std[faces].mean(axis=1)))
    face_normals = np.asarray(mesh.face_normals, float)

    drawn = drawn_hypotheses(scores, top, selected) if len(poses) else np.zeros(0, int)
    score_range = (float(scores[drawn].min()), float(scores[drawn].max())) if len(drawn) else None
    score_norm = None
    if score_range is not None:
        lo, hi = score_range
        score_norm = Normalize(lo, hi) if hi > lo else Normalize(lo - 0.5, lo + 0.5)
    score_colours = colormaps[SCORE_COLOURMAP]
    centres = poses[drawn, :3, 3]
    tails = centres - ARROW_LENGTH * poses[drawn, :3, 2]
    # Contacts face outwards along -grad f (f grows inwards): culled like the points behind the surface.
    contact_normals = None
    if contacts is not None and len(contacts):
        gradient = np.asarray(gpis.gradient(contacts), float)
        contact_normals = -gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-12)

    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    # The ranking below the views only where there are hypotheses (a reconstruction has none).
    rows = (4.0, 1.3) if len(drawn) else (1.0,)
    grid = fig.add_gridspec(len(rows), 3, height_ratios=rows, width_ratios=(1.0, 1.0, 0.04),
                            left=0.05, right=0.92, top=0.9, bottom=0.14 if len(drawn) else 0.08,
                            hspace=0.16, wspace=0.1)
    fig.suptitle(title or "grasps on the GPIS estimate", fontsize=13, y=0.985)
    # The view frames the object: touch lines (up to S2's full travel) are cut at a margin around it.
    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    margin = 0.35 * float((upper - lower).max())
    touches, touch_starts_shown = clipped_to_box(touches, lower - margin, upper + margin) if len(touches) else \
        (touches, np.zeros(0, bool))
    extent = [vertices]
    for part in (points, contacts, touches.reshape(-1, 3), centres, tails):
        if part is not None and len(part):
            extent.append(part)
    extent = np.vstack(extent)

    camera_azimuth = _viewer_azimuth(points, normals, camera_position)
    elevation = 28.0
    views = (("from the camera's side", camera_azimuth - 25.0), ("from the unseen side", camera_azimuth + 155.0))
    for column, (view_name, azimuth) in enumerate(views):
        ax = fig.add_subplot(grid[0, column], projection="3d", computed_zorder=False)
        towards_viewer = _towards_viewer(elevation, azimuth)
        light = towards_viewer + np.array([0.0, 0.0, 0.6])
        light /= np.linalg.norm(light)
        lit_colours = _shaded(face_colours, face_normals, light)
        # Edges in the faces' own colours close the antialiasing seams between triangles.
        ax.add_collection3d(Poly3DCollection(vertices[faces], facecolors=lit_colours, edgecolors=lit_colours,
                                             linewidths=0.3, zorder=1))
        # mplot3d draws each artist whole, in the order added: what lies behind the surface is
        # drawn faint, so the picture does not claim it can be seen through the estimate.
        if points is not None and len(points):
            facing = (normals @ towards_viewer > 0.0) if normals is not None else np.ones(len(points), bool)
            ax.scatter(*points[facing].T, s=7, c=POINT_COLOUR, edgecolors="none", depthshade=False, zorder=3)
            ax.scatter(*points[~facing].T, s=4, c=POINT_COLOUR, alpha=0.18, edgecolors="none", depthshade=False,
                       zorder=2)
        if len(touches):
            # A touch moving towards the viewer comes from behind the object: dashed and faint.
            from_behind = (touches[:, 1] - touches[:, 0]) @ towards_viewer > 0.0
            for mask, style, alpha in ((~from_behind, "solid", 1.0), (from_behind, "dashed", 0.45)):
                if np.any(mask):
                    ax.add_collection3d(Line3DCollection(touches[mask], colors=TOUCH_COLOUR, linewidths=2.2,
                                                         linestyles=style, alpha=alpha, zorder=4))
                    starts = touches[mask & touch_starts_shown, 0]
                    ax.scatter(*starts.T, s=18, c=TOUCH_COLOUR, marker="s", alpha=alpha, depthshade=False, zorder=4)
        if contact_normals is not None:
            facing = contact_normals @ towards_viewer > 0.0
            for mask, alpha in ((facing, 1.0), (~facing, 0.35)):
                if np.any(mask):
                    ax.scatter(*contacts[mask].T, s=110, c=TOUCH_COLOUR, edgecolors="white", linewidths=1.2,
                               alpha=alpha, depthshade=False, zorder=5)
        if len(drawn):
            # The worst drawn first, so the best lie on top where arrows cross.
            for k in range(len(drawn) - 1, -1, -1):
                index = drawn[k]
                is_selected = selected is not None and index == selected
                colour = score_colours(score_norm(scores[index]))
                if is_selected:
                    ax.plot(*np.stack([tails[k], centres[k]]).T, color=SELECTED_COLOUR, linewidth=7.0,
                            solid_capstyle="round", zorder=6)
                    ax.scatter(*tails[k], s=60, c=SELECTED_COLOUR, marker="D", depthshade=False, zorder=6)
                ax.plot(*np.stack([tails[k], centres[k]]).T, color=colour, linewidth=2.6 if k < 3 else 1.8,
                        solid_capstyle="round", zorder=7)
                ax.text(*tails[k], f"{ranks[index]}", fontsize=7, color="black", zorder=9,
                        ha="center", va="bottom")
                if success is not None:
                    if success[index]:
                        ax.scatter(*centres[k], s=70, facecolors="none", edgecolors=SUCCESS_COLOUR, linewidths=2.0,
                                   depthshade=False, zorder=8)
                    else:
                        ax.scatter(*centres[k], s=60, c=FAILURE_COLOUR, marker="x", linewidths=2.2,
                                   depthshade=False, zorder=8)
                else:
                    ax.scatter(*centres[k], s=14, c=[colour], depthshade=False, zorder=8)
        ax.view_init(elev=elevation, azim=azimuth)
        _equal_limits(ax, extent)
        ax.set_title(view_name, fontsize=10)
        ax.tick_params(labelsize=6, pad=0)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.pane.set_facecolor((0.96, 0.96, 0.96, 1.0))
        for axis, label in zip((ax.xaxis, ax.yaxis, ax.zaxis), "xyz"):
            axis.set_label_text(f"{label} [m]", fontsize=7)

    std_axis = fig.add_subplot(grid[0, 2])
    fig.colorbar(ScalarMappable(norm=std_norm, cmap=STD_COLOURMAP), cax=std_axis,
                 label="estimate: posterior std of f (units of f)")

    if len(drawn):
        rank_axis = fig.add_subplot(grid[1, 0:2])
        positions = np.arange(1, len(drawn) + 1)
        colours = [score_colours(score_norm(scores[i])) for i in drawn]
        bars = rank_axis.bar(positions, scores[drawn], color=colours, edgecolor="black", linewidth=0.5)
        if selected is not None:
            k = int(np.flatnonzero(drawn == selected)[0])
            bars[k].set_edgecolor(SELECTED_COLOUR)
            bars[k].set_linewidth(3.0)
        if success is not None:
            top_of_bars = scores[drawn]
            mark_height = top_of_bars + 0.06 * max(float(np.abs(top_of_bars).max()), 1e-9)
            good = success[drawn]
            rank_axis.scatter(positions[good], mark_height[good], s=70, facecolors="none", edgecolors=SUCCESS_COLOUR,
                              linewidths=2.0)
            rank_axis.scatter(positions[~good], mark_height[~good], s=60, c=FAILURE_COLOUR, marker="x", linewidths=2.2)
            rank_axis.set_ylim(min(0.0, float(top_of_bars.min())), float(mark_height.max()) * 1.12)
        labels = [f"{ranks[i]}" if i != selected else f"{ranks[i]}\nselected" for i in drawn]
        rank_axis.set_xticks(positions, labels, fontsize=7)
        rank_axis.set_xlabel(f"hypotheses by {score_name} (rank; 1 = best)", fontsize=8)
        rank_axis.set_ylabel(score_name, fontsize=8)
        rank_axis.tick_params(axis="y", labelsize=7)
        score_axis = fig.add_subplot(grid[1, 2])
        fig.colorbar(ScalarMappable(norm=score_norm, cmap=SCORE_COLOURMAP), cax=score_axis,
                     label=f"hypotheses: {score_name}")
        score_axis.yaxis.label.set_fontsize(7)

    handles = [Line2D([], [], marker="o", linestyle="none", color=POINT_COLOUR, label="camera points (S1)")]
    if len(touches):
        handles.append(Line2D([], [], marker="s", markersize=4, color=TOUCH_COLOUR, linewidth=2.2,
                              label="planned touch (S2; square: start)"))
    if contact_normals is not None:
        handles.append(Line2D([], [], marker="o", markersize=9, linestyle="none", color=TOUCH_COLOUR,
                              markeredgecolor="white", label="contact felt"))
    if len(drawn):
        handles.append(Line2D([], [], color=score_colours(0.8), linewidth=2.6,
                              label=f"approach of the best {min(top, len(scores))} of {hypothesis_count} hypotheses (rank)"))
    if success is not None and len(drawn):
        handles.append(Line2D([], [], marker="o", markersize=8, linestyle="none", markerfacecolor="none",
                              markeredgecolor=SUCCESS_COLOUR, markeredgewidth=2.0, label="ground truth: success"))
        handles.append(Line2D([], [], marker="x", markersize=8, linestyle="none", color=FAILURE_COLOUR,
                              markeredgewidth=2.2, label="ground truth: failure"))
    if selected is not None:
        handles.append(Line2D([], [], color=SELECTED_COLOUR, linewidth=6.0, label="selected grasp (diamond: its approach side)"))
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(handles), 4),
               fontsize=8, frameon=False)

    atomic_save_figure(fig, path, dpi=dpi)
    return GraspFigure(path=path, size_px=(width, height), std_range=std_range, score_range=score_range,
                       drawn=drawn)


def planning_estimate(knowledge):
    """The estimate the hypotheses were planned on: the last one known by then (else the last)."""
    estimates = list(knowledge.estimates)
    if not estimates:
        raise ValueError("the run knew no estimate: nothing to draw")
    if knowledge.hypotheses_time is not None:
        known = [gpis for t, gpis in estimates if t <= knowledge.hypotheses_time + 1e-9]
        if known:
            return known[-1]
    return estimates[-1][1]


def selected_index(poses: np.ndarray, selected_pose, tolerance: float = 1e-6) -> int | None:
    """The index of `selected_pose` among `poses` (None when absent or not given)."""
    if selected_pose is None or not len(poses):
        return None
    error = np.abs(np.asarray(poses, float) - np.asarray(selected_pose, float)[None]).reshape(len(poses), -1).max(axis=1)
    best = int(np.argmin(error))
    return best if error[best] <= tolerance else None


def knowledge_figure(path, knowledge, *, success=None, top: int = DEFAULT_TOP, title: str = "",
                     **options) -> GraspFigure:
    """`grasp_figure` for what a run knew (`systems.layers.RunKnowledge` or any object with its
    fields): the estimate the hypotheses were planned on, the camera's points, the touches and
    contacts, the hypotheses by their score and the selected grasp. `success` as in
    `grasp_figure`, aligned with `knowledge.hypothesis_poses`."""
    poses = knowledge.hypothesis_poses if knowledge.hypothesis_poses is not None else np.zeros((0, 4, 4))
    scores = knowledge.hypothesis_scores if knowledge.hypothesis_scores is not None else np.zeros(0)
    return grasp_figure(path, planning_estimate(knowledge), points=knowledge.surface_points,
                        normals=knowledge.surface_normals, touch_lines=knowledge.touch_lines,
                        contacts=knowledge.contacts, poses=poses, scores=scores, success=success,
                        selected=selected_index(poses, knowledge.selected_pose), top=top, title=title,
                        score_name=knowledge.score_name or "score", **options)
