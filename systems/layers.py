"""What the robot knows, drawn in Meshcat under fixed paths, each shown from the simulated time
it became known.

Layers (each a folder of the Meshcat controls, so a user can toggle it):

* `/vhgrasp/camera_points`: S1's object points and their normals (1 cm lines);
* `/vhgrasp/touches`: S2's planned touch lines, the contact points the fingertip felt, and why
  each touch went where it did: the touch rule's score of every candidate contact it was chosen
  among (`touches/rule_score/k`, viridis: bright = high; the first touch's shown, the others
  toggled on in the controls);
* `/vhgrasp/estimate`: the GPIS 0-level surface coloured by its posterior standard deviation
  (viridis: dark = certain), one mesh per estimate (`estimate/0` the camera's alone,
  `estimate/1` with the touches), each visible while it is the current one;
* `/vhgrasp/hypotheses`: the filtered hypotheses as approach arrows ending at the grasp centre,
  coloured by S6's score (viridis, in bins), the best five larger;
* `/vhgrasp/selected`: the selected grasp's hand frame (x red, y green, approach blue) and its
  pre-grasp (of the last attempt);
* `/vhgrasp/attempts` (only where a grasp failed): each failed grasp's frame (grey) and the
  contacts its closed fingers felt (orange), from the time it failed.

S5's filter counts and S7's choice are in the legend.

`RunKnowledge` is what the pipeline's sequencer learned and when; `draw_knowledge` draws it into
a Meshcat and, given the replay's animation, keys each layer's visibility to its time, so the
replay tells the story in order. `legend_html` is the page's colour legend; `frame_the_work`
points the viewer's camera at the table, the object and the hand.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

ROOT = "/vhgrasp"
LAYERS = ("camera_points", "touches", "estimate", "hypotheses", "selected")
ATTEMPTS = "attempts"  # drawn only where a grasp failed
SCORE_BINS = 8
TOP_COUNT = 5
ARROW_LENGTH = 0.04  # [m] of a hypothesis' approach arrow
NORMAL_LENGTH = 0.01  # [m]
MAX_NORMALS = 400  # normals drawn (evenly subsampled): more only clutter the view
ESTIMATE_RESOLUTION = 40  # marching-cubes resolution of the drawn estimate


def layer_path(layer: str) -> str:
    if layer not in LAYERS + (ATTEMPTS,):
        raise ValueError(f"unknown layer {layer!r}; layers: {LAYERS + (ATTEMPTS,)}")
    return f"{ROOT}/{layer}"


@dataclass(frozen=True)
class RunKnowledge:
    """What a run knew, each with the simulated time [s] it became known (None: not yet).

    Immutable and shared, not copied, by the copies of the report that carries it: what was
    learned is only ever replaced (`learned`), never changed in place."""

    surface_points: np.ndarray | None = None  # (N, 3) S1's object points, world frame
    surface_normals: np.ndarray | None = None  # (N, 3)
    surface_time: float | None = None
    touch_lines: tuple = ()  # ((start (3,), end (3,)), ...) S2's planned touches
    touch_scores: tuple = ()  # ((candidates (C, 3), the rule's scores (C,)), ...) per planned touch
    touch_rule: str = ""  # S2's rule (`vhgrasp.perception.touch_rules`)
    touches_time: float | None = None
    contacts: np.ndarray | None = None  # (K, 3) felt contact points
    contacts_time: float | None = None
    estimates: tuple = ()  # ((time, Gpis), ...) in order
    hypothesis_poses: np.ndarray | None = None  # (H, 4, 4) S5's kept hypotheses
    hypothesis_scores: np.ndarray | None = None  # (H,) the values S7 ranks by
    score_name: str = ""
    hypotheses_time: float | None = None
    filter_summary: str = ""  # S5: how many hypotheses each rule removed (`FilterReport`)
    selected_pose: np.ndarray | None = None  # (4, 4)
    pregrasp_distance: float = 0.0
    selected_time: float | None = None
    failed_grasps: tuple = ()  # ((time it failed, X_WG (4, 4), felt contacts (K, 3)), ...)

    def __deepcopy__(self, memo) -> "RunKnowledge":
        return self

    def learned(self, **changes) -> "RunKnowledge":
        return dataclasses.replace(self, **changes)

    def with_estimate(self, t: float, gpis) -> "RunKnowledge":
        if self.estimates and self.estimates[-1][1] is gpis:
            return self
        return self.learned(estimates=self.estimates + ((float(t), gpis),))


def _columns(points) -> np.ndarray:
    return np.asfortranarray(np.asarray(points, float).reshape(-1, 3).T)


def _viridis(values: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["viridis"](np.clip(values, 0.0, 1.0))[:, :3]


def _normalised(values: np.ndarray) -> tuple[np.ndarray, float, float]:
    lo, hi = float(np.min(values)), float(np.max(values))
    return (values - lo) / (hi - lo) if hi > lo else np.zeros_like(values), lo, hi


def _estimate_surfaces(estimates) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """Per estimate: (time, the vertices and faces of its 0-level mesh at ESTIMATE_RESOLUTION,
    the posterior standard deviation at the vertices)."""
    surfaces = []
    for t, gpis in estimates:
        mesh = gpis.surface_mesh(ESTIMATE_RESOLUTION)
        vertices = np.asarray(mesh.vertices, float)
        surfaces.append((t, vertices, np.asarray(mesh.faces), np.sqrt(np.maximum(gpis.variance(vertices), 0.0))))
    return surfaces


def _std_range(stds: list[np.ndarray]) -> tuple[float, float]:
    """One colour scale for all estimates (so the touch's effect shows as a change of colour)."""
    # The 2nd to 98th percentile: a few vertices far from every observation, at nearly the prior's
    # std, would otherwise squeeze the rest of the surface into one colour.
    lo, hi = np.percentile(np.concatenate(stds), [2.0, 98.0])
    return float(lo), float(hi)


def estimate_colours(std: np.ndarray, std_range: tuple[float, float]) -> np.ndarray:
    """(N, 3) viridis colours of posterior standard deviations on std_range."""
    lo, hi = std_range
    return _viridis((std - lo) / (hi - lo) if hi > lo else np.zeros_like(std))


def draw_knowledge(meshcat, knowledge: RunKnowledge, animation=None) -> dict[str, float | None]:
    """Draws every known layer into `meshcat`; with the replay's `animation` (a MeshcatAnimation),
    each is hidden until its time. Returns the drawn paths and the times they appear."""
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform
    from pydrake.perception import BaseField, Fields, PointCloud

    shown: dict[str, float | None] = {}

    def show_from(path: str, t: float | None, until: float | None = None) -> None:
        shown[path] = t
        if animation is None:
            return
        animation.SetProperty(0, path, "visible", t is None or t <= 0.0)
        if t is not None and t > 0.0:
            animation.SetProperty(animation.frame(t), path, "visible", True)
        if until is not None:
            animation.SetProperty(animation.frame(until), path, "visible", False)

    if knowledge.surface_points is not None and len(knowledge.surface_points):
        path = layer_path("camera_points")
        points = np.asarray(knowledge.surface_points, float)
        cloud = PointCloud(len(points), Fields(BaseField.kXYZs))
        cloud.mutable_xyzs()[:] = points.T
        meshcat.SetObject(f"{path}/points", cloud, point_size=0.004, rgba=Rgba(1.0, 0.55, 0.0, 1.0))
        if knowledge.surface_normals is not None:
            every = max(1, len(points) // MAX_NORMALS)
            start = points[::every]
            end = start + NORMAL_LENGTH * np.asarray(knowledge.surface_normals, float)[::every]
            meshcat.SetLineSegments(f"{path}/normals", _columns(start), _columns(end), 1.0,
                                    Rgba(1.0, 0.75, 0.3, 1.0))
        show_from(path, knowledge.surface_time)

    if knowledge.touch_lines or (knowledge.contacts is not None and len(knowledge.contacts)):
        path = layer_path("touches")
        if knowledge.touch_lines:
            starts = np.array([line[0] for line in knowledge.touch_lines])
            ends = np.array([line[1] for line in knowledge.touch_lines])
            meshcat.SetLineSegments(f"{path}/planned", _columns(starts), _columns(ends), 2.0, Rgba(0.1, 0.6, 1.0, 1.0))
            show_from(f"{path}/planned", knowledge.touches_time)
        for k, (candidates, scores) in enumerate(knowledge.touch_scores):
            candidates, scores = np.asarray(candidates, float).reshape(-1, 3), np.asarray(scores, float)
            if not len(candidates):
                continue
            level, lo, hi = _normalised(scores)
            cloud = PointCloud(len(candidates), Fields(BaseField.kXYZs | BaseField.kRGBs))
            cloud.mutable_xyzs()[:] = candidates.T
            cloud.mutable_rgbs()[:] = np.round(255 * _viridis(level)).astype(np.uint8).T
            meshcat.SetObject(f"{path}/rule_score/{k}", cloud, point_size=0.006)
            if k == 0:
                show_from(f"{path}/rule_score/{k}", knowledge.touches_time, knowledge.contacts_time)
                shown["touch_score_range"] = (lo, hi)
            else:  # one field at a time: the later touches' are toggled on in the controls
                meshcat.SetProperty(f"{path}/rule_score/{k}", "visible", False)
                if animation is not None:
                    animation.SetProperty(0, f"{path}/rule_score/{k}", "visible", False)
        if knowledge.touch_scores:
            shown["touch_rule"] = knowledge.touch_rule
        if knowledge.contacts is not None:
            for k, contact in enumerate(np.asarray(knowledge.contacts, float).reshape(-1, 3)):
                meshcat.SetObject(f"{path}/contacts/{k}", Sphere(0.006), Rgba(0.0, 0.3, 1.0, 1.0))
                meshcat.SetTransform(f"{path}/contacts/{k}", RigidTransform(contact))
            show_from(f"{path}/contacts", knowledge.contacts_time)
        shown[path] = knowledge.touches_time

    if knowledge.estimates:
        path = layer_path("estimate")
        surfaces = _estimate_surfaces(knowledge.estimates)
        std_range = _std_range([std for _, _, _, std in surfaces])
        for k, (t, vertices, faces, std) in enumerate(surfaces):
            meshcat.SetTriangleColorMesh(f"{path}/{k}", _columns(vertices), np.asfortranarray(faces.astype(np.int32).T),
                                         _columns(estimate_colours(std, std_range)))
            until = surfaces[k + 1][0] if k + 1 < len(surfaces) else None
            show_from(f"{path}/{k}", t, until)
        shown[path] = knowledge.estimates[0][0]
        shown["std_range"] = std_range

    if knowledge.hypothesis_poses is not None and len(knowledge.hypothesis_poses):
        path = layer_path("hypotheses")
        poses = np.asarray(knowledge.hypothesis_poses, float)
        scores = np.asarray(knowledge.hypothesis_scores, float)
        level, lo, hi = _normalised(scores)
        tips = poses[:, :3, 3]
        tails = tips - ARROW_LENGTH * poses[:, :3, 2]
        bins = np.minimum((level * SCORE_BINS).astype(int), SCORE_BINS - 1)
        colours = _viridis((np.arange(SCORE_BINS) + 0.5) / SCORE_BINS)
        for b in range(SCORE_BINS):
            members = np.flatnonzero(bins == b)
            if len(members):
                meshcat.SetLineSegments(f"{path}/score_bin_{b}", _columns(tails[members]), _columns(tips[members]),
                                        1.0, Rgba(*colours[b], 1.0))
        for rank, index in enumerate(np.argsort(-scores, kind="stable")[:TOP_COUNT]):
            colour = _viridis(np.array([level[index]]))[0]
            meshcat.SetObject(f"{path}/top/{rank}", Sphere(0.005), Rgba(*colour, 1.0))
            meshcat.SetTransform(f"{path}/top/{rank}", RigidTransform(tips[index]))
            meshcat.SetLineSegments(f"{path}/top/{rank}_arrow", _columns(tails[index]), _columns(tips[index]), 3.0,
                                    Rgba(*colour, 1.0))
        show_from(path, knowledge.hypotheses_time)
        shown["score_range"] = (lo, hi)

    if knowledge.selected_pose is not None:
        path = layer_path("selected")
        X = np.asarray(knowledge.selected_pose, float)
        origin = X[:3, 3]
        for axis, colour in enumerate(((1.0, 0.1, 0.1), (0.1, 0.8, 0.1), (0.1, 0.3, 1.0))):
            meshcat.SetLineSegments(f"{path}/grasp_axis_{'xyz'[axis]}", _columns(origin),
                                    _columns(origin + 0.06 * X[:3, axis]), 4.0, Rgba(*colour, 1.0))
        pregrasp = origin - knowledge.pregrasp_distance * X[:3, 2]
        meshcat.SetObject(f"{path}/pregrasp", Sphere(0.008), Rgba(1.0, 0.2, 0.8, 1.0))
        meshcat.SetTransform(f"{path}/pregrasp", RigidTransform(pregrasp))
        meshcat.SetLineSegments(f"{path}/approach", _columns(pregrasp), _columns(origin), 2.0, Rgba(1.0, 0.2, 0.8, 1.0))
        show_from(path, knowledge.selected_time)
        shown["filter_summary"] = knowledge.filter_summary

    for k, (t, X_WG, felt) in enumerate(knowledge.failed_grasps):
        path = f"{layer_path(ATTEMPTS)}/{k}"
        X = np.asarray(X_WG, float)
        origin = X[:3, 3]
        for axis in range(3):
            meshcat.SetLineSegments(f"{path}/grasp_axis_{'xyz'[axis]}", _columns(origin),
                                    _columns(origin + 0.06 * X[:3, axis]), 3.0, Rgba(0.45, 0.45, 0.45, 1.0))
        for j, point in enumerate(np.asarray(felt, float).reshape(-1, 3)):
            meshcat.SetObject(f"{path}/felt/{j}", Sphere(0.005), Rgba(1.0, 0.5, 0.0, 1.0))
            meshcat.SetTransform(f"{path}/felt/{j}", RigidTransform(point))
        show_from(path, t)
    return shown


def frame_the_work(meshcat, knowledge: RunKnowledge) -> None:
    """The viewer's camera beyond the object and to its side, above the table, looking back at
    the object, the hand above it and the robot behind (the robot stands at -x, facing +x)."""
    if knowledge.surface_points is None or not len(knowledge.surface_points):
        return
    target = np.asarray(knowledge.surface_points, float).mean(axis=0) + [0.0, 0.0, 0.05]
    meshcat.SetCameraPose(target + np.array([0.3, -0.5, 0.28]), target)


def legend_html(shown: dict) -> str:
    """A fixed box in the page's corner: what each layer is and its colour scales."""
    rows = ["<b>vhgrasp layers</b> (toggle in Open Controls &gt; Scene &gt; vhgrasp)",
            "<span style='color:#ff8c00'>&#9679;</span> camera_points: what S1 saw",
            "<span style='color:#1a99ff'>&#9679;</span> touches: planned lines, felt contacts"]
    gradient = "display:inline-block;width:90px;height:10px;background:linear-gradient(to right,#440154,#21918c,#fde725)"
    if "touch_score_range" in shown:
        lo, hi = shown["touch_score_range"]
        rows.append(f"touches: rule '{shown.get('touch_rule', '')}', its score of each candidate contact {lo:.2f} "
                    f"<span style='{gradient}'></span> {hi:.2f} (first touch; the others: touches/rule_score)")
    if "std_range" in shown:
        lo, hi = shown["std_range"]
        rows.append(f"estimate: GPIS posterior std {lo:.2f} <span style='{gradient}'></span> {hi:.2f} (of f)")
    if "score_range" in shown:
        lo, hi = shown["score_range"]
        rows.append(f"hypotheses: score {lo:.2f} <span style='{gradient}'></span> {hi:.2f} (best five: dots)")
    if shown.get("filter_summary"):
        rows.append(f"S5 filter: {shown['filter_summary']}")
    rows.append("<span style='color:#ff33cc'>&#9679;</span> selected: grasp frame and pre-grasp")
    if any(path.startswith(f"{ROOT}/{ATTEMPTS}/") for path in shown):
        rows.append("<span style='color:#737373'>&#9679;</span> attempts: failed grasps, "
                    "<span style='color:#ff8000'>&#9679;</span> the contacts they felt")
    return ("<div id='vhgrasp-legend' style='position:fixed;left:8px;bottom:8px;z-index:10;padding:6px 8px;"
            "background:rgba(255,255,255,0.85);font:12px sans-serif;border-radius:4px'>"
            + "<br>".join(rows) + "</div>")


def with_legend(html: str, shown: dict) -> str:
    """The replay's HTML with the legend box added to its body."""
    marker = "</body>"
    legend = legend_html(shown)
    return html.replace(marker, legend + marker, 1) if marker in html else html + legend
