"""One training scene for the grasp scorer: S1..S5 in simulation, ground truth on the true mesh.

`generate_scene(spec, settings, station)` makes one scene; `SceneGenerator(settings, station)`
is the `scene_fn` of `vhgrasp.learning.dataset` (`vhgrasp generate`; a module-level dataclass, so
that it pickles for worker processes and Ray tasks and records its settings in the manifest).
The settings (`SceneConfig`) and the station (camera and depth noise, plant, table, robot,
friction) are the scenario's (`systems.scenario.Scenario`: `generation.scene` and `station`):

1. the station with the object in a random stable pose, yaw and scale (`object_seed`; or a
   random 3D rotation and scale, held in place, where the station's `object_orientation` is
   "any"), resting within +-3 cm (`xy_jitter`) of the station's `object_xy`, turned by a random yaw;
2. `observe`: the head camera's view (S1), `spec.touches` touches against the true mesh
   (S2), the GPIS (S3);
3. the GPIS is refitted from the float32-rounded observations that the record stores, so
   that `vhgrasp.learning.dataset.scene_gpis` rebuilds exactly the GPIS the hypotheses came from;
4. its 0-level mesh (`surface_mesh(48)`), both planners (S4);
5. the cheap S5 rules (approach from above, open hand clear of the table) without the arm's
   IK: the evaluation scores the hypotheses that pass S5, so training sees that distribution;
   reachability would cost 7-20 ms per hypothesis and does not change the grasp's geometry;
6. at most `max_samples_per_scene` of them (a random subset drawn with the scene's rng),
   labelled with the ground-truth P_G (`grasp_quality_labels`) on the TRUE mesh.

Randomness: everything is drawn from `np.random.default_rng(spec.seed)` in a fixed order,
so a spec always gives the same record.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np
import trimesh

from apps.reconstruct import observe
from systems.station import StationConfig
from vhgrasp.learning.dataset import (MAX_CONTACTS, DatasetError, SceneSpec, read_dataset, scene_gpis,
                                      scene_observed_points)
from vhgrasp.learning.generation_config import SceneConfig
from vhgrasp.grasping.decision import PlanningConfig, plan_grasps_on
from vhgrasp.perception.exploration import ExplorationConfig, touch_contacts
from vhgrasp.perception.gpis import Gpis, GpisDataWarning
from vhgrasp.grasping.ground_truth import grasp_quality_labels
from vhgrasp.robot.hand import ClosingConfig, KinematicHand, default_hand
from vhgrasp.grasping.sdf import MeshError, ObjectSdf
from vhgrasp.scene.objects import ObjectLibrary, RandomizationConfig, resting_pose
from vhgrasp.grasping.planners import SkeletonPlannerConfig, stack_poses

PLANNER_CODES = {"surface": 0, "skeleton": 1}


DEFAULT_SETTINGS = SceneConfig()


# The station's settings that each scene sets (`scene_station_config`); a scenario's values of
# them do not reach the scenes.
SCENE_STATION_FIELDS = ("object_name", "objects_dir", "object_seed", "object_yaw", "meshcat")


def scene_station_config(spec: SceneSpec, rng: np.random.Generator, settings: SceneConfig = DEFAULT_SETTINGS,
                         station: StationConfig | None = None) -> StationConfig:
    """The station of one scene: `station` (the scenario's; None: the default one) with the
    object's variant, its table spot (within `settings.xy_jitter` of the station's
    `object_xy`) and its yaw put in."""
    base = StationConfig() if station is None else station
    offset = rng.uniform(-settings.xy_jitter, settings.xy_jitter, size=2)
    yaw = float(rng.uniform(0.0, 2 * np.pi))
    return dataclasses.replace(
        base, object_name=spec.object_name, objects_dir=spec.objects_dir, object_seed=int(spec.object_seed),
        object_xy=(float(base.object_xy[0] + offset[0]), float(base.object_xy[1] + offset[1])),
        object_yaw=yaw, meshcat=False)


def station_settings(station: StationConfig) -> dict:
    """What a dataset's manifest records of the station its scenes were observed in (within its
    `scene_settings`): `depth_noise`, the camera's noise settings, always; `station`, the YAML
    of the settings that differ from `StationConfig()`'s (`vhgrasp.config.dump_config`), those
    that each scene sets left out, only where any does (a run of the default station records
    what a scene function without a station records)."""
    from vhgrasp.config import dump_config

    settings = {"depth_noise": dataclasses.asdict(station.camera.depth_noise)}
    default = StationConfig()
    shared = dataclasses.replace(station, **{name: getattr(default, name) for name in SCENE_STATION_FIELDS})
    if shared != default:
        settings["station"] = dump_config(shared, defaults=default)
    return settings


def settled_object_pose(truth_W: trimesh.Trimesh, mesh_O: trimesh.Trimesh, name: str) -> np.ndarray:
    """X_WO of the settled object: the rigid fit of the library mesh (in O) to the world mesh."""
    if len(mesh_O.vertices) != len(truth_W.vertices):
        raise MeshError(f"{name}: the settled mesh has {len(truth_W.vertices)} vertices, the "
                        f"library's {len(mesh_O.vertices)}; cannot recover the object pose")
    X_WO, _, _ = trimesh.registration.procrustes(mesh_O.vertices, truth_W.vertices, reflection=False,
                                                 scale=False, return_cost=True)
    return X_WO


def ground_truth_labels(X_WG: np.ndarray, X_WO: np.ndarray, spec: SceneSpec,
                        rng: np.random.Generator, closing: ClosingConfig = ClosingConfig(),
                        orientation: str = "stable") -> np.ndarray:
    """P_G of the poses on the true mesh, computed in the object's resting frame O.

    The distance field is built for the variant's mesh in O (`ObjectLibrary.load(name,
    object_seed)`), which is the same for every scene of that variant, so it is built once
    per variant (2-10 s for a real mesh) rather than once per scene. The object rests on
    the table, so O's z = 0 is the table top (table_z = 0 holds in O too, to the fraction of
    a millimetre the object sinks or tilts while settling), and the pose perturbations of
    P_G are isotropic, so the labels mean the same in O as in W. `closing`: how the
    kinematic hand closes (`SceneConfig.closing`); `orientation`, how the station turns its
    variants (`StationConfig.object_orientation`).
    """
    if len(X_WG) == 0:
        return np.zeros(0)
    X_OG = np.linalg.inv(X_WO) @ np.asarray(X_WG, float)
    return grasp_quality_labels(X_OG, _variant_sdf(spec, orientation), rng, hand=_hand(closing))


def _hand(closing: ClosingConfig) -> KinematicHand:
    """The kinematic hand that closes with `closing` (the shared default one for the default)."""
    if closing == ClosingConfig():
        return default_hand()
    if _closing_hand.get("closing") != closing:
        _closing_hand.update(closing=closing, hand=KinematicHand(closing))
    return _closing_hand["hand"]


_closing_hand: dict = {}  # the last non-default hand of this process


# The last variant only (its GraspObject and, once needed, its distance field): ObjectSdf's
# own cache keeps 64 grids, which for real meshes grew a worker past 7 GB (OOM-killed during
# the first v1 run). Plans put a variant's scenes next to each other, so one entry is all the
# reuse there is.
_last_variant: dict = {}


def _variant(spec: SceneSpec, orientation: str = "stable") -> dict:
    """`orientation`: how the station turns its variants (`StationConfig.object_orientation`)."""
    key = (spec.objects_dir, spec.object_name, int(spec.object_seed), orientation)
    if key not in _last_variant:
        _last_variant.clear()
        library = ObjectLibrary(spec.objects_dir, randomization=RandomizationConfig(orientation=orientation))
        _last_variant[key] = {"object": library.load(spec.object_name, seed=int(spec.object_seed))}
    return _last_variant[key]


def _variant_object(spec: SceneSpec, orientation: str = "stable"):
    """The scene's object variant in its resting frame O (`ObjectLibrary.load(name, object_seed)`)."""
    return _variant(spec, orientation)["object"]


def _variant_sdf(spec: SceneSpec, orientation: str = "stable") -> ObjectSdf:
    variant = _variant(spec, orientation)
    if "sdf" not in variant:
        variant["sdf"] = ObjectSdf.from_mesh(variant["object"].mesh, cache=False)
    return variant["sdf"]


def generate_scene(spec: SceneSpec, settings: SceneConfig = DEFAULT_SETTINGS,
                   station: StationConfig | None = None) -> dict:
    """The record of one scene (the per-scene and per-sample arrays of the dataset contract) in
    `station` (the scenario's; None: the default one) with the scene's object put in.

    Raises whatever a stage raises (PerceptionError: the object is not seen; GpisError;
    PlannerInputError; MeshError); the dataset runner logs that scene as skipped.
    """
    rng = np.random.default_rng(spec.seed)
    config = scene_station_config(spec, rng, settings, station)
    observation = observe(config, spec.touches, seed=int(rng.integers(2**31 - 1)), gpis_config=settings.gpis)

    gpis = observation.gpis
    surface = gpis.surface_points.astype(np.float32)
    normals = gpis.surface_normals.astype(np.float32)
    contacts = gpis.contact_points.astype(np.float32)[:MAX_CONTACTS]
    # The GPIS the record rebuilds: fitted on exactly the stored (float32) numbers.
    gpis = Gpis.fit(surface.astype(float), normals.astype(float), contacts=contacts.astype(float),
                    config=settings.gpis)
    observed = np.vstack([surface, contacts]).astype(float)
    object_centre = (observed.min(axis=0) + observed.max(axis=0)) / 2

    X_WO = settled_object_pose(observation.truth, _variant_object(spec, config.object_orientation).mesh,
                               spec.object_name)
    samples = plan_and_label(gpis, X_WO, spec, rng, settings, orientation=config.object_orientation)
    return {
        "object": spec.object_name,
        "seed": int(spec.seed),
        "touches": int(spec.touches),
        "surface_points": surface,
        "surface_normals": normals,
        "contact_points": contacts,
        "camera_position": np.asarray(observation.camera_position, np.float32),
        "object_centre": object_centre.astype(np.float32),
        **samples,
    }


@dataclass(frozen=True)
class SceneGenerator:
    """The `scene_fn` of `vhgrasp generate`: `generate_scene` with `scene_settings` in `station`
    (the scenario's), which the dataset manifest records (`station_settings`; a resumed run
    must use the same ones)."""

    scene_settings: SceneConfig = DEFAULT_SETTINGS
    station: StationConfig = field(default_factory=StationConfig)

    def __call__(self, spec: SceneSpec) -> dict:
        return generate_scene(spec, self.scene_settings, self.station)

    def settings(self) -> dict:
        return dict(self.scene_settings.to_dict(), **station_settings(self.station))


def plan_and_label(gpis: Gpis, X_WO: np.ndarray, spec: SceneSpec, rng: np.random.Generator,
                   settings: SceneConfig = DEFAULT_SETTINGS, orientation: str = "stable") -> dict:
    """S4, the cheap S5 rules, the per-scene subset and the ground truth: the sample arrays
    (`orientation`: `StationConfig.object_orientation`, how the labels' variant is turned)."""
    planning = PlanningConfig(surface=settings.surface_planner, skeleton=SkeletonPlannerConfig(),
                              filter=settings.filter, baseline=None, mesh_resolution=settings.mesh_resolution,
                              seed=int(rng.integers(2**31 - 1)))
    kept = plan_grasps_on(gpis, planning).hypotheses
    if len(kept) > settings.max_samples_per_scene:
        chosen = np.sort(rng.choice(len(kept), settings.max_samples_per_scene, replace=False))
        kept = [kept[i] for i in chosen]
    poses = stack_poses(kept) if kept else np.zeros((0, 4, 4))
    labels = ground_truth_labels(poses, X_WO, spec, rng, settings.closing, orientation)
    return {
        "pose": poses.astype(np.float32),
        "label": np.asarray(labels, np.float32),
        "planner": np.array([PLANNER_CODES.get(h.planner, 255) for h in kept], np.uint8),
        "baseline": np.full(len(kept), np.nan, np.float32),
    }


# One source dataset per worker process (a worker replans many scenes of the same source).
_sources: dict = {}


def _source_tables(directory: str):
    if directory not in _sources:
        _sources.clear()
        _sources[directory] = read_dataset(directory)
    return _sources[directory]


@dataclass(frozen=True)
class ReplanScene:
    """A scene function that re-runs S4, S5 and the ground truth on a stored scene's observations.

    After a change to the hand, the planners or the labels, the expensive part of a scene
    (the station settling the object, the camera, the touches: S1..S3) need not be
    simulated again: the source dataset stores the observations the GPIS is fitted on
    (`vhgrasp.learning.dataset.scene_gpis` rebuilds it exactly). The object pose for the labels is the
    scene's nominal resting pose (`scene_station_config`'s spot and yaw, `resting_pose`), not
    the settled one the simulation reached; the two differ by the fraction of a millimetre
    the object sinks or tilts while settling. `vhgrasp generate --replan-from DIR`.

    With `retouch`, S2 is redone as well, after a change to where touches go: the stored
    camera points make the camera-only GPIS, `plan_touches` chooses the scene's touches on
    it and each contact is where the touch meets the true mesh at the nominal pose, as
    `apps.reconstruct.observe` does (`--replan-from DIR --retouch`).

    With `relabel`, only the ground truth is redone, after a change to the labels alone: the
    stored observations, hypotheses and planners are kept, each stored pose gets its P_G
    again on the true mesh (`--replan-from DIR --relabel`; a tenth of a replan's time).

    `station` is the scenario's: the nominal pose's spot, and what the manifest records of the
    station; it must be the one the source was observed in (`check_source`).
    """

    source: str
    scene_settings: SceneConfig = DEFAULT_SETTINGS
    retouch: bool = False
    relabel: bool = False
    station: StationConfig = field(default_factory=StationConfig)

    def __post_init__(self) -> None:
        if self.retouch and self.relabel:
            raise DatasetError("--relabel keeps the stored touches and hypotheses; --retouch redoes them: "
                               "choose one")

    def check_source(self, manifest: dict) -> None:
        """DatasetError unless the source's scenes were observed in this station (its manifest's
        `depth_noise`, where it records one, and `station` are `station_settings`'): the
        replanned dataset records this station's settings as its own."""
        import json

        recorded = manifest.get("scene_settings") or {}
        mine = json.loads(json.dumps(station_settings(self.station)))
        differing = [key for key in ("depth_noise", "station")
                     if (key in recorded or key == "station") and recorded.get(key) != mine.get(key)]
        if differing:
            raise DatasetError(f"--replan-from {self.source}: its scenes were observed in another station (its "
                               f"recorded {' and '.join(differing)} settings are not the scenario's); give the "
                               "scenario they were generated with (--scenario FILE)")

    def __call__(self, spec: SceneSpec) -> dict:
        tables = _source_tables(self.source)
        rows = np.flatnonzero(tables.scene_index == spec.index)
        if len(rows) != 1:
            raise DatasetError(f"{self.source}: scene {spec.index} is not in the source dataset")
        row = int(rows[0])
        rng = np.random.default_rng(spec.seed)
        config = scene_station_config(spec, rng, self.scene_settings, self.station)
        rng.integers(2**31 - 1)  # generate_scene's observation seed: the later draws stay the same
        orientation = config.object_orientation
        X_WO = resting_pose(_variant_object(spec, orientation), xy=config.object_xy, yaw=config.object_yaw,
                            clearance=0.0).GetAsMatrix4()
        surface, normals, contacts = scene_observed_points(tables, row)
        if self.relabel:
            stored = np.flatnonzero(tables.sample_scene == row)
            samples = {"pose": tables.sample_pose[stored], "planner": tables.sample_planner[stored],
                       "baseline": tables.sample_baseline[stored],
                       "label": np.asarray(ground_truth_labels(tables.sample_pose[stored].astype(float), X_WO,
                                                               spec, rng, self.scene_settings.closing, orientation),
                                           np.float32)}
        else:
            if self.retouch:
                truth_W = _variant_object(spec, orientation).mesh.copy().apply_transform(X_WO)
                contacts = _touch_contacts(surface, normals, tables.camera_position[row], spec.touches, truth_W,
                                           self.scene_settings).astype(np.float32)[:MAX_CONTACTS]
                # Fitted on exactly the stored (float32) numbers, as generate_scene does.
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", GpisDataWarning)
                    gpis = Gpis.fit(surface, normals, contacts=contacts.astype(float),
                                    config=self.scene_settings.gpis)
            else:
                gpis = scene_gpis(tables, row)
            samples = plan_and_label(gpis, X_WO, spec, rng, self.scene_settings, orientation)
        record = {
            "object": spec.object_name, "seed": int(spec.seed), "touches": int(spec.touches),
            "surface_points": surface.astype(np.float32), "surface_normals": normals.astype(np.float32),
            "contact_points": contacts.astype(np.float32),
            "camera_position": tables.camera_position[row], "object_centre": tables.object_centre[row],
        }
        return {**record, **samples}

    def settings(self) -> dict:
        settings = dict(self.scene_settings.to_dict(), **station_settings(self.station),
                        replanned_from=str(self.source), object_pose="nominal resting pose (apps.scenes.ReplanScene)")
        if self.retouch:
            settings["touches_redone"] = repr(ExplorationConfig())
        if self.relabel:
            settings["labels_only"] = "observations and hypotheses as in the source, labels redone"
        return settings


def _touch_contacts(surface, normals, camera_position, touches: int, truth_W, settings: SceneConfig) -> np.ndarray:
    """S2 on the camera-only GPIS of the stored points: the (K, 3) contacts of `touches` touches
    against the true surface `truth_W` (K < touches where a touch meets nothing)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GpisDataWarning)  # NaN normals were dropped at generation too
        gpis = Gpis.fit(surface, normals, config=settings.gpis)
    return touch_contacts(gpis, camera_position, touches, truth_W, ExplorationConfig())[1]

