"""`vhgrasp reconstruct`: the shape estimate of S1..S3 from the station's camera and touches.

The object rests on the table; the head camera's world-frame point cloud goes
through S1 (segmentation, normals, ~100 points); the GPIS is fitted; S2 picks
N touches on the unseen side and each contact is where the middle fingertip,
moving along the touch direction, meets the true mesh (until the closed-loop
controller touches in contact simulation); the GPIS takes the contacts; the
0-level surface is compared with the truth.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from pydrake.systems.analysis import Simulator

from systems.perception import perception_config_for
from systems.station import Station, StationConfig, build_station
from vhgrasp.perception.exploration import ExplorationConfig, felt_contacts, touch_outcomes
from vhgrasp.geometry import chamfer_distance
from vhgrasp.perception.gpis import Gpis, GpisConfig
from vhgrasp.perception.surface import ObservedSurface, observe_surface


def settle(station: Station, duration: float = 0.5):
    """A context after the object has come to rest with the arm at home and the hand open."""
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("arm.position_command").FixValue(context, np.asarray(station.config.robot.arm_home))
    station.diagram.GetInputPort("hand.motor_command").FixValue(context, np.zeros(2))
    Simulator(station.diagram, context).AdvanceTo(duration)
    return context


def camera_view(station: Station, context) -> tuple[np.ndarray, np.ndarray]:
    """The head camera's point cloud (3, N) in the world frame (NaN: no return) and its position."""
    cloud = station.diagram.GetOutputPort("camera.point_cloud").Eval(context).xyzs()
    camera_position = station.diagram.GetOutputPort("camera.pose").Eval(context).translation()
    return np.array(cloud), np.array(camera_position)


@dataclass
class Observation:
    """What S1..S3 make of one object on the table: the model the planners and the scorer use."""

    config: StationConfig
    truth: trimesh.Trimesh  # the true surface, world frame (for ground truth only)
    camera_position: np.ndarray
    surface: ObservedSurface  # S1
    touches: list  # S2: the TouchCandidates tried
    contacts: np.ndarray  # (K, 3) contacts of the touches that met the object
    gpis: Gpis  # S3 with all contacts
    gpis_camera_only: Gpis
    timings: dict = field(default_factory=dict)
    # felt[i]: the (3,) contact of touches[i], or None for a miss; gpis_after[k]: S3 after the
    # first k touches (gpis_after[0] the camera's, gpis_after[-1] `gpis`).
    felt: tuple = ()
    gpis_after: tuple = ()
    touches_asked: int = 0  # S2 was asked for this many (`touches` may hold fewer)

    def after_touches(self, k: int) -> Observation:
        """The observation of the same view with only the first `k` touches of this one's sequence:
        what `observe(config, k, seed)` gives, since S2's plan is greedy (the first k of n
        touches are the k-touch plan) and each contact refits the GPIS of those before it."""
        if not 0 <= k <= self.touches_asked:
            raise ValueError(f"touch count {k} outside 0..{self.touches_asked}, the touches of this observation")
        felt = self.felt[:k]  # all of them where S2 ran out of candidates before k
        return dataclasses.replace(self, touches=self.touches[:k], felt=felt, gpis_after=self.gpis_after[:k + 1],
                                   touches_asked=k,
                                   contacts=felt_contacts(felt),
                                   gpis=self.gpis_after[len(felt)])


def observe(config: StationConfig, touches: int, seed: int = 0, gpis_config: GpisConfig | None = None,
            exploration: ExplorationConfig | None = None, settle_time: float = 0.5,
            touch_targets=None) -> Observation:
    """S1..S3 for the station's object: camera view, `touches` touches, GPIS.

    Each touch's contact is where the middle fingertip, moving from the touch's start along
    its direction, meets the true mesh (the closed-loop touch is `systems.control.TouchTask`).
    `touch_targets(gpis)`: the points S2's rule "grasp_contacts" aims at on the camera's
    estimate (`vhgrasp.grasping.decision.touch_targets`); asked only with that rule.
    """
    if touches < 0:
        raise ValueError(f"touches must be >= 0, got {touches}")
    timings = {}
    start = time.perf_counter()
    station = build_station(config)
    context = settle(station, settle_time)
    cloud, camera_position = camera_view(station, context)
    truth = station.object_mesh_in_world(context)
    timings["station + render"] = time.perf_counter() - start

    start = time.perf_counter()
    params = dataclasses.replace(perception_config_for(config), seed=seed)
    surface = observe_surface(cloud, camera_position, params)
    timings["S1 perception"] = time.perf_counter() - start

    start = time.perf_counter()
    gpis_config = gpis_config or GpisConfig()
    camera_only = Gpis.from_observed_surface(surface, config=gpis_config)
    timings["S3 fit (camera)"] = time.perf_counter() - start

    start = time.perf_counter()
    exploration = exploration or ExplorationConfig()
    targets = (touch_targets(camera_only) if touches and touch_targets is not None
               and exploration.rule == "grasp_contacts" else None)
    planned, felt = touch_outcomes(camera_only, camera_position, touches, truth, exploration, targets=targets)
    gpis_after = [camera_only]
    for contact in felt:
        gpis_after.append(gpis_after[-1] if contact is None else gpis_after[-1].add_contacts(contact[None, :]))
    timings["S2 touches + refit"] = time.perf_counter() - start
    return Observation(config=config, truth=truth, camera_position=camera_position, surface=surface,
                       touches=planned, contacts=felt_contacts(felt),
                       gpis=gpis_after[-1], gpis_camera_only=camera_only, timings=timings, felt=tuple(felt),
                       gpis_after=tuple(gpis_after), touches_asked=int(touches))


@dataclass
class Reconstruction:
    surface: ObservedSurface
    gpis: Gpis
    contacts: np.ndarray  # (K, 3) touch contacts in the world
    truth: trimesh.Trimesh  # world frame
    estimate: trimesh.Trimesh  # world frame
    chamfer: float  # symmetric Chamfer distance estimate <-> truth (m)
    chamfer_without_touches: float
    timings: dict = field(default_factory=dict)
    touch_lines: tuple = ()  # ((start (3,), end (3,)), ...) S2's planned touches, to their full travel
    object_name: str = ""

    def summary(self) -> str:
        t = ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in self.timings.items())
        return (f"S1: {len(self.surface)} surface points; touches: {len(self.contacts)}\n"
                f"Chamfer distance to the true surface: {self.chamfer * 1000:.2f} mm "
                f"(camera only: {self.chamfer_without_touches * 1000:.2f} mm)\n"
                f"stage times: {t}")


def reconstruct(config: StationConfig, touches: int, seed: int = 0, gpis_config: GpisConfig | None = None,
                mesh_resolution: int = 64) -> Reconstruction:
    exploration = ExplorationConfig()
    observation = observe(config, touches, seed, gpis_config, exploration)
    start = time.perf_counter()
    camera_only = observation.gpis_camera_only.surface_mesh(mesh_resolution)
    estimate = observation.gpis.surface_mesh(mesh_resolution) if len(observation.contacts) else camera_only
    timings = dict(observation.timings, **{"marching cubes": time.perf_counter() - start})
    return Reconstruction(surface=observation.surface, gpis=observation.gpis, contacts=observation.contacts,
                          truth=observation.truth, estimate=estimate,
                          chamfer=chamfer_distance(estimate, observation.truth),
                          chamfer_without_touches=chamfer_distance(camera_only, observation.truth), timings=timings,
                          touch_lines=tuple((tc.start, tc.start + exploration.max_travel * np.asarray(tc.direction))
                                            for tc in observation.touches),
                          object_name=config.object_name or "")


def write_reconstruction(result: Reconstruction, out_dir: str | Path) -> dict[str, Path]:
    """DIR/estimate.ply, DIR/truth.ply (world frame), DIR/reconstruction.png (the estimate beside the
    truth) and DIR/figure.png (the estimate coloured by its posterior std, the camera's points and
    the touches: `vhgrasp.evaluation.figures.grasp_figure`, without hypotheses)."""
    from vhgrasp.evaluation.figures import grasp_figure

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"estimate": out / "estimate.ply", "truth": out / "truth.ply", "comparison": out / "reconstruction.png",
             "figure": out / "figure.png"}
    result.estimate.export(paths["estimate"])
    result.truth.export(paths["truth"])

    fig = plt.figure(figsize=(10, 5))
    for i, (title, mesh) in enumerate((("truth", result.truth), ("GPIS estimate", result.estimate))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.plot_trisurf(*mesh.vertices.T, triangles=mesh.faces, color="tab:orange" if i else "tab:grey",
                        alpha=0.5, linewidth=0)
        ax.scatter(*result.surface.points.T, s=4, c="tab:blue", label="camera (S1)")
        if len(result.contacts):
            ax.scatter(*result.contacts.T, s=40, c="tab:red", marker="o", label="touches")
        lo, hi = result.truth.bounds
        centre, half = (lo + hi) / 2, (hi - lo).max() * 0.7
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - half, c + half)
        ax.set_title(title if i == 0 else f"{title}: Chamfer {result.chamfer * 1000:.1f} mm")
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(paths["comparison"], dpi=110)
    plt.close(fig)

    touches = len(result.touch_lines)
    grasp_figure(paths["figure"], result.gpis, points=result.surface.points, normals=result.surface.normals,
                 touch_lines=result.touch_lines, contacts=result.contacts, camera_position=result.surface.camera_position,
                 title=f"{result.object_name or 'object'}: the estimate after {touches} touch{'es' if touches != 1 else ''} "
                       f"({len(result.contacts)} felt); Chamfer {result.chamfer * 1000:.1f} mm to the truth "
                       f"(camera only {result.chamfer_without_touches * 1000:.1f} mm)")
    return paths
