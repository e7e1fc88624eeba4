"""Training data for the grasp scorer at scale: scene plans, shards, resume, local and Ray workers.

A dataset is a folder DIR (format version 1, the contract with the trainer):

* ``DIR/manifest.json``: generation settings (objects dir, object names, base seed, touches
  range, scenes per shard, the scene function's planner/filter/label settings, the GpisConfig
  as a dict, ``format_version``) and, once a run has finished, its totals and skipped scenes;
* ``DIR/shard_{index:05d}.npz``: whole scenes, each file written atomically (a temporary file
  in DIR, then ``os.replace``), so a file that exists is complete. Per scene (S of them):
  ``scene_object`` (S,) str, ``scene_seed`` (S,) int64, ``scene_touches`` (S,) int64,
  ``surface_points`` / ``surface_normals`` (S, P, 3) float32 NaN-padded, ``surface_count`` (S,),
  ``contact_points`` (S, 5, 3) float32 NaN-padded, ``contact_count`` (S,), ``camera_position``
  (S, 3) float32, ``object_centre`` (S, 3) float32 (the middle of the observed points' bounding
  box), plus ``scene_index`` (S,) int64 (the scene's number in the plan) and
  ``scene_object_seed`` (S,) int64. Per sample (N): ``sample_scene`` (N,) int64 (index into the
  shard's scenes), ``sample_pose`` (N, 4, 4) float32 X_WG, ``sample_label`` (N,) float32 (the
  ground-truth P_G), ``sample_planner`` (N,) uint8 (0 surface, 1 skeleton), ``sample_baseline``
  (N,) float32 (NaN: not computed). Skipped scenes: ``skipped_index`` (int64),
  ``skipped_object`` (str), ``skipped_reason`` (str).

What is stored is what the features are made from (the observations, not the 32^3 grids),
in compressed npz: measured on data/val_v1 (real objects, ~100 samples per scene) 5.7 KB per
scene, 56 bytes per sample all told, so a million samples take about 60 MB. The GPIS of a scene is rebuilt exactly by
`scene_gpis` (the scene function fits its GPIS on the same float32 numbers).

Scenes: `plan_scenes` makes a deterministic list of `SceneSpec`. Scene i's seed and touch
count come from ``SeedSequence(base_seed, spawn_key=(0, i))``; consecutive groups of
`scenes_per_variant` scenes share one object variant (object and object seed, from
``(1, group)``: the same mesh, scale and stable pose, placed on the table at different spots
and yaws and touched differently), which lets a worker reuse the ground-truth distance field
of that variant. Objects are visited in a fresh seeded permutation per cycle over the list,
so every object appears before any appears again. Scene i's spec depends on (base seed,
objects, i) only: a longer run extends a shorter one.

Work: one shard (`scenes_per_shard` consecutive scenes) is the unit of work; the driver
process writes every shard, so Ray workers on other machines need no shared disk.
`generate_dataset` skips shards already present (resume after a kill gives the same
samples), runs the rest serially (``workers <= 1``), in a "spawn" process pool, or as Ray
tasks (both `vhgrasp.workers.run_jobs`), and shows a tqdm progress bar over scenes. A scene
whose stages raise one of `SCENE_ERRORS` (ValueError subclasses: PerceptionError, GpisError,
PlannerInputError, MeshError, ObjectError) is recorded as skipped with the reason (in its
shard, the log and the final manifest); anything else stops the run.

Layering: vhgrasp never imports `systems` or `apps`. The scene function is passed in
(``apps.scenes.generate_scene`` for the real data; `synthetic_scene` here is a cheap
stand-in for tests and benchmarks); it must be a module-level function so that it pickles
by reference.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
import warnings
import zipfile
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vhgrasp.atomic import atomic_save_npz, atomic_write_text
from vhgrasp.config import SEED_RANGE, check_ranges, counted
from vhgrasp.messages import abbreviate
from vhgrasp.workers import BackendError, check_backend, run_jobs

# vhgrasp.perception.gpis (scipy, trimesh, scikit-image: about a second) is imported where it is used, so that
# the `vhgrasp` parser (apps.generate: GenerationConfig) imports numpy alone.
if TYPE_CHECKING:
    from vhgrasp.perception.gpis import Gpis, GpisConfig

__all__ = [
    "FORMAT_VERSION", "MAX_CONTACTS", "SCENE_ERRORS", "DatasetError", "DatasetTables", "GenerateSummary",
    "SceneSpec", "generate_dataset", "plan_scenes", "read_dataset", "read_manifest",
    "read_shard", "run_generate", "shard_files", "check_generation_inputs", "GenerationConfig", "source_scene_specs",
    "scene_feature_extractor", "scene_gpis", "scene_observed_points", "select_objects", "shard_path",
    "synthetic_scene",
]

FORMAT_VERSION = 1
MAX_CONTACTS = 5
# The documented maxima (BUILD.md, "Limits"): a scene is 10-60 s of simulation on one core,
# so a million scenes are a year of one core (and 6 GB of shards); more is a mistake.
MAX_SCENES = 1_000_000
MAX_WORKERS = 256
TOUCHES_RANGE = (1, 5)  # the paper: 1 to 5 touches per training scene
SCENE_ERRORS: tuple[type[BaseException], ...] = (ValueError,)  # every stage's input error is a ValueError
_SEED_SCENE, _SEED_VARIANT, _SEED_CYCLE = 0, 1, 2
WORKER_SHARDS = 8  # shards per worker process before the pool is replaced

log = logging.getLogger("vhgrasp.learning.dataset")


class DatasetError(ValueError):
    """A bad dataset folder or generation request; the message says what to do."""


@dataclass(frozen=True)
class SceneSpec:
    """One scene to generate.

    Attributes:
        object_name: library name (procedural or in `objects_dir`).
        objects_dir: the mesh folder (index.csv), or None for procedural shapes only.
        seed: the scene's own seed (placement, perception, planning, labels).
        touches: touches of S2 (the paper: 1..5).
        object_seed: the object variant (`ObjectLibrary.load(name, seed=object_seed)`).
        index: the scene's number in the plan.
    """

    object_name: str
    objects_dir: str | None
    seed: int
    touches: int
    object_seed: int = 0
    index: int = 0


def _seed_state(base_seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(base_seed), spawn_key=tuple(int(k) for k in key)))


def plan_scenes(objects: Sequence[str], n_scenes: int, seed: int, objects_dir: str | Path | None = None,
                touches: tuple[int, int] = TOUCHES_RANGE, scenes_per_variant: int = 4) -> list[SceneSpec]:
    """The deterministic scene list (see the module docstring for how seeds are derived)."""
    objects = list(objects)
    if not objects:
        raise DatasetError("plan_scenes: no objects given; pass object names (ObjectLibrary.names())")
    if not 0 <= n_scenes <= MAX_SCENES or scenes_per_variant < 1:
        raise DatasetError(f"plan_scenes: need n_scenes in 0..{MAX_SCENES} and scenes_per_variant >= 1, "
                           f"got {n_scenes} and {scenes_per_variant}; give counts in those ranges")
    low, high = touches
    if not 0 <= low <= high:
        raise DatasetError(f"plan_scenes: touches range must satisfy 0 <= low <= high, got {touches}")
    folder = str(objects_dir) if objects_dir is not None else None
    cycles: dict[int, np.ndarray] = {}
    specs = []
    for i in range(n_scenes):
        group = i // scenes_per_variant
        cycle, position = divmod(group, len(objects))
        if cycle not in cycles:
            cycles[cycle] = _seed_state(seed, _SEED_CYCLE, cycle).permutation(len(objects))
        variant_rng = _seed_state(seed, _SEED_VARIANT, group)
        scene_rng = _seed_state(seed, _SEED_SCENE, i)
        specs.append(SceneSpec(object_name=objects[cycles[cycle][position]], objects_dir=folder,
                               seed=int(scene_rng.integers(2**31 - 1)),
                               touches=int(scene_rng.integers(low, high + 1)),
                               object_seed=int(variant_rng.integers(2**31 - 1)), index=i))
    return specs


# ---------------------------------------------------------------------------------------
# A cheap stand-in scene (tests, benchmarks, trainer development)


def synthetic_scene(spec: SceneSpec) -> dict:
    """A fake scene record in the real format: a ball on the table, no simulation.

    Surface points on the camera-facing half of a sphere of random radius, contacts on the
    far half, random top-down grasp poses near it; the label is a smooth function of the
    grasp's offset from the centre (1 at the centre), so a learner has something to find.
    Raises ValueError (a skipped scene) for objects named "unseeable*".
    """
    if spec.object_name.startswith("unseeable"):
        raise ValueError(f"object {spec.object_name!r} was not seen by the camera (synthetic failure)")
    rng = np.random.default_rng(spec.seed)
    radius = rng.uniform(0.03, 0.06)
    centre = np.array([0.66 + rng.uniform(-0.03, 0.03), -0.2 + rng.uniform(-0.03, 0.03), radius])
    camera = np.array([0.1, -0.2, 1.6])
    directions = rng.normal(size=(int(rng.integers(60, 120)), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    towards_camera = (camera - centre) / np.linalg.norm(camera - centre)
    directions[directions @ towards_camera < 0] *= -1
    surface = centre + radius * directions
    far = -towards_camera + 0.3 * rng.normal(size=(spec.touches, 3))
    far /= np.linalg.norm(far, axis=1, keepdims=True)
    contacts = (centre + radius * far)[:MAX_CONTACTS]
    n = int(rng.integers(20, 60))
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down
    offsets = rng.normal(scale=0.02, size=(n, 3))
    poses[:, :3, 3] = centre + offsets + [0.0, 0.0, radius]
    label = np.exp(-np.sum(offsets[:, :2] ** 2, axis=1) / (2 * 0.015 ** 2))
    observed = np.vstack([surface, contacts])
    return {
        "object": spec.object_name, "seed": spec.seed, "touches": spec.touches,
        "surface_points": surface.astype(np.float32), "surface_normals": directions.astype(np.float32),
        "contact_points": contacts.astype(np.float32), "camera_position": camera.astype(np.float32),
        "object_centre": ((observed.min(0) + observed.max(0)) / 2).astype(np.float32),
        "pose": poses.astype(np.float32), "label": label.astype(np.float32),
        "planner": (rng.random(n) < 0.3).astype(np.uint8), "baseline": np.full(n, np.nan, np.float32),
    }


def _synthetic_scene_settings() -> dict:
    from vhgrasp.perception.gpis import GpisConfig

    return {"kind": "synthetic ball", "gpis": dataclasses.asdict(GpisConfig())}


synthetic_scene.settings = _synthetic_scene_settings


# ---------------------------------------------------------------------------------------
# Shards


def shard_path(out_dir: str | Path, index: int) -> Path:
    return Path(out_dir) / f"shard_{index:05d}.npz"


def _pad(rows: list[np.ndarray], width: int) -> np.ndarray:
    out = np.full((len(rows), width, 3), np.nan, np.float32)
    for i, row in enumerate(rows):
        out[i, :len(row)] = row
    return out


def _assemble_shard(specs: Sequence[SceneSpec], records: list[dict | None], reasons: list[str | None]) -> dict:
    """The arrays of one shard from its scene records (None: skipped, with its reason)."""
    done = [(spec, record) for spec, record in zip(specs, records) if record is not None]
    skipped = [(spec, reason) for spec, reason in zip(specs, reasons) if reason is not None]
    surfaces = [np.asarray(r["surface_points"], np.float32).reshape(-1, 3) for _, r in done]
    normals = [np.asarray(r["surface_normals"], np.float32).reshape(-1, 3) for _, r in done]
    contacts = [np.asarray(r["contact_points"], np.float32).reshape(-1, 3)[:MAX_CONTACTS] for _, r in done]
    width = max([len(s) for s in surfaces], default=0)
    counts = [len(np.asarray(r["label"])) for _, r in done]
    return {
        "scene_index": np.array([s.index for s, _ in done], np.int64),
        "scene_object": np.array([s.object_name for s, _ in done], dtype=str),
        "scene_object_seed": np.array([s.object_seed for s, _ in done], np.int64),
        "scene_seed": np.array([s.seed for s, _ in done], np.int64),
        "scene_touches": np.array([s.touches for s, _ in done], np.int64),
        "surface_points": _pad(surfaces, width),
        "surface_normals": _pad(normals, width),
        "surface_count": np.array([len(s) for s in surfaces], np.int64),
        "contact_points": _pad(contacts, MAX_CONTACTS),
        "contact_count": np.array([len(c) for c in contacts], np.int64),
        "camera_position": np.array([r["camera_position"] for _, r in done], np.float32).reshape(-1, 3),
        "object_centre": np.array([r["object_centre"] for _, r in done], np.float32).reshape(-1, 3),
        "sample_scene": np.repeat(np.arange(len(done), dtype=np.int64), counts),
        "sample_pose": np.concatenate([np.asarray(r["pose"], np.float32).reshape(-1, 4, 4) for _, r in done]
                                      or [np.zeros((0, 4, 4), np.float32)]),
        "sample_label": np.concatenate([np.asarray(r["label"], np.float32) for _, r in done]
                                       or [np.zeros(0, np.float32)]),
        "sample_planner": np.concatenate([np.asarray(r["planner"], np.uint8) for _, r in done]
                                         or [np.zeros(0, np.uint8)]),
        "sample_baseline": np.concatenate([np.asarray(r["baseline"], np.float32) for _, r in done]
                                          or [np.zeros(0, np.float32)]),
        "skipped_index": np.array([s.index for s, _ in skipped], np.int64),
        "skipped_object": np.array([s.object_name for s, _ in skipped], dtype=str),
        "skipped_reason": np.array([reason for _, reason in skipped], dtype=str),
    }


def run_shard(scene_fn: Callable[[SceneSpec], dict], specs: Sequence[SceneSpec]) -> dict:
    """Generate one shard's scenes in this process; scenes that raise SCENE_ERRORS are skipped."""
    from vhgrasp.perception.gpis import GpisDataWarning

    records, reasons = [], []
    for spec in specs:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GpisDataWarning)
                records.append(scene_fn(spec))
            reasons.append(None)
        except SCENE_ERRORS as exc:
            records.append(None)
            reasons.append(f"{type(exc).__name__}: {exc}")
    return _assemble_shard(specs, records, reasons)


def write_shard(path: Path, arrays: dict) -> None:
    """Write `arrays` to `path` atomically: a temporary file in the same folder, then os.replace."""
    atomic_save_npz(path, compressed=True, **arrays)


def _shard_is_complete(path: Path, specs: Sequence[SceneSpec]) -> bool:
    """A shard on disk that holds exactly these scenes (done or skipped)."""
    return _shard_problem(path, specs) is None


def _shard_problem(path: Path, specs: Sequence[SceneSpec]) -> str | None:
    """Why the shard at `path` is not the complete shard of `specs` (None: it is)."""
    if not path.is_file():
        return "missing"
    try:
        data = read_shard(path)
    except DatasetError as error:
        return str(error).split(";")[0]
    indices = np.concatenate([data["scene_index"], data["skipped_index"]])
    if sorted(indices.tolist()) != [s.index for s in specs]:
        return f"shard {path} holds other scenes than planned"
    return None


# ---------------------------------------------------------------------------------------
# Running


@dataclass
class GenerateSummary:
    out_dir: Path
    shards_total: int
    shards_written: int
    shards_reused: int
    scenes_done: int
    scenes_skipped: int
    samples: int
    seconds: float
    skipped: list[dict] = field(default_factory=list)

    def __str__(self) -> str:
        return (f"{self.out_dir}: {self.shards_written} shards written, {self.shards_reused} reused; "
                f"{self.scenes_done} scenes, {self.scenes_skipped} skipped, {self.samples} samples "
                f"in {self.seconds:.0f} s")


def _scene_fn_settings(scene_fn) -> dict:
    settings = getattr(scene_fn, "settings", None)
    return settings() if callable(settings) else {}


def _manifest(specs: Sequence[SceneSpec], scene_fn, scenes_per_shard: int, generation: dict) -> dict:
    from vhgrasp.perception.gpis import GpisConfig

    settings = _scene_fn_settings(scene_fn)
    return {
        "format_version": FORMAT_VERSION,
        "scene_fn": f"{scene_fn.__module__}.{getattr(scene_fn, '__qualname__', type(scene_fn).__qualname__)}",
        "scenes_per_shard": int(scenes_per_shard),
        "n_scenes": len(specs),
        **generation,
        "scene_settings": settings,
        "gpis_config": settings.get("gpis", dataclasses.asdict(GpisConfig())),
    }


# Manifest entries that must agree for a resumed run to add to an existing folder.
_RESUME_KEYS = ("format_version", "scene_fn", "scenes_per_shard", "objects_dir", "objects", "seed", "touches",
                "scenes_per_variant", "scene_settings", "gpis_config")


# What a manifest's fields are (what `_manifest` and a finished run write), checked on every
# read (`vhgrasp.config.check_layout`, the check of the YAML settings): a field of the wrong
# type is named with the file instead of failing where the field is used (a GpisConfig made of
# a string, a touch range of three numbers). Fields not named here are free.
def _manifest_layout() -> dict:
    from vhgrasp.perception.gpis import GpisConfig

    return {"format_version": int, "scene_fn": str, "scenes_per_shard": int, "n_scenes": int,
            "objects_dir": str | None, "split": str | None, "objects": list[str] | None, "seed": int | None,
            "touches": tuple[int, int] | None, "scenes_per_variant": int | None, "scene_settings": dict,
            "gpis_config": GpisConfig, "scenes_done": int, "scenes_skipped": int, "samples": int, "skipped": list,
            "replanned_from": str}


_REGENERATE = "delete it and generate again with the shards' settings (they are kept), or into a new --out"


def read_manifest(directory: str | Path) -> dict:
    """DIR/manifest.json as a dict, its fields' types and format version checked; DatasetError
    naming the file when it is missing, not UTF-8 JSON, of another layout or another version."""
    from vhgrasp.config import check_layout
    from vhgrasp.input_files import file_kind, read_text

    path = Path(directory) / "manifest.json"
    if file_kind(path) is None:
        raise DatasetError(f"{directory}: no manifest.json; is this a dataset folder? "
                           "Make one with `vhgrasp generate --out DIR`")
    text = read_text(path, "dataset manifest", DatasetError)
    try:
        manifest = json.loads(text)
    except (ValueError, RecursionError) as error:  # RecursionError: thousands of nested brackets
        raise DatasetError(f"{path} is broken ({type(error).__name__}: {str(error)[:50]}), the shards' settings "
                           f"unknown; {_REGENERATE}") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path} holds a {type(manifest).__name__}, not a dataset manifest; {_REGENERATE}")
    check_layout(manifest, _manifest_layout(), f"{path} is of another layout", DatasetError, _REGENERATE)
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        raise DatasetError(f"{path}: dataset format version {abbreviate(version)}, this vhgrasp reads version "
                           f"{FORMAT_VERSION}; regenerate the dataset with `vhgrasp generate` (or use the vhgrasp "
                           "that made it)")
    return manifest


# The arrays of a shard (the module docstring): dtype kinds and shapes, with S the shard's
# scenes, N its samples, P the longest scene's surface points, X its skipped scenes.
_SHARD_LAYOUT: dict[str, tuple[str, tuple]] = {
    "scene_index": ("iu", ("S",)), "scene_object": ("U", ("S",)), "scene_object_seed": ("iu", ("S",)),
    "scene_seed": ("iu", ("S",)), "scene_touches": ("iu", ("S",)),
    "surface_points": ("f", ("S", "P", 3)), "surface_normals": ("f", ("S", "P", 3)), "surface_count": ("iu", ("S",)),
    "contact_points": ("f", ("S", MAX_CONTACTS, 3)), "contact_count": ("iu", ("S",)),
    "camera_position": ("f", ("S", 3)), "object_centre": ("f", ("S", 3)),
    "sample_scene": ("iu", ("N",)), "sample_pose": ("f", ("N", 4, 4)), "sample_label": ("f", ("N",)),
    "sample_planner": ("iu", ("N",)), "sample_baseline": ("f", ("N",)),
    "skipped_index": ("iu", ("X",)), "skipped_object": ("U", ("X",)), "skipped_reason": ("U", ("X",)),
}
_DTYPE_NAMES = {"iu": "integers", "f": "floats", "U": "strings"}
# A shard of 16 scenes is about 1 MB uncompressed; one that unpacks to more than this is not one.
MAX_SHARD_BYTES = 2**30
_REGENERATE_SHARD = "resume the generation (`vhgrasp generate` with the same --out and settings) to regenerate it"


def _layout_problem(arrays: dict) -> str | None:
    """What in `arrays` is not the shard layout (`_SHARD_LAYOUT`; of the arrays there), or None."""
    sizes: dict = {}
    for key, (kinds, shape) in _SHARD_LAYOUT.items():
        if key not in arrays:
            continue
        array = arrays[key]
        if array.dtype.kind not in kinds:
            return f"its {key} holds {array.dtype} values, not {_DTYPE_NAMES[kinds]}"
        if array.ndim != len(shape):
            return f"its {key} has {array.ndim} dimensions, not {len(shape)}"
        for axis, (size, want) in enumerate(zip(array.shape, shape)):
            if isinstance(want, str):
                want = sizes.setdefault(want, size)
            if size != want:
                return f"its {key} has shape {array.shape}, other than the shard's other arrays"
    scenes, points = sizes.get("S", 0), sizes.get("P", 0)
    for key, top in (("surface_count", points), ("contact_count", MAX_CONTACTS)):
        if key in arrays and arrays[key].size and (arrays[key].min() < 0 or arrays[key].max() > top):
            return f"its {key} counts lie outside 0..{top}"
    scene = arrays.get("sample_scene")
    if scene is not None and scene.size and (scene.min() < 0 or scene.max() >= scenes):
        return f"its sample_scene indexes outside its {scenes} scenes"
    return None


def read_shard(path: str | Path, required: Sequence[str] | None = None) -> dict:
    """All arrays of one shard file, their layout checked; DatasetError naming it when it is
    not a regular file, empty, truncated, without one of the `required` arrays (the trainer
    needs fewer than generation writes) or of another layout."""
    from vhgrasp.input_files import file_kind

    path = Path(path)
    kind = file_kind(path)
    if kind not in (None, "a file"):
        raise DatasetError(f"shard {path} is {kind}, not a shard file; remove it and {_REGENERATE_SHARD}")
    try:
        with np.load(path, allow_pickle=False) as data:
            unpacked = sum(info.file_size for info in data.zip.infolist())
            if unpacked > MAX_SHARD_BYTES:
                raise DatasetError(f"shard {path} unpacks to {unpacked / 2**30:.1f} GiB, more than a shard holds "
                                   f"({MAX_SHARD_BYTES // 2**30} GiB); remove it and {_REGENERATE_SHARD}")
            arrays = {k: data[k] for k in data.files}
    except DatasetError:
        raise
    except (OSError, ValueError, EOFError, KeyError, AttributeError, zipfile.BadZipFile, zlib.error) as error:
        size = path.stat().st_size if path.is_file() else 0
        what = "empty (0 bytes)" if size == 0 else f"unreadable, {size} bytes ({type(error).__name__}: {error})"
        raise DatasetError(f"shard {path} is {what}; {_REGENERATE_SHARD} from its seed") from None
    missing = [key for key in (_SHARD_KEYS if required is None else required) if key not in arrays]
    if missing:
        raise DatasetError(f"shard {path} lacks the arrays {', '.join(missing)} of the dataset format; "
                           f"{_REGENERATE_SHARD}")
    problem = _layout_problem(arrays)
    if problem is not None:
        raise DatasetError(f"shard {path} is of another layout ({problem}); {_REGENERATE_SHARD}")
    return arrays


SHARD_PATTERN = "shard_[0-9][0-9][0-9][0-9][0-9].npz"


def shard_files(directory: str | Path) -> list[Path]:
    """The shard files of a dataset folder, in order; DatasetError naming an entry of a shard's
    name that is not a regular file (a folder, a pipe: it would be skipped, or block)."""
    from vhgrasp.input_files import file_kind

    paths = sorted(Path(directory).glob(SHARD_PATTERN))
    for path in paths:
        kind = file_kind(path)
        if kind != "a file":
            raise DatasetError(f"{path} is {kind or 'a broken link'}, not a shard file; remove it (`vhgrasp "
                               "generate` with the same --out and settings makes the shard again)")
    return paths


def _write_json_atomic(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=1))


def _normalised(value):
    return json.loads(json.dumps(value))


def generate_dataset(out_dir: str | Path, specs: Sequence[SceneSpec], scene_fn: Callable[[SceneSpec], dict], *,
                     scenes_per_shard: int = 16, workers: int = 1, backend: str = "local",
                     address: str | None = None, generation: dict | None = None,
                     progress: bool = True, max_shards: int | None = None) -> GenerateSummary:
    """Generate (or resume) the dataset of `specs` into `out_dir`.

    Args:
        specs: from `plan_scenes`; shard k holds specs[k * scenes_per_shard : (k + 1) * ...].
        scene_fn: SceneSpec -> record dict (module-level, picklable by reference).
        workers: local processes ("spawn"); <= 1 runs in this process.
        backend: "local" or "ray" (tasks on the cluster at `address`; None: a running
            `ray.init()` in this process, else a new local instance).
        generation: manifest entries describing the plan (objects_dir, objects, seed, touches,
            scenes_per_variant); a resumed run must agree on them.
        max_shards: stop after writing this many new shards (None: all).
    Raises:
        DatasetError: `out_dir` holds a dataset made with other settings.
    """
    start = time.perf_counter()
    if scenes_per_shard < 1:
        raise DatasetError(f"scenes_per_shard must be >= 1, got {scenes_per_shard}")
    if backend not in ("local", "ray"):
        raise DatasetError(f"backend must be 'local' or 'ray', got {backend!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    manifest = _normalised(_manifest(specs, scene_fn, scenes_per_shard, generation or {}))
    manifest_path = out / "manifest.json"
    if manifest_path.is_file():
        previous = read_manifest(out)
        differing = [k for k in _RESUME_KEYS if previous.get(k) != manifest.get(k)]
        if differing:
            raise DatasetError(f"{out} holds a dataset made with other settings ({', '.join(differing)} differ); "
                               "resume with the same settings or write to a new --out folder")
        # A resume leaves the manifest as it is until the totals of the finished run are known.
    else:
        _write_json_atomic(manifest_path, manifest)  # a new folder: its settings, for a resume to compare

    shards = [list(specs[k:k + scenes_per_shard]) for k in range(0, len(specs), scenes_per_shard)]
    problems = {k: _shard_problem(shard_path(out, k), shard) for k, shard in enumerate(shards)}
    pending = [k for k, problem in problems.items() if problem is not None]
    for k in pending:
        if problems[k] != "missing":
            log.warning("%s: regenerated from its seed", problems[k])
            warnings.warn(f"{problems[k]}: regenerated from its seed", stacklevel=2)
    reused = len(shards) - len(pending)
    if max_shards is not None:
        pending = pending[:max_shards]
    log.info("%s: %d shards planned, %d present, %d to generate", out, len(shards), reused, len(pending))

    bar = _progress_bar(sum(len(shards[k]) for k in pending), progress)
    written = 0

    def finish(k: int, arrays: dict) -> None:
        nonlocal written
        write_shard(shard_path(out, k), arrays)
        written += 1
        for index, name, reason in zip(arrays["skipped_index"], arrays["skipped_object"], arrays["skipped_reason"]):
            log.warning("scene %d (%s) skipped: %s", index, name, reason)
        bar.update(len(shards[k]))
        bar.set_postfix(samples=len(arrays["sample_label"]), refresh=False)

    try:
        if backend == "local" and workers <= 1 and len(pending) <= WORKER_SHARDS:
            for k in pending:
                finish(k, run_shard(scene_fn, shards[k]))
        else:
            # In worker processes, each replaced after WORKER_SHARDS shards (every Drake Diagram a
            # scene builds stays in its process's memory: `vhgrasp.workers`); more shards than
            # that with one worker go to one process at a time. On Ray a bounded number of tasks
            # is in flight (`run_on_ray`), so that finished shards are written early.
            run_jobs(run_shard, [(scene_fn, shards[k]) for k in pending],
                     lambda job, arrays: finish(pending[job], arrays), backend=backend, workers=max(1, workers),
                     address=address, jobs_per_process=WORKER_SHARDS)
    finally:
        bar.close()

    summary = summarise(out, shards, start)
    summary.shards_written, summary.shards_reused = written, reused
    if all(_shard_is_complete(shard_path(out, k), s) for k, s in enumerate(shards)):
        manifest.update(scenes_done=summary.scenes_done, scenes_skipped=summary.scenes_skipped,
                        samples=summary.samples, skipped=summary.skipped)
        _write_json_atomic(manifest_path, manifest)
    log.info("%s", summary)
    return summary


def _progress_bar(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="scene", desc="generate", disable=not enabled, smoothing=0.05)


def summarise(out: Path, shards, start: float) -> GenerateSummary:
    done = skipped_count = samples = 0
    skipped = []
    for k, shard in enumerate(shards):
        path = shard_path(out, k)
        if not path.is_file():
            continue
        data = read_shard(path)
        done += len(data["scene_index"])
        samples += len(data["sample_label"])
        skipped_count += len(data["skipped_index"])
        skipped += [{"scene": int(i), "object": str(o), "reason": str(r)} for i, o, r in
                    zip(data["skipped_index"], data["skipped_object"], data["skipped_reason"])]
    return GenerateSummary(out_dir=out, shards_total=len(shards), shards_written=0, shards_reused=0,
                           scenes_done=done, scenes_skipped=skipped_count, samples=samples,
                           seconds=time.perf_counter() - start, skipped=skipped)


# ---------------------------------------------------------------------------------------
# Reading


@dataclass
class DatasetTables:
    """All shards of a dataset concatenated; `sample_scene` indexes the scene arrays here.

    Scene arrays: scene_index, scene_object, scene_object_seed, scene_seed, scene_touches,
    surface_points / surface_normals (S, P, 3) NaN-padded to the longest scene,
    surface_count, contact_points (S, 5, 3), contact_count, camera_position, object_centre,
    scene_shard. Sample arrays: sample_scene, sample_pose, sample_label, sample_planner,
    sample_baseline. Skipped scenes: skipped (list of dicts). manifest: manifest.json.
    """

    manifest: dict
    arrays: dict
    skipped: list

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def num_scenes(self) -> int:
        return len(self.arrays["scene_seed"])

    @property
    def num_samples(self) -> int:
        return len(self.arrays["sample_label"])

    def gpis_config(self) -> GpisConfig:
        from vhgrasp.perception.gpis import GpisConfig

        return GpisConfig(**self.manifest["gpis_config"])


_SCENE_KEYS = ("scene_index", "scene_object", "scene_object_seed", "scene_seed", "scene_touches", "surface_count",
               "contact_points", "contact_count", "camera_position", "object_centre")
_SAMPLE_KEYS = ("sample_pose", "sample_label", "sample_planner", "sample_baseline")
_SHARD_KEYS = _SCENE_KEYS + ("surface_points", "surface_normals", "sample_scene", "skipped_index",
                             "skipped_object", "skipped_reason") + _SAMPLE_KEYS


def read_dataset(directory: str | Path) -> DatasetTables:
    """Every shard of DIR, in shard order, concatenated (scene indices made global)."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    paths = shard_files(directory)
    if not paths:
        raise DatasetError(f"{directory}: no shard_*.npz files yet; wait for its generation or run it "
                           "(`vhgrasp generate --out DIR`)")
    parts, skipped = [], []
    for path in paths:
        parts.append(read_shard(path))
        skipped += [{"scene": int(i), "object": str(o), "reason": str(r)} for i, o, r in
                    zip(parts[-1]["skipped_index"], parts[-1]["skipped_object"], parts[-1]["skipped_reason"])]
    width = max(p["surface_points"].shape[1] for p in parts)
    arrays = {key: np.concatenate([p[key] for p in parts]) for key in _SCENE_KEYS + _SAMPLE_KEYS}
    for key in ("surface_points", "surface_normals"):
        arrays[key] = np.concatenate([np.pad(p[key], ((0, 0), (0, width - p[key].shape[1]), (0, 0)),
                                             constant_values=np.nan) for p in parts])
    offsets = np.cumsum([0] + [len(p["scene_seed"]) for p in parts])
    arrays["sample_scene"] = np.concatenate([p["sample_scene"] + offsets[i] for i, p in enumerate(parts)])
    arrays["scene_shard"] = np.concatenate([np.full(len(p["scene_seed"]), int(path.stem.split("_")[1]), np.int64)
                                            for p, path in zip(parts, paths)])
    return DatasetTables(manifest=manifest, arrays=arrays, skipped=skipped)


def scene_observed_points(tables: DatasetTables, scene_index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(surface points, surface normals, contacts) of one scene, float64, padding removed."""
    n, k = int(tables.surface_count[scene_index]), int(tables.contact_count[scene_index])
    return (tables.surface_points[scene_index, :n].astype(float), tables.surface_normals[scene_index, :n].astype(float),
            tables.contact_points[scene_index, :k].astype(float))


def scene_gpis(tables: DatasetTables, scene_index: int) -> Gpis:
    """The GPIS of scene `scene_index`, rebuilt exactly as the scene function fitted it."""
    from vhgrasp.perception.gpis import Gpis, GpisDataWarning

    surface, normals, contacts = scene_observed_points(tables, scene_index)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GpisDataWarning)  # NaN normals were dropped at generation too
        return Gpis.fit(surface, normals, contacts=contacts, config=tables.gpis_config())


def scene_feature_extractor(tables: DatasetTables, scene_index: int, config=None):
    """The FeatureExtractor of one scene (its GPIS, observed points and object centre)."""
    from vhgrasp.learning.features import FeatureExtractor

    surface, _, contacts = scene_observed_points(tables, scene_index)
    return FeatureExtractor(scene_gpis(tables, scene_index), observed_points=np.vstack([surface, contacts]),
                            config=config, object_centre=tables.object_centre[scene_index].astype(float))


# ---------------------------------------------------------------------------------------
# Generation runs (`vhgrasp generate`)


def select_objects(objects_dir: str | Path | None, split: str, split_seed: int = 0,
                   validation_fraction: float = 0.2) -> list[str]:
    """The object names of a split: `ObjectLibrary(dir).split(0.2, seed=0)` over all names.

    The split covers the procedural shapes and the folder's meshes together, per category,
    keeping same-physical-object pairs on one side; so most procedural shapes are in
    "train" and a few (those the split draws) in "validation". "all" is every name.
    """
    from vhgrasp.scene.objects import ObjectLibrary

    library = ObjectLibrary(objects_dir)
    if split == "all":
        return library.names()
    train, validation = library.split(validation_fraction, seed=split_seed)
    if split == "train":
        return train
    if split == "validation":
        return validation
    raise DatasetError(f"split must be train, validation or all, got {split!r}")


def source_scene_specs(tables: DatasetTables) -> list[SceneSpec]:
    """The specs of the scenes a dataset holds (skipped ones left out), in plan order."""
    folder = tables.manifest.get("objects_dir")
    order = np.argsort(tables.scene_index, kind="stable")
    return [SceneSpec(object_name=str(tables.scene_object[i]), objects_dir=folder, seed=int(tables.scene_seed[i]),
                      touches=int(tables.scene_touches[i]), object_seed=int(tables.scene_object_seed[i]),
                      index=int(tables.scene_index[i])) for i in order]


@dataclass(frozen=True)
class GenerationConfig:
    """What `vhgrasp generate` makes (`apps.generate` reads it from the options over the
    scenario's `generation:` section, `vhgrasp.learning.generation_config.GenerationSettings`).

    Args:
        out: the dataset folder (resumed if it holds a manifest).
        objects: the mesh folder with index.csv (None: procedural objects only).
        split: "train", "validation" or "all" of `ObjectLibrary.split(0.2, seed=0)`.
        names: the objects instead of `split` (comma-separated names or one CSV with a
            'name' column; each must load).
        scenes: how many scenes (None: 100; with `replan_from`: all of the source's).
        seed: the plan's base seed.
        scenes_per_variant: consecutive scenes sharing one object variant.
        touches: (low, high): each scene's touch count, uniform in low..high.
        replan_from: a stored dataset whose observations are replanned (no simulation); its
            scenes, objects, seeds and touches replace `objects`, `split`, `seed` and `touches`.
        scenes_per_shard, workers, backend, address: how the scenes are written and run.
        progress: a progress bar over the scenes (on stderr).
    """

    out: str
    objects: str | None = None
    split: str = "train"
    names: str | None = None
    scenes: int | None = counted(None, 1, MAX_SCENES)
    seed: int = counted(0, *SEED_RANGE)
    scenes_per_variant: int = counted(4, 1, MAX_SCENES)
    touches: tuple[int, int] = counted(TOUCHES_RANGE, 0, MAX_CONTACTS)
    replan_from: str | None = None
    scenes_per_shard: int = counted(16, 1, 10_000)
    workers: int = counted(1, 1, MAX_WORKERS)
    backend: str = "local"
    address: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "touches", tuple(self.touches))
        check_ranges(self, DatasetError)
        if len(self.touches) != 2 or self.touches[0] > self.touches[1]:
            raise DatasetError(f"touches {list(self.touches)} is not a range (low, high) with low <= high; give one")
        try:
            check_backend(self.backend, self.address)
        except BackendError as error:
            raise DatasetError(str(error)) from None


def check_generation_inputs(config: GenerationConfig) -> None:
    """What `vhgrasp generate` reads, checked before any scene is made: the manifest and the
    shard names of --out (a resume) and of --replan-from, and the objects (their folder's
    index.csv; --names: each object loads)."""
    for folder in (config.out, config.replan_from):
        if folder is None:
            continue
        folder = Path(folder)
        if (folder / "manifest.json").exists() or folder == Path(config.replan_from or ""):
            read_manifest(folder)
        if folder.is_dir():
            shard_files(folder)
    if config.replan_from:
        return
    from vhgrasp.scene.objects import ObjectLibrary, resolve_objects

    if config.names:
        resolve_objects(Path(config.objects) if config.objects else None, config.names)
    else:
        ObjectLibrary(config.objects)


def run_generate(config: GenerationConfig, scene_fn: Callable[[SceneSpec], dict]) -> int:
    """`vhgrasp generate`: plan the scenes of the chosen split and generate (or resume) them.

    With ``config.replan_from`` the specs are the source dataset's scenes and `scene_fn` is
    expected to read their observations from there (`apps.scenes.ReplanScene`); a scene
    function with a `check_source(manifest)` is handed the source's manifest first (it raises
    DatasetError when the source was made in a way it cannot go on from).
    """
    if config.replan_from:
        source = read_dataset(config.replan_from)
        check_source = getattr(scene_fn, "check_source", None)
        if callable(check_source):
            check_source(source.manifest)
        specs = source_scene_specs(source)[:config.scenes]  # None: all of them
        generation = {key: source.manifest.get(key) for key in
                      ("objects_dir", "split", "objects", "seed", "touches", "scenes_per_variant")}
        return _generate_into(config, specs, scene_fn, dict(generation, replanned_from=str(config.replan_from)))
    scenes = 100 if config.scenes is None else config.scenes
    if config.names:
        from vhgrasp.scene.objects import resolve_objects

        objects = resolve_objects(Path(config.objects) if config.objects else None, config.names)
    else:
        objects = select_objects(config.objects, config.split)
    if not objects:
        raise DatasetError(f"split {config.split!r} of {config.objects} has no objects; choose another --split "
                           "or --objects folder")
    specs = plan_scenes(objects, scenes, config.seed, config.objects, touches=config.touches,
                        scenes_per_variant=config.scenes_per_variant)
    split = "names" if config.names else config.split
    generation = {"objects_dir": config.objects, "split": split, "objects": objects, "seed": config.seed,
                  "touches": list(config.touches), "scenes_per_variant": config.scenes_per_variant}
    return _generate_into(config, specs, scene_fn, generation)


def _generate_into(config: GenerationConfig, specs: list[SceneSpec], scene_fn, generation: dict) -> int:
    out = Path(config.out)
    if (out / "manifest.json").exists():
        read_manifest(out)  # a resume with a broken manifest is refused before anything is written
    if out.is_dir():
        shard_files(out)  # and one with a folder (or a pipe) where a shard goes
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / "generate.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    try:
        summary = generate_dataset(out, specs, scene_fn, scenes_per_shard=config.scenes_per_shard,
                                   workers=config.workers, backend=config.backend, address=config.address,
                                   generation=generation, progress=config.progress)
    finally:
        log.removeHandler(handler)
        handler.close()
    print(summary)
    return 0
