"""The scorer's training data: dataset folders read as scene tables, object-disjoint splits, features.

Data: dataset folders in the format of ``vhgrasp.learning.dataset`` (``manifest.json`` and
``shard_*.npz``; each shard holds whole scenes: the observed surface points and
normals, the touch contacts, the object centre, and per sample a grasp pose
X_WG with its ground-truth P_G). The shards are read directly (`read_scenes`), one by
one, so a dataset that is still being generated can be trained on (`vhgrasp.learning.train`
scans the folders again at the start of every epoch).

Features are built on the fly (`SceneFeatures`): the GPIS of a scene is refitted exactly
as the contract says (``Gpis.fit`` with the manifest's ``gpis_config``), and one
:class:`~vhgrasp.learning.features.FeatureExtractor` per scene (`features.scene_extractor`, the same way
in training and evaluation) is kept in a small LRU cache and serves all the scene's samples
of a group of batches. `FeatureWorkers` builds them in worker processes while the network
trains on the preceding ones, and hands the batches back in the order asked for.

Split: object-disjoint. Either two folders (training and validation; an object present
in both is refused, `check_object_disjoint`) or one folder split by ``scene_object``
with ``ObjectLibrary.split`` semantics (`split_by_object`: the "same physical object"
pairs stay together).
"""

from __future__ import annotations

import dataclasses
import os
import queue
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vhgrasp.learning.dataset import read_manifest, read_shard, shard_files
from vhgrasp.learning.features import FeatureConfig, FeatureExtractor, scene_extractor
from vhgrasp.perception.gpis import Gpis, GpisConfig
from vhgrasp.grasping.success import SUCCESS_THRESHOLD
from vhgrasp.learning.train_config import TrainConfig, joined_folder_names
from vhgrasp.workers import end_processes, exit_with_parent, ignore_interrupts, interrupts_blocked_for_children

SHARD_PATTERN = "shard_*.npz"

SCENE_KEYS = ("scene_object", "scene_seed", "scene_touches", "surface_points", "surface_normals",
              "surface_count", "contact_points", "contact_count", "camera_position", "object_centre")
SAMPLE_KEYS = ("sample_scene", "sample_pose", "sample_label", "sample_planner")


class TrainingDataError(ValueError):
    """A dataset folder that cannot be trained on; the message says what is wrong."""


@dataclass
class SceneTable:
    """The scenes and samples of one dataset folder (all complete shards, scenes numbered globally).

    Attributes:
        root: the folder (the first one where folders are joined, `concatenate_tables`).
        manifest: its manifest.json.
        shards: the shard file names read, in order.
        scene_object, scene_seed, scene_touches: (S,) per scene.
        surface_points, surface_normals: per scene (P_s, 3) arrays (padding removed).
        contact_points: per scene (K_s, 3).
        object_centre: (S, 3).
        sample_scene: (N,) scene index of each sample.
        sample_pose: (N, 4, 4) X_WG.
        sample_label: (N,) ground-truth P_G.
        sample_planner: (N,) 0 surface, 1 skeleton.
    """

    root: Path
    manifest: dict
    shards: list[str]
    scene_object: np.ndarray
    scene_seed: np.ndarray
    scene_touches: np.ndarray
    surface_points: list[np.ndarray]
    surface_normals: list[np.ndarray]
    contact_points: list[np.ndarray]
    object_centre: np.ndarray
    sample_scene: np.ndarray
    sample_pose: np.ndarray
    sample_label: np.ndarray
    sample_planner: np.ndarray
    folders: list[Path] | None = None  # the joined folders (None: `root` alone)

    @property
    def num_scenes(self) -> int:
        return len(self.scene_object)

    @property
    def num_samples(self) -> int:
        return len(self.sample_label)

    def objects(self) -> list[str]:
        return sorted(set(self.scene_object.tolist()))

    def gpis_config(self) -> GpisConfig:
        return GpisConfig(**self.manifest.get("gpis_config", {}))

    def subset(self, scene_mask: np.ndarray) -> "SceneTable":
        """The scenes where `scene_mask` is True with their samples, renumbered."""
        scene_mask = np.asarray(scene_mask, bool)
        new_index = np.cumsum(scene_mask) - 1
        keep = scene_mask[self.sample_scene]
        pick = lambda items: [items[i] for i in np.flatnonzero(scene_mask)]  # noqa: E731
        return dataclasses.replace(
            self, scene_object=self.scene_object[scene_mask], scene_seed=self.scene_seed[scene_mask],
            scene_touches=self.scene_touches[scene_mask], surface_points=pick(self.surface_points),
            surface_normals=pick(self.surface_normals), contact_points=pick(self.contact_points),
            object_centre=self.object_centre[scene_mask], sample_scene=new_index[self.sample_scene[keep]],
            sample_pose=self.sample_pose[keep], sample_label=self.sample_label[keep],
            sample_planner=self.sample_planner[keep])

    def scene_gpis(self, scene: int) -> Gpis:
        """The scene's GPIS, refitted as the dataset contract prescribes."""
        return Gpis.fit(self.surface_points[scene], self.surface_normals[scene],
                        contacts=self.contact_points[scene], config=self.gpis_config())

    def observed_points(self, scene: int) -> np.ndarray:
        return np.vstack([self.surface_points[scene], self.contact_points[scene]])

    def describe(self) -> dict:
        labels = self.sample_label
        folder = ",".join(map(str, self.folders)) if self.folders else str(self.root)
        return {"folder": folder, "shards": len(self.shards), "scenes": self.num_scenes,
                "samples": self.num_samples, "objects": self.objects(),
                "touches": sorted(set(int(t) for t in self.scene_touches)),
                "mean_label": float(labels.mean()) if labels.size else None,
                "success_share": float((labels >= SUCCESS_THRESHOLD).mean()) if labels.size else None}


def dataset_folders(data: str | os.PathLike | list) -> list[Path]:
    """The folders of `--data`: one path, several joined by commas, or a list of paths."""
    if isinstance(data, (list, tuple)):
        folders = [Path(item) for item in data]
    else:
        folders = [Path(name) for name in joined_folder_names(data)]
    if not folders:
        raise TrainingDataError(f"--data {data!r} names no dataset folder; give a folder of `vhgrasp generate`")
    return folders


def shard_paths(data: str | os.PathLike | list) -> list[Path]:
    """The shard files of one dataset folder or of several (`dataset_folders`), in order
    (`dataset.shard_files`: an entry of a shard's name that is not a file is refused)."""
    return [p for root in dataset_folders(data) for p in shard_files(root)]


def read_scenes(data: str | os.PathLike | list) -> SceneTable:
    """All complete shards of one dataset folder, or of several (a list, or paths joined by
    commas: e.g. the train split and the training shapes), as one :class:`SceneTable`.

    Folders are joined only when their scenes were made alike: the same GPIS settings
    (the features refit every scene with them) and the same touch range.

    Raises:
        TrainingDataError: no folder, no manifest, no shards, a shard without the contract's
            arrays, or folders made with other GPIS settings.
    """
    folders = dataset_folders(data)
    if len(folders) == 1:
        return _read_folder(folders[0])
    return concatenate_tables([_read_folder(folder) for folder in folders])


def concatenate_tables(tables: list[SceneTable]) -> SceneTable:
    """One table of the scenes of `tables`, in order (samples renumbered to the joined scenes).

    Its manifest is the first table's, with `joined_folders` listing every folder's manifest
    (without the object lists)."""
    first = tables[0]
    for table in tables[1:]:
        for key in ("gpis_config", "touches"):
            if table.manifest.get(key) != first.manifest.get(key):
                raise TrainingDataError(f"{table.root} was made with {key} {table.manifest.get(key)}, {first.root} "
                                        f"with {first.manifest.get(key)}; train on folders made alike")
    offsets = np.cumsum([0] + [t.num_scenes for t in tables[:-1]])
    manifest = dict(first.manifest, joined_folders=[
        dict({k: v for k, v in t.manifest.items() if k != "objects"}, folder=str(t.root)) for t in tables])
    return SceneTable(
        root=first.root, manifest=manifest, shards=[f"{t.root}/{name}" for t in tables for name in t.shards],
        scene_object=np.concatenate([t.scene_object for t in tables]),
        scene_seed=np.concatenate([t.scene_seed for t in tables]),
        scene_touches=np.concatenate([t.scene_touches for t in tables]),
        surface_points=[p for t in tables for p in t.surface_points],
        surface_normals=[n for t in tables for n in t.surface_normals],
        contact_points=[c for t in tables for c in t.contact_points],
        object_centre=np.concatenate([t.object_centre for t in tables]),
        sample_scene=np.concatenate([t.sample_scene + offset for t, offset in zip(tables, offsets)]),
        sample_pose=np.concatenate([t.sample_pose for t in tables]),
        sample_label=np.concatenate([t.sample_label for t in tables]),
        sample_planner=np.concatenate([t.sample_planner for t in tables]),
        folders=[t.root for t in tables])


def _read_folder(root: Path) -> SceneTable:
    """All complete shards of one dataset folder."""
    root = Path(root)
    if not root.is_dir():
        raise TrainingDataError(f"dataset folder {root} not found; generate one with `vhgrasp generate`")
    if not (root / "manifest.json").is_file():
        raise TrainingDataError(f"{root} has no manifest.json; is it a dataset made by `vhgrasp generate`?")
    manifest = read_manifest(root)  # a broken one: DatasetError naming it
    paths = shard_files(root)
    if not paths:
        raise TrainingDataError(f"{root} has no {SHARD_PATTERN} shards yet; wait for the generator or "
                                "check the folder")
    parts: dict[str, list] = {k: [] for k in ("object", "seed", "touches", "centre", "scene", "pose", "label",
                                              "planner")}
    surface, normals, contacts = [], [], []
    offset = 0
    for path in paths:
        data = read_shard(path, SCENE_KEYS + SAMPLE_KEYS)  # its layout checked: DatasetError naming the fault
        S = len(data["scene_object"])
        for s in range(S):
            count, k = int(data["surface_count"][s]), int(data["contact_count"][s])
            surface.append(np.asarray(data["surface_points"][s, :count], float))
            normals.append(np.asarray(data["surface_normals"][s, :count], float))
            contacts.append(np.asarray(data["contact_points"][s, :k], float).reshape(-1, 3))
        scene = np.asarray(data["sample_scene"], np.int64)
        parts["object"].append(np.asarray(data["scene_object"]).astype(str))
        parts["seed"].append(np.asarray(data["scene_seed"], np.int64))
        parts["touches"].append(np.asarray(data["scene_touches"], np.int64))
        parts["centre"].append(np.asarray(data["object_centre"], float).reshape(S, 3))
        parts["scene"].append(scene + offset)
        parts["pose"].append(np.asarray(data["sample_pose"], np.float64).reshape(-1, 4, 4))
        parts["label"].append(np.asarray(data["sample_label"], np.float64))
        parts["planner"].append(np.asarray(data["sample_planner"], np.uint8))
        offset += S
    label = np.concatenate(parts["label"])
    if label.size and (not np.all(np.isfinite(label)) or label.min() < 0 or label.max() > 1):
        raise TrainingDataError(f"{root}: sample_label must be P_G values in [0, 1]; regenerate the dataset "
                                "(`vhgrasp generate`)")
    return SceneTable(
        root=root, manifest=manifest, shards=[p.name for p in paths],
        scene_object=np.concatenate(parts["object"]), scene_seed=np.concatenate(parts["seed"]),
        scene_touches=np.concatenate(parts["touches"]), surface_points=surface, surface_normals=normals,
        contact_points=contacts, object_centre=np.concatenate(parts["centre"]),
        sample_scene=np.concatenate(parts["scene"]), sample_pose=np.concatenate(parts["pose"]),
        sample_label=label, sample_planner=np.concatenate(parts["planner"]))


def object_groups(names: list[str]) -> dict[str, str]:
    """Each object name's group: the "same physical object" pairs share one."""
    from vhgrasp.scene.objects import SAME_PHYSICAL_OBJECT

    partner = {}
    for a, b in SAME_PHYSICAL_OBJECT:
        partner[a], partner[b] = a, a
    return {name: partner.get(name, name) for name in names}


def split_by_object(table: SceneTable, validation_fraction: float, seed: int) -> tuple[SceneTable, SceneTable]:
    """An object-disjoint (train, validation) split of one folder's scenes.

    Uses `ObjectLibrary.split` (per category, pairs of the same physical object kept
    together) when the manifest's objects folder is readable; otherwise a seeded
    split of the object groups.
    """
    names = table.objects()
    if len(names) < 2:
        raise TrainingDataError(f"{table.root} holds scenes of only {names}; an object-disjoint split needs "
                                "two objects or more (or pass --val with another folder)")
    validation: list[str] | None = None
    try:
        from vhgrasp.scene.objects import ObjectLibrary

        objects_dir = table.manifest.get("objects_dir")
        library = ObjectLibrary(objects_dir if objects_dir and Path(objects_dir).is_dir() else None)
        _, validation = library.split(validation_fraction, seed=seed, names=names)
    except ValueError:  # objects unknown to the library here: split the groups ourselves
        validation = None
    if not validation:
        groups = sorted(set(object_groups(names).values()))
        rng = np.random.default_rng(seed)
        count = min(max(1, int(round(validation_fraction * len(groups)))), len(groups) - 1)
        chosen = {groups[i] for i in rng.permutation(len(groups))[:count]}
        validation = [n for n, g in object_groups(names).items() if g in chosen]
    is_val = np.isin(table.scene_object, validation)
    if is_val.all() or not is_val.any():
        raise TrainingDataError(f"the split of {names} left one side empty; pass --val with another folder")
    return table.subset(~is_val), table.subset(is_val)


def check_object_disjoint(train: SceneTable, validation: SceneTable) -> None:
    """Refuse a validation set that shares objects (or same-physical-object partners) with training."""
    groups = object_groups(train.objects() + validation.objects())
    shared = sorted({groups[n] for n in train.objects()} & {groups[n] for n in validation.objects()})
    if shared:
        raise TrainingDataError(
            f"training ({train.root}) and validation ({validation.root}) share the objects {shared}; "
            "validation must use objects never trained on (generate it from the other side of "
            "ObjectLibrary.split, or pass --allow-object-overlap to accept it knowingly)")


class SceneFeatures:
    """Feature grids of a table's samples, one cached FeatureExtractor per scene (LRU).

    `built` counts the extractors made (a scene evicted and asked for again is made again)."""

    def __init__(self, table: SceneTable, feature_config: FeatureConfig, cache_size: int = 8):
        self.table = table
        self.feature_config = feature_config
        self.cache_size = max(1, int(cache_size))
        self._extractors: OrderedDict[int, FeatureExtractor] = OrderedDict()
        self.built = 0

    def extractor(self, scene: int) -> FeatureExtractor:
        if scene in self._extractors:
            self._extractors.move_to_end(scene)
            return self._extractors[scene]
        extractor = scene_extractor(self.table.scene_gpis(scene), self.table.observed_points(scene),
                                    self.feature_config, object_centre=self.table.object_centre[scene])
        self.built += 1
        self._extractors[scene] = extractor
        while len(self._extractors) > self.cache_size:
            self._extractors.popitem(last=False)
        return extractor

    def features(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(grids (M, C, n, n, n), pose codes (M, 12)) of the given sample indices, in their order."""
        samples = np.asarray(samples, np.int64)
        cfg = self.feature_config
        n = cfg.grid_size
        # Channel-last memory seen as (M, C, n, n, n), as FeatureExtractor.extract writes it:
        # torch.from_numpy gives the network a channels_last_3d tensor without a copy.
        grids = np.moveaxis(np.empty((len(samples), n, n, n, cfg.num_channels), np.float32), -1, 1)
        codes = np.empty((len(samples), 12), np.float32)
        scenes = self.table.sample_scene[samples]
        for scene in np.unique(scenes):
            rows = np.flatnonzero(scenes == scene)
            grids[rows], codes[rows] = self.extractor(int(scene)).extract(self.table.sample_pose[samples[rows]])
        return grids, codes


class FeatureWorkers:
    """`SceneFeatures` in worker processes: batches of feature grids ahead of the network.

    Each worker keeps its own `SceneFeatures` of the table and is dealt whole groups of
    batches (group g to worker g mod W, so that a scene's extractor is built once), one torch
    and numba thread each; `batches` yields the batches in the order of the groups given,
    so the training sees exactly the batches and features it would see without workers.
    Workers are started ("spawn": the parent's OpenMP runtime must not be forked) once per
    run and told of a new table (`set_table`) when the data is rescanned.

    Use as a context manager; an exception in a worker is raised here with its traceback.
    """

    def __init__(self, table: SceneTable, feature_config: FeatureConfig, cache_size: int, workers: int,
                 prefetch: int = 8):
        import multiprocessing

        if workers < 1:
            raise ValueError(f"FeatureWorkers needs at least one worker, got {workers}")
        context = multiprocessing.get_context("spawn")
        self._inboxes = [context.Queue() for _ in range(workers)]
        # Bounded: a worker runs at most `prefetch` batches ahead of the network.
        self._outboxes = [context.Queue(maxsize=max(1, int(prefetch))) for _ in range(workers)]
        self._processes = [context.Process(target=_feature_worker,
                                           args=(inbox, outbox, feature_config, cache_size, os.getpid()),
                                           daemon=True, name=f"vhgrasp-features-{k}")
                           for k, (inbox, outbox) in enumerate(zip(self._inboxes, self._outboxes))]
        with interrupts_blocked_for_children():  # a Ctrl-C is the trainer's to handle (vhgrasp.workers)
            for process in self._processes:
                process.start()
        self.set_table(table)

    def set_table(self, table: SceneTable) -> None:
        """Serve the batches of `table` from now on (each worker's extractors start afresh)."""
        for inbox in self._inboxes:
            inbox.put(("table", table))

    def batches(self, groups: list[list[np.ndarray]]):
        """(batch, grids, codes) for every batch of every group, in order."""
        workers = len(self._processes)
        for k, inbox in enumerate(self._inboxes):
            inbox.put(("groups", groups[k::workers]))
        for g, group in enumerate(groups):
            outbox = self._outboxes[g % workers]
            for batch in group:
                kind, value = self._receive(outbox, g % workers)
                if kind == "error":
                    raise RuntimeError(f"a feature worker failed:\n{value}")
                yield batch, value[0], value[1]

    def _receive(self, outbox, worker: int):
        while True:
            try:
                return outbox.get(timeout=5.0)
            except queue.Empty:
                if not self._processes[worker].is_alive():
                    raise RuntimeError(f"feature worker {worker} died (exit code "
                                       f"{self._processes[worker].exitcode}); is the machine out of memory?")

    def close(self) -> None:
        for inbox in self._inboxes:
            inbox.put(("stop", None))
        for process in self._processes:
            process.join(timeout=10.0)
            if process.is_alive():
                process.terminate()

    def __enter__(self) -> "FeatureWorkers":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is not None:  # the parent stopped early (an error, an interrupt): nobody reads the outboxes
            end_processes(self._processes)
        self.close()


def _feature_worker(inbox, outbox, feature_config: FeatureConfig, cache_size: int, parent_pid: int) -> None:
    """A `FeatureWorkers` process: ("table", SceneTable), ("groups", [[batch, ...], ...]), ("stop", None)."""
    ignore_interrupts()
    exit_with_parent(parent_pid)
    import torch

    torch.set_num_threads(1)  # the extraction's numba threads follow torch's count
    features = None
    try:
        while True:
            command, payload = inbox.get()
            if command == "stop":
                return
            if command == "table":
                features = SceneFeatures(payload, feature_config, cache_size)
                continue
            for group in payload:
                for batch in group:
                    outbox.put(("ok", features.features(batch)))
    except Exception:  # noqa: BLE001 - reported to the parent, which raises it
        outbox.put(("error", traceback.format_exc()))


def load_tables(data: Path, val: Path | None, config: TrainConfig,
                allow_overlap: bool) -> tuple[SceneTable, SceneTable]:
    """The (training, validation) tables: `data` split by object (`config.validation_fraction`,
    `config.seed`) when `val` is None, else `data` and `val`, refused when they share objects
    unless `allow_overlap`; the training scenes limited to the first `config.max_train_scenes`."""
    table = read_scenes(data)
    if config.max_train_scenes is not None and config.max_train_scenes < table.num_scenes:
        # Before the split by object: the same first scenes whether or not --val is given.
        table = table.subset(np.arange(table.num_scenes) < config.max_train_scenes)
    if val is None:
        train, validation = split_by_object(table, config.validation_fraction, config.seed)
    else:
        train, validation = table, read_scenes(val)
        if not allow_overlap:
            check_object_disjoint(train, validation)
    if train.num_samples == 0 or validation.num_samples == 0:
        raise TrainingDataError(f"no samples to train ({train.num_samples}) or validate "
                                f"({validation.num_samples}) on")
    return train, validation
