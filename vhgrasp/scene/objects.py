"""Object sets for grasping: a procedural set and mesh folders described by `index.csv`.

Every object is a watertight triangle mesh in its object frame O (metres) in a stable
resting pose: the footprint's bounding box centred at x = y = 0, the lowest vertex at
z = 0, turned about z so that the footprint's minimum-area rectangle is axis aligned with
its long side along x (the convention of `../shared/objects/README.md`). With
`X_WO = resting_pose(obj)` the object therefore rests on the table top z = 0.

Two sources:

- The procedural set (always available, no files needed): sphere, ellipsoid, cylinder
  (the default soup-can-like object), box, two superquadrics (rounded box, pillow) and two
  composite "complex" shapes (a drill-like and a spray-bottle-like union, built with
  manifold3d booleans). Each is put into its most probable stable pose
  (`trimesh.poses.compute_stable_poses`). Training shapes of the kinds of paper Fig. 4
  that meshes rarely give (`TRAINING_SHAPE_NAMES`: small balls, flat boxes, thin handles)
  load the same way for the scorer's training data.
- A mesh folder in the format of `../shared/objects/`: `index.csv` (columns `name`,
  `file`, `category` required; others optional) next to the mesh files, which are
  already in their resting pose.

`ObjectLibrary.load(name, seed)` gives the canonical object for `seed=None`, and for an
integer seed a reproducible variant: a stable pose drawn among the likely ones (procedural
objects only), a rotation about z, and a uniform scale (see `RandomizationConfig`); or, with
`RandomizationConfig(orientation="any")`, a uniformly random rotation in 3D and a scale (the
paper's variation; such an object does not rest on the table by itself, so the station holds it).

`resolve_objects` checks the objects a command is given (`--names`: names, or an object list
such as configs/paper_kinds.csv, `names_from_csv`).

Physics: the mass properties of a mesh as a uniform solid (`mass_properties`), an `.obj` copy
of the mesh for Drake (`obj_path`; Drake's `Mesh` does not read `.ply`) and the pose resting on
the table (`resting_pose`); the Drake body with the object's real mass is
`vhgrasp.scene.object_bodies.add_object_to_plant`.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vhgrasp import paths
from vhgrasp.atomic import atomic_write_text
from vhgrasp.messages import abbreviate

# trimesh (about a second with its scipy) is imported where a mesh is built or read, so that
# listing the objects (`vhgrasp objects`, ObjectLibrary.names) imports numpy alone.
if TYPE_CHECKING:
    import trimesh


__all__ = [
    "CATEGORIES",
    "DEFAULT_OBJECT",
    "PROCEDURAL_NAMES",
    "REQUIRED_INDEX_COLUMNS",
    "SAME_PHYSICAL_OBJECT",
    "TRAINING_SHAPE_NAMES",
    "GraspObject",
    "check_mesh",
    "ObjectError",
    "ObjectLibrary",
    "RandomizationConfig",
    "mass_properties",
    "names_from_csv",
    "obj_path",
    "resolve_objects",
    "resting_pose",
]

CATEGORIES = ("ball", "cylinder", "box", "complex", "other")
REQUIRED_INDEX_COLUMNS = ("name", "file", "category")
DEFAULT_OBJECT = "cylinder"

# A mesh enclosing less than this is refused as having no volume (1 mm^3).
_MIN_VOLUME_M3 = 1e-9

# The sizes the station takes (metres, checked on every load). Largest extent: below 2 cm the
# fingers close past the object; above 40 cm it no longer fits the camera's region of
# interest (0.5 m above the table) and half the table's depth (0.8 m). Smallest extent:
# above 25 cm the open hand (palm 0.16 m, fingers ~0.1 m) cannot reach around it in any
# direction. Every mesh of ../shared/objects (largest 0.043-0.34 m, smallest <= 0.21 m) and
# every procedural object fits.
MIN_LARGEST_EXTENT_M = 0.02
MAX_LARGEST_EXTENT_M = 0.40
MAX_SMALLEST_EXTENT_M = 0.25


class ObjectError(ValueError):
    """A bad object: unknown name, unreadable or unusable mesh, malformed index.csv.

    The message names the object (or file) and says what is wrong.
    """


@dataclass(frozen=True)
class GraspObject:
    """One object ready for planning and simulation.

    Attributes:
        name: library name, e.g. "cylinder" or "cob-pringles".
        mesh: watertight triangle mesh in the object frame O (metres), in a stable
            resting pose: footprint centred at x = y = 0, lowest vertex at z = 0. Treat it
            as read-only (every `ObjectLibrary.load` returns a fresh copy).
        category: one of CATEGORIES (ball, cylinder, box, complex, other).
        source: "procedural" or the mesh file's path.
        seed: the seed of `ObjectLibrary.load` (None: canonical object).
        scale: uniform scale applied to the canonical mesh.
        yaw: rotation about z applied to the canonical resting pose (rad; 0 for "any").
        stable_pose_index: index into the object's stable poses, most probable first
            (procedural objects; 0 for folder meshes, whose pose is given, and for "any").
        orientation: how the variant was turned (`RandomizationConfig.orientation`): "stable"
            (it rests on the table as it is) or "any" (a random rotation; it must be held).
    """

    name: str
    mesh: trimesh.Trimesh = field(compare=False, repr=False)
    category: str
    source: str
    seed: int | None = None
    scale: float = 1.0
    yaw: float = 0.0
    stable_pose_index: int = 0
    orientation: str = "stable"

    @property
    def is_watertight(self) -> bool:
        return bool(self.mesh.is_watertight)

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned extents (x, y, z) of the mesh in O (m)."""
        return np.asarray(self.mesh.extents, dtype=float)


# How a seeded variant is turned (`RandomizationConfig.orientation`).
ORIENTATIONS = ("stable", "any")


@dataclass(frozen=True)
class RandomizationConfig:
    """How `ObjectLibrary.load(name, seed=int)` varies an object.

    Args:
        scale_range: a uniform scale is drawn from U[lo, hi].
        max_grasp_width_m: the scale is lowered where needed so that the object's
            smallest extent stays at most this, so that a hand whose fingers span about
            0.12 m can still close around it (never raises the scale above the draw).
        min_extent_m: the scale is raised where needed so that the largest extent stays
            at least this (tiny objects slip through the fingers).
        pose_probability_ratio: procedural objects draw a stable pose among those whose
            probability is at least this fraction of the most probable one (weighted by
            probability); this keeps rolling poses (a can on its side) out.
        orientation: "stable" (a stable pose as above, then a yaw) or "any" (a rotation drawn
            uniformly from SO(3), as the paper turns its objects; the mesh's lowest vertex is
            then put on the table top, a pose it need not rest in).
    """

    scale_range: tuple[float, float] = (0.8, 1.2)
    max_grasp_width_m: float = 0.10
    min_extent_m: float = 0.04
    pose_probability_ratio: float = 0.5
    orientation: str = "stable"

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATIONS:
            raise ValueError(f"RandomizationConfig.orientation must be one of {', '.join(ORIENTATIONS)}, "
                             f"got {self.orientation!r}")
        lo, hi = self.scale_range
        if not (0.0 < lo <= hi):
            raise ValueError(f"RandomizationConfig.scale_range must satisfy 0 < lo <= hi, got {self.scale_range}")
        if not (0.0 < self.min_extent_m < self.max_grasp_width_m):
            raise ValueError("RandomizationConfig: need 0 < min_extent_m < max_grasp_width_m")
        if not (0.0 < self.pose_probability_ratio <= 1.0):
            raise ValueError("RandomizationConfig.pose_probability_ratio must lie in (0, 1]")


# Same physical object from two sources (../shared/objects/README.md): kept together by
# ObjectLibrary.split so that no object is in both training and validation.
SAME_PHYSICAL_OBJECT: tuple[tuple[str, str], ...] = (
    ("cob-bakingsoda", "gag-ddg-kit_BakingSoda"),
    ("cob-bathdetergent", "gag-ddg-kit_BathDetergent"),
    ("cob-bluesaltcube", "gag-ddg-kit_BlueSaltCube"),
    ("cob-chocoicing", "gag-ddg-kit_ChocoIcing"),
    ("cob-herbsalt", "gag-ddg-kit_HerbSalt"),
    ("cob-hotpot", "gag-ddg-kit_HotPot"),
    ("cob-hotpot2", "gag-ddg-kit_HotPot2"),
    ("cob-instantsoup", "gag-ddg-kit_InstantSoup"),
    ("cob-knaeckebrot", "gag-ddg-kit_Knaeckebrot"),
    ("cob-orangemarmelade", "gag-ddg-kit_OrangeMarmelade"),
    ("cob-ruskwholemeal", "gag-ddg-kit_RuskWholemeal"),
    ("cob-sauerkraut", "gag-ddg-kit_SauerkrautSmall"),
    ("cob-sweetener", "gag-ddg-kit_Sweetener"),
    ("cob-tomatoherbsauce", "gag-ddg-kit_TomatoHerbSauce"),
    ("cob-yellowsaltcube", "gag-ddg-kit_YellowSaltCube"),
    ("cob-yellowsaltcylinder", "gag-ddg-kit_YellowSaltCylinderSmall"),
    ("ele-YcbMasterChefCan", "gag-ddg-ycb_002_master_chef_can"),
    ("ele-YcbCrackerBox", "gag-ddg-ycb_003_cracker_box"),
    ("rl-004_sugar_box", "gag-ddg-ycb_004_sugar_box"),
    ("ele-YcbPottedMeatCan", "gag-ddg-ycb_010_potted_meat_can"),
    ("ele-YcbBanana", "gag-ddg-ycb_011_banana"),
    ("ele-YcbFoamBrick", "gag-ddg-ycb_061_foam_brick"),
)


# --------------------------------------------------------------------------------------
# Procedural shapes (built in an arbitrary frame; the stable pose is applied afterwards)


def _superquadric(half_extents: tuple[float, float, float], e1: float, e2: float,
                  subdivisions: int = 3) -> trimesh.Trimesh:
    """Superellipsoid |x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1.

    Built by moving the vertices of an icosphere radially onto the surface (the implicit
    function is homogeneous along rays from the centre), so the result keeps the
    icosphere's closed, consistently oriented topology.
    """
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    d = np.asarray(sphere.vertices, dtype=float)
    a, b, c = half_extents
    xy = np.abs(d[:, 0] / a) ** (2.0 / e2) + np.abs(d[:, 1] / b) ** (2.0 / e2)
    f = xy ** (e2 / e1) + np.abs(d[:, 2] / c) ** (2.0 / e1)
    t = f ** (-e1 / 2.0)
    return trimesh.Trimesh(vertices=d * t[:, None], faces=sphere.faces, process=True)


def _cylinder_along(axis: str, radius: float, start: float, end: float,
                    offset: tuple[float, float, float], sections: int = 48) -> trimesh.Trimesh:
    """A cylinder whose axis is the world axis `axis`, spanning [start, end] on it."""
    import trimesh

    cyl = trimesh.creation.cylinder(radius=radius, height=end - start, sections=sections)
    centre = np.array(offset, dtype=float)
    if axis == "x":
        cyl.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
        centre[0] = 0.5 * (start + end)
    elif axis == "y":
        cyl.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
        centre[1] = 0.5 * (start + end)
    else:
        centre[2] = 0.5 * (start + end)
    cyl.apply_translation(centre)
    return cyl


def _box(extents: tuple[float, float, float], centre: tuple[float, float, float],
         tilt_about_y: float = 0.0) -> trimesh.Trimesh:
    import trimesh

    box = trimesh.creation.box(extents=extents)
    if tilt_about_y:
        box.apply_transform(trimesh.transformations.rotation_matrix(tilt_about_y, [0, 1, 0]))
    box.apply_translation(centre)
    return box


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    import trimesh

    return trimesh.boolean.union(parts, engine="manifold")


def _drill() -> trimesh.Trimesh:
    """A drill-like union: battery base, slightly tilted handle, motor body, chuck."""
    base = _box((0.075, 0.055, 0.028), (-0.015, 0.0, 0.014))
    handle = _box((0.036, 0.032, 0.11), (-0.02, 0.0, 0.075), tilt_about_y=-0.2)
    body = _cylinder_along("x", 0.03, -0.065, 0.085, (0.0, 0.0, 0.135))
    chuck = _cylinder_along("x", 0.014, 0.08, 0.12, (0.0, 0.0, 0.135))
    return _union([base, handle, body, chuck])


def _spray_bottle() -> trimesh.Trimesh:
    """A spray-bottle-like union: bottle, neck, trigger head with nozzle, trigger."""
    import trimesh

    bottle = _cylinder_along("z", 0.032, 0.0, 0.14, (0.0, 0.0, 0.0))
    shoulder = trimesh.creation.cone(radius=0.032, height=0.03, sections=48)
    shoulder.apply_translation([0.0, 0.0, 0.1395])
    neck = _cylinder_along("z", 0.013, 0.16, 0.175, (0.0, 0.0, 0.0))
    head = _box((0.065, 0.028, 0.035), (0.012, 0.0, 0.19))
    nozzle = _cylinder_along("x", 0.006, 0.04, 0.055, (0.0, 0.0, 0.195), sections=24)
    trigger = _box((0.012, 0.016, 0.04), (0.036, 0.0, 0.158), tilt_about_y=0.25)
    return _union([bottle, shoulder, neck, head, nozzle, trigger])


def _primitive(kind: str, **kwargs) -> trimesh.Trimesh:
    """`trimesh.creation.<kind>(**kwargs)`."""
    import trimesh

    return getattr(trimesh.creation, kind)(**kwargs)


def _facet_down_ellipsoid(semi_axes: tuple[float, float, float], subdivisions: int = 3) -> trimesh.Trimesh:
    """An ellipsoid (icosphere scaled by `semi_axes`) already in its resting pose.

    The icosphere is turned so that the centre of one icosahedron face points straight
    down: the subdivided face there is horizontal and centred under the centre of mass
    (for any semi-axes, since the scaling keeps both on the z axis). The most probable
    facet found by compute_stable_poses is instead an arbitrary one, whose edge can lie
    a few hundredths of a millimetre from the centre of mass; a ball dropped on such a
    facet kept rocking (24 mm/s after 1 s under lagged SAP), on this one it rests.
    """
    import trimesh

    icosahedron = trimesh.creation.icosahedron()
    down = icosahedron.triangles_center[0] / np.linalg.norm(icosahedron.triangles_center[0])
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    sphere.apply_transform(trimesh.geometry.align_vectors(down, [0.0, 0.0, -1.0]))
    sphere.apply_scale(semi_axes)
    return sphere


# Built in their resting pose: the stable-pose search is skipped for these. The sphere is
# only neutrally stable (its facets are all that hold it): dropped from 1 mm it still
# rocks at 2-3 mm/s after 1 s under lagged SAP, as a real ball would roll; the ellipsoid
# (flattest side down) rests.
_RESTS_AS_BUILT = frozenset({"sphere", "ellipsoid", "small_ball", "apple_ball"})

# name -> (category, builder). Sizes are hand-sized: largest extent 0.07..0.21 m.
_PROCEDURAL: dict[str, tuple[str, Callable[[], trimesh.Trimesh]]] = {
    "sphere": ("ball", lambda: _facet_down_ellipsoid((0.035, 0.035, 0.035))),
    "ellipsoid": ("ball", lambda: _facet_down_ellipsoid((0.045, 0.035, 0.03))),
    # Soup-can-like: r = 0.034 m, h = 0.10 m; stands on an end cap. 32 sections (flat-to-flat
    # radius 0.0338 m): the contact cost grows with the cap triangles touching the table, and
    # 64 sections settled at a ~30 % lower real-time rate for no visible gain.
    "cylinder": ("cylinder", lambda: _primitive("cylinder", radius=0.034, height=0.10, sections=32)),
    "box": ("box", lambda: _primitive("box", extents=(0.10, 0.06, 0.04))),
    "rounded_box": ("box", lambda: _superquadric((0.05, 0.035, 0.03), e1=0.25, e2=0.25)),
    "pillow": ("other", lambda: _superquadric((0.06, 0.045, 0.025), e1=0.8, e2=0.25)),
    "drill": ("complex", _drill),
    "spray_bottle": ("complex", _spray_bottle),
}
PROCEDURAL_NAMES: tuple[str, ...] = tuple(_PROCEDURAL)

# Training shapes: procedural objects of the kinds of paper Fig. 4 that the train split holds
# few of (balls of 5-8 cm, boxes lying flat 2-7 cm high, thin handles), for the scorer's
# training data (`vhgrasp generate --names`). They load like the set above but are not among
# `ObjectLibrary.names()`, so that the object-disjoint split, the evaluation's default objects
# and the scenes `vhgrasp generate --split` plans stay what they are.
_TRAINING_SHAPES: dict[str, tuple[str, Callable[[], trimesh.Trimesh]]] = {
    "small_ball": ("ball", lambda: _facet_down_ellipsoid((0.028, 0.028, 0.028))),  # a racquetball
    "apple_ball": ("ball", lambda: _facet_down_ellipsoid((0.038, 0.036, 0.033))),
    "flat_box": ("box", lambda: _primitive("box", extents=(0.11, 0.075, 0.032))),  # a jello box lying flat
    "thin_box": ("box", lambda: _primitive("box", extents=(0.11, 0.08, 0.022))),  # a candy tin
    "flat_rounded_box": ("box", lambda: _superquadric((0.06, 0.042, 0.018), e1=0.2, e2=0.2)),
    "wide_flat_box": ("box", lambda: _primitive("box", extents=(0.26, 0.18, 0.065))),  # a cereal box lying flat
    "handle": ("cylinder", lambda: _primitive("cylinder", radius=0.014, height=0.20, sections=32)),
    "flat_bar": ("other", lambda: _primitive("box", extents=(0.20, 0.035, 0.025))),
}
TRAINING_SHAPE_NAMES: tuple[str, ...] = tuple(_TRAINING_SHAPES)
_PROCEDURAL.update(_TRAINING_SHAPES)


def _centre_on_table(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Translate in place: footprint bounding box centred at x = y = 0, lowest z = 0."""
    lo, hi = mesh.bounds
    mesh.apply_translation([-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]])
    return mesh


def _align_footprint(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Rotate in place about z so that the footprint's min-area rectangle is axis aligned,
    long side along x; then centre on the table."""
    import trimesh

    hull_xy = np.asarray(mesh.convex_hull.vertices)[:, :2]
    to_obb, rect = trimesh.bounds.oriented_bounds_2D(hull_xy)
    angle = math.atan2(to_obb[1, 0], to_obb[0, 0])
    if rect[1] > rect[0]:
        angle += math.pi / 2
    mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1]))
    return _centre_on_table(mesh)


@dataclass(frozen=True)
class _StablePoses:
    transforms: np.ndarray  # (n, 4, 4), most probable first
    probabilities: np.ndarray  # (n,)


@functools.lru_cache(maxsize=None)
def _procedural_base(name: str) -> tuple[trimesh.Trimesh, _StablePoses]:
    """The built mesh (arbitrary frame) and its stable poses; cached because the
    booleans and the stable-pose computation are the slow part."""
    import trimesh

    _, build = _PROCEDURAL[name]
    mesh = build()
    if not mesh.is_watertight or mesh.volume <= _MIN_VOLUME_M3:
        raise ObjectError(f"procedural object {name!r}: construction gave a non-watertight "
                          "or empty mesh (a bug in vhgrasp.scene.objects)")
    if name in _RESTS_AS_BUILT:
        return mesh, _StablePoses(np.eye(4)[None], np.ones(1))
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh)
    order = np.argsort(-np.asarray(probabilities), kind="stable")
    return mesh, _StablePoses(np.asarray(transforms)[order], np.asarray(probabilities)[order])


@functools.lru_cache(maxsize=None)
def _procedural_in_pose(name: str, pose_index: int) -> trimesh.Trimesh:
    mesh, poses = _procedural_base(name)
    posed = mesh.copy()
    posed.apply_transform(poses.transforms[pose_index])
    return _align_footprint(posed)


# --------------------------------------------------------------------------------------
# Mesh files


def _read_mesh_file(path: Path) -> trimesh.Trimesh:
    """Load and validate one mesh file; raise ObjectError naming the path and the reason."""
    from vhgrasp.input_files import file_kind

    kind = file_kind(path)
    if kind is None:
        raise ObjectError(f"{path}: mesh file not found; check the file column of index.csv")
    if kind != "a file":
        raise ObjectError(f"{path} is {kind}, not a mesh file; give a PLY or OBJ file in index.csv")
    stat = path.stat()
    if stat.st_size == 0:
        raise ObjectError(f"{path}: file is empty (0 bytes), not a mesh; repair or re-export the mesh")
    return _read_mesh_cached(str(path), stat.st_mtime_ns, stat.st_size).copy()


@functools.lru_cache(maxsize=64)
def _read_mesh_cached(path_str: str, mtime_ns: int, size: int) -> trimesh.Trimesh:
    import trimesh

    path = Path(path_str)
    try:
        # Unprocessed first: processing drops non-finite vertices without a word, and a mesh
        # with a NaN vertex is broken, not smaller.
        loaded = trimesh.load(path_str, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unparseable input
        raise ObjectError(f"{path}: not a readable mesh ({type(exc).__name__}: {str(exc)[:100]}); "
                          "repair or re-export the mesh") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise ObjectError(f"{path}: not a triangle mesh (trimesh gave {type(loaded).__name__}); "
                          "export the object as one triangle mesh (PLY or OBJ)")
    # The file's numbers, ahead of any computation on them; its size once it is scaled.
    check_mesh(np.asarray(loaded.vertices), np.asarray(loaded.faces), str(path), size=False)
    loaded.process()
    _check_volume(loaded, str(path))
    return _centre_on_table(loaded)


# Coordinates beyond this (m) are no object's on a table: a mesh in other units or broken
# numbers. Checked on the file's numbers ahead of any computation on them (1e30 squared
# overflows the volume and the inertia to inf).
MAX_COORDINATE_M = 100.0


def check_mesh(vertices: np.ndarray, faces: np.ndarray, label: str, size: bool = True) -> None:
    """The one check of an object's mesh: ObjectError naming `label` (its file) and the first
    fault: no triangles, a face of vertices that do not exist, NaN or infinite coordinates,
    coordinates out of range, and with `size` a size the hand and the table cannot take (the
    limits above). Run on a file's numbers before trimesh processes them (`size=False`: a
    seeded load scales them first) and on every object a load returns."""
    repair = "repair or re-export the mesh"
    if len(faces) == 0 or len(vertices) == 0:
        raise ObjectError(f"{label}: mesh is empty (no triangles); {repair}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
        raise ObjectError(f"{label}: faces of shape {faces.shape} ({faces.dtype}), not triangles of vertex indices; "
                          f"{repair}")
    outside = (faces < 0) | (faces >= len(vertices))
    if outside.any():
        face = int(np.flatnonzero(outside.any(axis=1))[0])
        vertex = int(faces[face][outside[face]][0])
        raise ObjectError(f"{label}: {int(outside.any(axis=1).sum())} faces name vertices that do not exist (the "
                          f"first: face {face} names vertex {vertex} of 0..{len(vertices) - 1}); {repair}")
    used = np.asarray(vertices, dtype=float)[np.unique(faces)]
    finite = np.isfinite(used).all(axis=1)
    if not finite.all():
        raise ObjectError(f"{label}: {int((~finite).sum())} of {len(finite)} vertices are NaN or infinite "
                          f"(the first: vertex {int(np.unique(faces)[np.flatnonzero(~finite)[0]])}); {repair}")
    largest = float(np.abs(used).max())
    if largest > MAX_COORDINATE_M:
        raise ObjectError(f"{label}: coordinates up to {largest:.3g} m, beyond {MAX_COORDINATE_M:g} m: not an object "
                          "in metres (a mesh in millimetres is 1000 times too large); scale it to metres or "
                          f"{repair}")
    if size:
        _check_extents(used.max(axis=0) - used.min(axis=0), label)


def _check_size(mesh: trimesh.Trimesh, label: str) -> None:
    """`check_mesh` of a loaded (and scaled) object."""
    check_mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), label)


def _check_extents(extents: np.ndarray, label: str) -> None:
    """Refuse objects the hand and the table cannot take (the limits above), naming the size."""
    size = " x ".join(f"{e:.3g}" for e in extents) + " m"
    largest, smallest = float(extents.max()), float(extents.min())
    if largest > MAX_LARGEST_EXTENT_M:
        raise ObjectError(f"{label}: {size}, larger than the station takes (at most {MAX_LARGEST_EXTENT_M} m across); "
                          "check the mesh's units (metres, not millimetres)")
    if largest < MIN_LARGEST_EXTENT_M:
        raise ObjectError(f"{label}: {size}, smaller than the hand can hold (at least {MIN_LARGEST_EXTENT_M} m "
                          "across); check the mesh's units (metres)")
    if smallest > MAX_SMALLEST_EXTENT_M:
        raise ObjectError(f"{label}: {size}, too wide for the hand in every direction (smallest extent at most "
                          f"{MAX_SMALLEST_EXTENT_M} m); scale the mesh down or choose another object")


def _check_volume(mesh: trimesh.Trimesh, label: str) -> None:
    """Refuse meshes without a volume; warn about (and accept) open surfaces."""
    extents = np.asarray(mesh.extents, dtype=float)
    if np.min(extents) <= 0.0:
        raise ObjectError(f"{label}: mesh has no volume (flat: extents {np.round(extents, 6).tolist()} m); repair or "
                          "re-export the mesh")
    if mesh.is_watertight:
        volume = float(mesh.volume)
        if volume < 0.0:
            raise ObjectError(f"{label}: mesh encloses a negative volume ({volume:.3g} m^3): its faces "
                              "are wound inwards; fix the winding (trimesh.repair.fix_inversion)")
        if volume < _MIN_VOLUME_M3:
            raise ObjectError(f"{label}: mesh has no volume ({volume:.3g} m^3 < {_MIN_VOLUME_M3:g} m^3); repair or "
                              "re-export the mesh")
        return
    try:
        hull_volume = float(mesh.convex_hull.volume)
    except Exception:  # qhull fails on coplanar points
        hull_volume = 0.0
    if hull_volume < _MIN_VOLUME_M3:
        raise ObjectError(f"{label}: mesh has no volume (open surface whose convex hull encloses "
                          f"{hull_volume:.3g} m^3); repair or re-export the mesh")
    warnings.warn(f"{label}: mesh is not watertight; it is accepted with point contact only "
                  "(on its convex hull) and mass properties of its convex hull", stacklevel=3)


@dataclass(frozen=True)
class _IndexEntry:
    name: str
    path: Path
    category: str
    row: dict


def _csv_rows(path: Path, what: str) -> tuple[list[str], list[dict]]:
    """(header, rows) of a user's CSV (index.csv, an object list), read as every text file a
    user hands in (`vhgrasp.input_files.read_text`: a regular UTF-8 file of a bounded size);
    ObjectError naming the file and the fault otherwise."""
    from vhgrasp.input_files import read_text

    text = read_text(path, what, ObjectError)
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = [column.strip() for column in (reader.fieldnames or [])]
        return header, list(reader)
    except csv.Error as error:
        label = f"{what} {path}" if what else str(path)
        raise ObjectError(f"{label} is not a readable CSV ({abbreviate(str(error))}); fix it") from None


def _read_index(index_csv: Path) -> dict[str, _IndexEntry]:
    from vhgrasp.input_files import file_kind

    if file_kind(index_csv) is None:
        raise ObjectError(f"{index_csv}: index.csv not found (a mesh folder needs index.csv with "
                          f"columns {', '.join(REQUIRED_INDEX_COLUMNS)}); give a folder with one")
    header, rows = _csv_rows(index_csv, "")
    missing = [column for column in REQUIRED_INDEX_COLUMNS if column not in header]
    if missing:
        raise ObjectError(f"{index_csv}: missing required column(s) {', '.join(missing)} "
                          f"(found: {abbreviate(', '.join(header) or 'no header')}); add them")
    entries: dict[str, _IndexEntry] = {}
    for line_number, raw in enumerate(rows, start=2):
        row = {(k or "").strip(): (v if isinstance(v, str) else "").strip() for k, v in raw.items() if k is not None}
        name, file, category = row["name"], row["file"], row["category"]
        if not name or not file:
            raise ObjectError(f"{index_csv}:{line_number}: empty name or file; fill in both")
        if category not in CATEGORIES:
            raise ObjectError(f"{index_csv}:{line_number}: object {abbreviate(name)} has category "
                              f"{abbreviate(category)}; use one of {', '.join(CATEGORIES)}")
        if name in entries or name in _PROCEDURAL:
            raise ObjectError(f"{index_csv}:{line_number}: duplicate object name {abbreviate(name)}; rename one")
        entries[name] = _IndexEntry(name, index_csv.parent / file, category, row)
    return entries


# --------------------------------------------------------------------------------------
# The library


class ObjectLibrary:
    """The procedural objects, plus the objects of a mesh folder (index.csv) if given.

    Args:
        objects_dir: a folder holding index.csv and the mesh files it names (the format
            of ../shared/objects); None: procedural objects only. The index is read here;
            mesh files are read and validated on `load`.
        randomization: how seeded loads vary the objects.
    """

    def __init__(self, objects_dir: Path | str | None = None, *,
                 randomization: RandomizationConfig = RandomizationConfig()):
        self.objects_dir = Path(objects_dir) if objects_dir is not None else None
        self.randomization = randomization
        self._entries: dict[str, _IndexEntry] = {}
        if self.objects_dir is not None:
            if not self.objects_dir.is_dir():
                raise ObjectError(f"{self.objects_dir}: object folder not found; give a folder with index.csv (the "
                                  "format of ../shared/objects)")
            self._entries = _read_index(self.objects_dir / "index.csv")

    def names(self) -> list[str]:
        """Procedural names first (in their fixed order), then the folder's, as in index.csv.

        The training shapes (TRAINING_SHAPE_NAMES) load too but are not listed here."""
        return list(PROCEDURAL_NAMES) + list(self._entries)

    def category(self, name: str) -> str:
        if name in _PROCEDURAL:
            return _PROCEDURAL[name][0]
        if name in self._entries:
            return self._entries[name].category
        raise self._unknown(name)

    def index_row(self, name: str) -> dict:
        """The index.csv row of a folder object (all its columns, as strings)."""
        if name not in self._entries:
            raise self._unknown(name)
        return dict(self._entries[name].row)

    def load(self, name: str, seed: int | None = None) -> GraspObject:
        """The object `name`; `seed=None` canonical, an int a reproducible random variant.

        A variant draws, from `np.random.default_rng(seed)` in this order: a stable pose
        (procedural objects: among those with probability >= pose_probability_ratio x the
        most probable, weighted by probability), a yaw in [0, 2 pi), and a scale from
        scale_range, clamped so the smallest extent stays <= max_grasp_width_m and the
        largest >= min_extent_m. With orientation "any" the draws are a rotation uniform in
        SO(3) (`scipy.spatial.transform.Rotation.random`), applied to the canonical mesh, then
        the scale, clamped likewise on the turned mesh's extents.
        """
        import trimesh

        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ObjectError(f"object {name!r}: seed must be an int or None, got {seed!r}")
        if name in _PROCEDURAL:
            category, source = _PROCEDURAL[name][0], "procedural"
        elif name in self._entries:
            entry = self._entries[name]
            category, source = entry.category, str(entry.path)
        else:
            raise self._unknown(name)

        if seed is None:
            mesh = self._canonical_mesh(name, 0)
            _check_size(mesh, source if source != "procedural" else f"object {name!r}")
            return GraspObject(name=name, mesh=mesh, category=category, source=source)

        rng = np.random.default_rng(int(seed))
        label = source if source != "procedural" else f"object {name!r}"
        if self.randomization.orientation == "any":
            from scipy.spatial.transform import Rotation

            mesh = self._canonical_mesh(name, 0)
            turn = np.eye(4)
            turn[:3, :3] = Rotation.random(rng=rng).as_matrix()
            mesh.apply_transform(turn)
            scale = self._clamped_scale(float(rng.uniform(*self.randomization.scale_range)), mesh)
            mesh.apply_scale(scale)
            _centre_on_table(mesh)
            _check_size(mesh, f"{label} (seed {int(seed)}, any orientation, scale {scale:.3g})")
            return GraspObject(name=name, mesh=mesh, category=category, source=source, seed=int(seed),
                               scale=scale, orientation="any")
        pose_index = 0
        if name in _PROCEDURAL:
            _, poses = _procedural_base(name)
            p = poses.probabilities
            candidates = np.flatnonzero(p >= self.randomization.pose_probability_ratio * p[0])
            weights = p[candidates] / p[candidates].sum()
            pose_index = int(rng.choice(candidates, p=weights))
        mesh = self._canonical_mesh(name, pose_index)
        yaw = float(rng.uniform(0.0, 2.0 * math.pi))
        scale = self._clamped_scale(float(rng.uniform(*self.randomization.scale_range)), mesh)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(yaw, [0, 0, 1]))
        mesh.apply_scale(scale)
        _centre_on_table(mesh)
        _check_size(mesh, f"{label} (seed {int(seed)}, scale {scale:.3g})")
        return GraspObject(name=name, mesh=mesh, category=category, source=source, seed=int(seed),
                           scale=scale, yaw=yaw, stable_pose_index=pose_index)

    def split(self, validation_fraction: float = 0.2, seed: int = 0,
              names: list[str] | None = None) -> tuple[list[str], list[str]]:
        """An object-disjoint (train, validation) split of `names` (default: all).

        Meshes of the same physical object (SAME_PHYSICAL_OBJECT) stay on one side. Per
        category, round(validation_fraction x groups) groups (at least one where a
        category has two or more) go to validation, chosen with `seed`. Both lists keep
        the order of `names`.
        """
        if not 0.0 <= validation_fraction < 1.0:
            raise ObjectError(f"split: validation_fraction must lie in [0, 1), got {validation_fraction}")
        names = self.names() if names is None else list(names)
        for name in names:
            self.category(name)  # raises for unknown names
        partner = {}
        for a, b in SAME_PHYSICAL_OBJECT:
            partner[a], partner[b] = a, a
        group_of = {name: partner.get(name, name) for name in names}
        groups_by_category: dict[str, list[str]] = {}
        for name in names:
            group = group_of[name]
            members = groups_by_category.setdefault(self.category(name), [])
            if group not in members:
                members.append(group)
        rng = np.random.default_rng(seed)
        validation_groups: set[str] = set()
        for category in sorted(groups_by_category):
            groups = sorted(groups_by_category[category])
            count = int(round(validation_fraction * len(groups)))
            if validation_fraction > 0 and count == 0 and len(groups) >= 2:
                count = 1
            chosen = rng.permutation(len(groups))[:count]
            validation_groups.update(groups[i] for i in chosen)
        train = [n for n in names if group_of[n] not in validation_groups]
        validation = [n for n in names if group_of[n] in validation_groups]
        return train, validation

    def _canonical_mesh(self, name: str, pose_index: int) -> trimesh.Trimesh:
        if name in _PROCEDURAL:
            return _procedural_in_pose(name, pose_index).copy()
        return _read_mesh_file(self._entries[name].path)

    def _clamped_scale(self, scale: float, mesh: trimesh.Trimesh) -> float:
        extents = np.asarray(mesh.extents, dtype=float)
        scale = min(scale, self.randomization.max_grasp_width_m / float(extents.min()))
        return max(scale, self.randomization.min_extent_m / float(extents.max()))

    def _unknown(self, name: str) -> ObjectError:
        available = self.names()
        shown = ", ".join(available[:12]) + (f", ... ({len(available)} in all)" if len(available) > 12 else "")
        listing = "`vhgrasp objects`" + (f" --objects {self.objects_dir}" if self.objects_dir is not None else "")
        return ObjectError(f"unknown object {abbreviate(name)} in {self.objects_dir or 'the procedural set'}; use one "
                           f"that {listing} lists ({shown})")


# --------------------------------------------------------------------------------------
# Object lists: the objects a command runs on (`vhgrasp generate --names`, `vhgrasp evaluate`)


def names_from_csv(path: Path) -> list[str]:
    """The `name` column of an object list (e.g. configs/paper_kinds.csv), in order."""
    from vhgrasp.input_files import file_kind

    if file_kind(path) is None:
        raise ObjectError(f"--names {path}: no such object list (a CSV with a 'name' column); check the path")
    header, rows = _csv_rows(Path(path), "--names")
    if "name" not in header:
        raise ObjectError(f"--names {path} has no 'name' column (columns: {abbreviate(header)}); add one")
    names = [row["name"].strip() for row in rows if isinstance(row.get("name"), str) and row["name"].strip()]
    if not names:
        raise ObjectError(f"--names {path} lists no objects; add their names under 'name'")
    return names


def resolve_objects(objects_dir: Path | None, names: str | Sequence[str] | None) -> list[str]:
    """The objects to run on: `names` (checked; comma-separated text or a sequence of
    names, either also one CSV with a 'name' column) or every mesh of the folder; each must
    load."""
    library = ObjectLibrary(objects_dir)
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = list(names or ())
    if len(names) == 1 and names[0].endswith(".csv"):
        chosen = names_from_csv(Path(names[0]))
    elif names:
        chosen = names
    elif objects_dir is not None:
        chosen = [n for n in library.names() if n not in PROCEDURAL_NAMES]
        if not chosen:
            raise ObjectError(f"{objects_dir}/index.csv lists no objects; give a folder with meshes")
    else:
        chosen = list(PROCEDURAL_NAMES)
    usable, broken = [], []
    for name in chosen:
        try:
            library.load(name)
            usable.append(name)
        except ObjectError as error:
            broken.append(str(error))
    if broken and len(chosen) == 1:
        raise ObjectError(broken[0])  # the object's own message: its file, the fault and the remedy
    if not usable:
        where = objects_dir if objects_dir is not None else "the procedural set"
        raise ObjectError(f"none of the {len(chosen)} objects in {where} loads, the first: {broken[0]}")
    if broken:
        raise ObjectError(f"{len(broken)} of the {len(chosen)} objects do not load, the first: {broken[0]}; drop "
                          "them from --names")
    return usable


# --------------------------------------------------------------------------------------
# Physics


def mass_properties(mesh: trimesh.Trimesh, density: float = 500.0) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass p_OBcm (3,) and rotational inertia about the centre of mass,
    expressed in O (3x3, kg m^2), of a solid of uniform `density` (kg/m^3) bounded by `mesh`.

    An open (non-watertight) surface bounds no volume; its convex hull is used instead.
    """
    import trimesh

    if not (np.isfinite(density) and density > 0.0):
        raise ObjectError(f"mass_properties: density must be positive, got {density}")
    if mesh is None or len(mesh.faces) == 0:
        raise ObjectError("mass_properties: mesh is empty (no triangles)")
    # errstate: trimesh divides by the volume, which is zero for flat input (refused below).
    with np.errstate(divide="ignore", invalid="ignore"):
        try:
            solid = mesh if mesh.is_watertight else mesh.convex_hull
        except Exception as exc:  # qhull fails on flat point sets
            raise ObjectError(f"mass_properties: open mesh without volume (its convex hull fails: {exc})") from exc
        props = trimesh.triangles.mass_properties(solid.triangles, density=density)
    mass = float(props.mass)
    if not (np.isfinite(mass) and mass > 0.0):
        raise ObjectError(f"mass_properties: mesh encloses no positive volume (volume {float(props.volume):.3g} "
                          "m^3); is it flat or wound inwards?")
    inertia = np.asarray(props.inertia, dtype=float)
    return mass, np.asarray(props.center_mass, dtype=float), 0.5 * (inertia + inertia.T)


def _mesh_digest(mesh: trimesh.Trimesh) -> str:
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()[:20]


def obj_path(obj: GraspObject) -> Path:
    """The object's mesh as an .obj file in `paths.cache_dir()/meshes` (Drake's Mesh reads
    .obj, not .ply). The name carries a hash of the vertices and faces, so a file is
    written once per distinct mesh and reused (with vertex normals: Drake's VTK renderer
    refuses an OBJ without them); writing goes through a temporary file and
    os.replace, so a concurrent reader never sees half a file."""
    import trimesh

    folder = paths.cache_dir() / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    safe_name = re.sub(r"[^A-Za-z0-9_.-]+", "_", obj.name)[:60] or "object"
    target = folder / f"{safe_name}-{_mesh_digest(obj.mesh)}.obj"
    if target.is_file():
        return target
    text = trimesh.exchange.obj.export_obj(obj.mesh, include_normals=True, include_color=False,
                                           include_texture=False, digits=9)
    return atomic_write_text(target, text)


def resting_pose(obj: GraspObject, xy: tuple[float, float] = (0.0, 0.0), yaw: float = 0.0,
                 clearance: float = 0.001):
    """X_WO placing the object in its stable pose on the table top z = 0, `clearance` (m)
    above it, turned by `yaw` (rad) about the vertical and centred at `xy` (m)."""
    from pydrake.math import RigidTransform, RotationMatrix

    if len(xy) != 2:
        raise ObjectError(f"resting_pose({obj.name!r}): xy must be two numbers, got {xy!r}")
    lowest_z = float(obj.mesh.bounds[0, 2])
    return RigidTransform(RotationMatrix.MakeZRotation(float(yaw)),
                          [float(xy[0]), float(xy[1]), float(clearance) - lowest_z])
