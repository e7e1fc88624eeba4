"""Tests for vhgrasp.scene.objects: procedural set, mesh folders, mass properties, Drake bodies."""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from systems.settling import drop_on_table
from vhgrasp import paths
from vhgrasp.scene.object_bodies import add_object_to_plant
from vhgrasp.scene.objects import (
    CATEGORIES,
    DEFAULT_OBJECT,
    PROCEDURAL_NAMES,
    TRAINING_SHAPE_NAMES,
    SAME_PHYSICAL_OBJECT,
    GraspObject,
    ObjectError,
    ObjectLibrary,
    RandomizationConfig,
    mass_properties,
    obj_path,
    resting_pose,
)

SHARED = paths.shared_objects_dir()
needs_shared = pytest.mark.skipif(SHARED is None, reason="../shared/objects is absent")
# A small real mesh (124 faces, metric) that settles fast; any watertight one would do.
SHARED_MESH_NAME = "cob-pringles"


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Keep each test's .obj files out of the repository cache."""
    monkeypatch.setenv("VHGRASP_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return ObjectLibrary()


def write_folder(folder: Path, meshes: dict[str, trimesh.Trimesh | bytes | str],
                 categories: dict[str, str] | None = None,
                 columns: tuple[str, ...] = ("name", "file", "category")) -> Path:
    """A mesh folder in the index.csv format; values are meshes (written as binary PLY) or
    raw file contents."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "index.csv", "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(columns)
        for name, content in meshes.items():
            file = f"{name}.ply"
            if isinstance(content, trimesh.Trimesh):
                content.export(folder / file)
            elif isinstance(content, bytes):
                (folder / file).write_bytes(content)
            else:
                (folder / file).write_text(content)
            values = {"name": name, "file": file, "category": (categories or {}).get(name, "other")}
            writer.writerow([values.get(column, "") for column in columns])
    return folder


# --------------------------------------------------------------------------------------
# Procedural set


def test_names_start_with_the_procedural_set(library):
    assert library.names() == list(PROCEDURAL_NAMES)
    assert DEFAULT_OBJECT in library.names()
    assert {"sphere", "ellipsoid", "cylinder", "box", "drill", "spray_bottle"} <= set(PROCEDURAL_NAMES)


@pytest.mark.parametrize("name", PROCEDURAL_NAMES)
def test_procedural_object_is_a_hand_sized_solid_resting_on_the_table(library, name):
    obj = library.load(name)
    assert obj.name == name and obj.source == "procedural" and obj.category in CATEGORIES
    mesh = obj.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 1e-5  # > 10 cm^3
    assert 0.06 <= mesh.extents.max() <= 0.22
    assert mesh.extents.min() >= 0.03
    lo, hi = mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(0.5 * (lo[:2] + hi[:2]), 0.0, atol=1e-12)
    # Footprint long side along x (the folder convention).
    assert mesh.extents[0] >= mesh.extents[1] - 1e-9
    # A stable resting pose: the centre of mass projects inside the support polygon.
    support = mesh.vertices[mesh.vertices[:, 2] < 1e-6][:, :2]
    assert len(support) >= 3
    assert Delaunay(support).find_simplex(mesh.center_mass[:2]) >= 0


@pytest.mark.parametrize("name", TRAINING_SHAPE_NAMES)
def test_training_shapes_are_small_or_flat_solids_resting_on_the_table(library, name):
    obj = library.load(name)
    assert obj.source == "procedural" and obj.category in CATEGORIES
    assert obj.mesh.is_watertight and obj.mesh.is_winding_consistent
    lo, hi = obj.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    # The kinds the train split rarely holds: at most 8.5 cm across, or at most 7 cm high lying flat.
    assert obj.extents.max() <= 0.085 or obj.extents[2] <= 0.07
    varied = library.load(name, seed=5)
    assert varied.extents[2] <= max(0.09, 1.25 * obj.extents[2])  # a flat shape stays flat
    support = obj.mesh.vertices[obj.mesh.vertices[:, 2] < 1e-6][:, :2]
    assert len(support) >= 3 and Delaunay(support).find_simplex(obj.mesh.center_mass[:2]) >= 0


def test_training_shapes_stay_out_of_the_names_and_the_split(library):
    assert set(TRAINING_SHAPE_NAMES).isdisjoint(library.names())
    assert set(TRAINING_SHAPE_NAMES).isdisjoint(PROCEDURAL_NAMES)
    train, validation = library.split(0.2, seed=0)
    assert set(TRAINING_SHAPE_NAMES).isdisjoint(train + validation)


def test_composite_shapes_are_single_closed_bodies(library):
    for name in ("drill", "spray_bottle"):
        obj = library.load(name)
        assert obj.category == "complex"
        assert len(obj.mesh.split(only_watertight=False)) == 1
        # A union, not a convex blob: clearly less volume than its convex hull.
        assert obj.mesh.volume < 0.9 * obj.mesh.convex_hull.volume


def test_default_object_is_an_upright_soup_can(library):
    can = library.load(DEFAULT_OBJECT)
    ex, ey, ez = can.extents
    assert can.category == "cylinder"
    assert 0.066 <= ex <= 0.070 and 0.066 <= ey <= 0.070
    assert ez == pytest.approx(0.10, abs=1e-6)


def test_loads_return_independent_copies(library):
    first = library.load("box")
    first.mesh.apply_translation([1.0, 0.0, 0.0])
    assert library.load("box").mesh.bounds[0, 0] == pytest.approx(-0.05)


# --------------------------------------------------------------------------------------
# Seeds


@pytest.mark.parametrize("name", ["cylinder", "drill", "ellipsoid"])
def test_same_seed_same_object_other_seed_other_object(library, name):
    a, b, c = library.load(name, seed=11), library.load(name, seed=11), library.load(name, seed=12)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert (a.scale, a.yaw, a.stable_pose_index) == (b.scale, b.yaw, b.stable_pose_index)
    assert a.seed == 11 and a == b and a != c
    assert not np.allclose(a.mesh.vertices, c.mesh.vertices)


def test_seeded_variants_scale_rotate_and_stay_on_the_table(library):
    canonical = library.load("box")
    lo_scale, hi_scale = RandomizationConfig().scale_range
    scales = []
    for seed in range(20):
        obj = library.load("box", seed=seed)
        scales.append(obj.scale)
        assert lo_scale <= obj.scale <= hi_scale
        assert obj.mesh.volume == pytest.approx(canonical.mesh.volume * obj.scale**3, rel=1e-9)
        assert obj.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(obj.mesh.bounds.mean(axis=0)[:2], 0.0, atol=1e-12)
        assert obj.mesh.is_watertight
    assert max(scales) - min(scales) > 0.2  # really random, not a constant


def test_seeded_stable_pose_avoids_rolling_poses(library):
    # A can may stand on either end cap, never lie (and roll) on its side.
    for seed in range(10):
        can = library.load("cylinder", seed=seed)
        assert can.extents[2] == pytest.approx(0.10 * can.scale, rel=1e-6)


def test_seeded_scale_keeps_a_large_object_graspable(tmp_path):
    big = trimesh.creation.box(extents=(0.3, 0.2, 0.15))
    big.apply_translation([0, 0, 0.075])
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"crate": big}, {"crate": "box"}))
    params = RandomizationConfig()
    for seed in range(10):
        obj = lib.load("crate", seed=seed)
        assert obj.extents.min() <= params.max_grasp_width_m + 1e-9


def test_any_orientation_turns_variants_in_3d_and_keeps_the_stable_draws_apart():
    """orientation "any": reproducible, a turn that leaves the vertical (the can's axis tilts,
    which a yaw never does), on the table and of the drawn scale; the "stable" draws of the
    same seeds are what they are without it."""
    stable, turned = ObjectLibrary(), ObjectLibrary(randomization=RandomizationConfig(orientation="any"))
    canonical = stable.load("cylinder")
    tilts = []
    for seed in range(12):
        a, b = turned.load("cylinder", seed=seed), turned.load("cylinder", seed=seed)
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
        assert a.orientation == "any" and a.yaw == 0.0
        assert a.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
        assert a.mesh.volume == pytest.approx(canonical.mesh.volume * a.scale**3, rel=1e-9)
        # The turn itself: the rigid fit of the scaled canonical mesh onto the variant's.
        X, _, cost = trimesh.registration.procrustes(canonical.mesh.vertices * a.scale, a.mesh.vertices,
                                                     reflection=False, scale=False, return_cost=True)
        assert cost < 1e-12
        tilts.append(math.degrees(math.acos(np.clip(X[2, 2], -1.0, 1.0))))  # the can's axis off the vertical
        assert stable.load("cylinder", seed=seed) == ObjectLibrary().load("cylinder", seed=seed)
        assert stable.load("cylinder", seed=seed).orientation == "stable"
    # Uniform in SO(3): the axis is within 20 degrees of either vertical with probability 6 %.
    assert sum(20.0 < t < 160.0 for t in tilts) >= 10


def test_an_unknown_orientation_is_refused():
    with pytest.raises(ValueError, match="orientation must be one of stable, any"):
        RandomizationConfig(orientation="upside-down")


def test_bad_seed_is_refused(library):
    with pytest.raises(ObjectError, match="seed"):
        library.load("box", seed=1.5)


# --------------------------------------------------------------------------------------
# Mass properties


def test_mass_properties_of_a_box_match_the_analytic_values():
    a, b, c, density = 0.10, 0.06, 0.04, 700.0
    box = trimesh.creation.box(extents=(a, b, c))
    rotation = trimesh.transformations.rotation_matrix(0.7, [0, 0, 1])
    box.apply_transform(rotation)
    box.apply_translation([0.3, -0.2, 0.02])
    mass, com, inertia = mass_properties(box, density)
    expected_mass = density * a * b * c
    assert mass == pytest.approx(expected_mass, rel=1e-9)
    np.testing.assert_allclose(com, [0.3, -0.2, 0.02], atol=1e-12)
    I_box = expected_mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    R = rotation[:3, :3]
    np.testing.assert_allclose(inertia, R @ I_box @ R.T, rtol=0, atol=1e-3 * I_box.max())


def test_mass_properties_of_a_sphere_match_the_analytic_values():
    radius, density = 0.05, 500.0
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    mass, com, inertia = mass_properties(sphere, density)
    expected_mass = density * 4.0 / 3.0 * math.pi * radius**3
    assert mass == pytest.approx(expected_mass, rel=0.01)
    np.testing.assert_allclose(com, 0.0, atol=1e-9)
    np.testing.assert_allclose(inertia, 0.4 * expected_mass * radius**2 * np.eye(3), rtol=0,
                               atol=0.02 * 0.4 * expected_mass * radius**2)


def test_mass_properties_refuse_bad_density_and_flat_meshes():
    with pytest.raises(ObjectError, match="density"):
        mass_properties(trimesh.creation.box(), density=0.0)
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], faces=[[0, 1, 2], [0, 2, 3]])
    with pytest.raises(ObjectError):
        mass_properties(flat)


# --------------------------------------------------------------------------------------
# Bad input


def test_unknown_name_lists_the_available_names(library):
    with pytest.raises(ObjectError) as info:
        library.load("teapot")
    message = str(info.value)
    assert "teapot" in message
    for name in PROCEDURAL_NAMES:
        assert name in message


def test_empty_file_is_refused_with_its_path(tmp_path):
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"void": b""}))
    with pytest.raises(ObjectError, match="empty") as info:
        lib.load("void")
    assert str(tmp_path / "objs" / "void.ply") in str(info.value)


def test_text_file_that_is_not_a_mesh_is_refused_with_its_path(tmp_path):
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"note": "this is a shopping list, not a mesh\n"}))
    with pytest.raises(ObjectError, match="not a readable mesh") as info:
        lib.load("note")
    assert str(tmp_path / "objs" / "note.ply") in str(info.value)


def test_flat_mesh_is_refused_as_having_no_volume(tmp_path):
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]],
                           faces=[[0, 1, 2], [0, 2, 3]])
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"sheet": flat}))
    with pytest.raises(ObjectError, match="no volume") as info:
        lib.load("sheet")
    assert "sheet.ply" in str(info.value)


def test_inside_out_mesh_is_refused(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.invert()
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"inverted": box}))
    with pytest.raises(ObjectError, match="negative volume"):
        lib.load("inverted")


def test_missing_mesh_file_is_refused_with_its_path(tmp_path):
    folder = write_folder(tmp_path / "objs", {"gone": trimesh.creation.box(extents=(0.05, 0.05, 0.05))})
    (folder / "gone.ply").unlink()
    with pytest.raises(ObjectError, match="not found") as info:
        ObjectLibrary(folder).load("gone")
    assert "gone.ply" in str(info.value)


def test_index_with_missing_columns_names_them(tmp_path):
    folder = write_folder(tmp_path / "objs", {"cube": trimesh.creation.box(extents=(0.05, 0.05, 0.05))},
                          columns=("name", "license"))
    with pytest.raises(ObjectError) as info:
        ObjectLibrary(folder)
    message = str(info.value)
    assert "file" in message and "category" in message and "index.csv" in message


def test_index_with_an_unknown_category_is_refused(tmp_path):
    folder = write_folder(tmp_path / "objs", {"cube": trimesh.creation.box(extents=(0.05, 0.05, 0.05))},
                          {"cube": "furniture"})
    with pytest.raises(ObjectError, match="furniture"):
        ObjectLibrary(folder)


def test_missing_folder_is_refused(tmp_path):
    with pytest.raises(ObjectError, match="not found"):
        ObjectLibrary(tmp_path / "nowhere")


def test_open_mesh_is_accepted_with_a_warning(tmp_path):
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.05))
    open_box = trimesh.Trimesh(vertices=box.vertices, faces=box.faces[:-2])  # one side missing
    assert not open_box.is_watertight
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"tray": open_box}))
    with pytest.warns(UserWarning, match="not watertight"):
        obj = lib.load("tray")
    assert not obj.is_watertight
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mass, _, _ = mass_properties(obj.mesh, 1000.0)
    assert mass == pytest.approx(1000.0 * 0.08 * 0.06 * 0.05, rel=1e-6)  # its convex hull


# --------------------------------------------------------------------------------------
# Mesh folder


def test_folder_mesh_is_recentred_and_keeps_its_category(tmp_path):
    cube = trimesh.creation.box(extents=(0.07, 0.05, 0.04))
    cube.apply_translation([0.5, 0.5, 0.5])
    lib = ObjectLibrary(write_folder(tmp_path / "objs", {"cube": cube}, {"cube": "box"}))
    assert lib.names()[-1] == "cube"
    obj = lib.load("cube")
    assert obj.category == "box" and obj.source.endswith("cube.ply")
    assert obj.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(obj.mesh.bounds.mean(axis=0)[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(obj.extents, [0.07, 0.05, 0.04], atol=1e-6)  # PLY stores float32


@needs_shared
def test_a_shared_mesh_loads():
    lib = ObjectLibrary(SHARED)
    assert len(lib.names()) > len(PROCEDURAL_NAMES) + 100
    row = lib.index_row(SHARED_MESH_NAME)
    obj = lib.load(SHARED_MESH_NAME)
    assert obj.is_watertight and obj.mesh.volume > 0
    assert obj.category == row["category"]
    expected = [float(row[f"extent_{axis}"]) for axis in "xyz"]
    np.testing.assert_allclose(obj.extents, expected, atol=1e-3)
    assert obj.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
    varied = lib.load(SHARED_MESH_NAME, seed=3)
    assert varied.scale != 1.0 and varied.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)


def test_split_is_object_disjoint_and_keeps_pairs_together(tmp_path):
    a, b = SAME_PHYSICAL_OBJECT[0]
    meshes = {name: trimesh.creation.box(extents=(0.05, 0.05, 0.05)) for name in
              [a, b] + [f"thing{i}" for i in range(12)]}
    lib = ObjectLibrary(write_folder(tmp_path / "objs", meshes))
    for seed in range(8):
        train, validation = lib.split(0.3, seed=seed)
        assert set(train).isdisjoint(validation)
        assert sorted(train + validation) == sorted(lib.names())
        assert (a in train) == (b in train)
        assert validation and train
    assert lib.split(0.3, seed=1) == lib.split(0.3, seed=1)
    assert any(lib.split(0.3, seed=0)[1] != lib.split(0.3, seed=s)[1] for s in range(1, 5))


# --------------------------------------------------------------------------------------
# .obj cache, poses, Drake bodies


def test_obj_cache_file_is_written_once_and_reused(library):
    obj = library.load("drill")
    first = obj_path(obj)
    assert first.suffix == ".obj" and first.parent.parent == paths.cache_dir()
    stamp = first.stat().st_mtime_ns
    second = obj_path(library.load("drill"))
    assert second == first and second.stat().st_mtime_ns == stamp
    reread = trimesh.load(first, force="mesh")
    np.testing.assert_allclose(np.sort(reread.vertices, axis=0), np.sort(obj.mesh.vertices, axis=0), atol=1e-8)
    assert obj_path(library.load("drill", seed=1)) != first  # another mesh, another file
    assert not list(first.parent.glob("*.tmp"))


def test_resting_pose_puts_the_object_on_the_table(library):
    obj = library.load("spray_bottle", seed=4)
    X_WO = resting_pose(obj, xy=(0.4, -0.1), yaw=0.5, clearance=0.002)
    p_WV = X_WO.multiply(obj.mesh.vertices.T).T
    assert p_WV[:, 2].min() == pytest.approx(0.002, abs=1e-12)
    np.testing.assert_allclose(X_WO.translation()[:2], [0.4, -0.1])
    assert X_WO.rotation().ToAngleAxis().angle() == pytest.approx(0.5)
    np.testing.assert_allclose(X_WO.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-12)


def _proximity_of(plant, scene_graph, body):
    inspector = scene_graph.model_inspector()
    (geometry_id,) = plant.GetCollisionGeometriesForBody(body)
    return inspector.GetProximityProperties(geometry_id)


def test_add_object_to_plant_sets_mass_inertia_and_contact(library, tmp_path):
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    box = library.load("box")
    open_box = GraspObject(name="tray", mesh=trimesh.Trimesh(vertices=box.mesh.vertices, faces=box.mesh.faces[:-2]),
                           category="other", source="test")
    plant, scene_graph = AddMultibodyPlantSceneGraph(DiagramBuilder(), time_step=1e-3)
    body = add_object_to_plant(plant, box, density=800.0, friction=0.6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tray = add_object_to_plant(plant, open_box)
    with pytest.raises(ObjectError, match="already exists"):
        add_object_to_plant(plant, box)
    other = add_object_to_plant(plant, box, name="box2")
    plant.Finalize()

    assert body.name() == "box" and plant.GetModelInstanceName(body.model_instance()) == "box"
    assert other.name() == "box2" and body.is_floating_base_body() and other.is_floating_base_body()
    mass, com, inertia = mass_properties(box.mesh, 800.0)
    context = plant.CreateDefaultContext()
    assert body.get_mass(context) == pytest.approx(mass) == pytest.approx(800.0 * 0.1 * 0.06 * 0.04)
    M = body.CalcSpatialInertiaInBodyFrame(context)
    np.testing.assert_allclose(M.get_com(), com, atol=1e-12)
    np.testing.assert_allclose(M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3(),
                               inertia, atol=1e-12)

    box_props = _proximity_of(plant, scene_graph, body)
    assert box_props.HasGroup("hydroelastic")
    friction = box_props.GetProperty("material", "coulomb_friction")
    assert friction.static_friction() == pytest.approx(0.6)
    assert not _proximity_of(plant, scene_graph, tray).HasGroup("hydroelastic")  # point contact only

    with pytest.raises(ObjectError, match="finalized"):
        add_object_to_plant(plant, library.load("sphere"), name="late")


# --------------------------------------------------------------------------------------
# Physics: dropped objects come to rest


def settle(obj: GraspObject, seconds: float = 1.0) -> tuple[float, float]:
    """Lowest point (m) and fastest mesh point speed (m/s) after a drop on the table."""
    result = drop_on_table(obj, seconds)
    return result.lowest_z, result.max_speed


def test_dropped_procedural_object_comes_to_rest(library):
    lowest, speed = settle(library.load(DEFAULT_OBJECT))
    assert lowest > -0.002
    assert speed < 0.001


@needs_shared
def test_dropped_shared_mesh_comes_to_rest():
    lowest, speed = settle(ObjectLibrary(SHARED).load(SHARED_MESH_NAME))
    assert lowest > -0.002
    assert speed < 0.001


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ellipsoid", "box", "rounded_box", "pillow", "drill", "spray_bottle"])
def test_dropped_procedural_objects_come_to_rest(library, name):
    lowest, speed = settle(library.load(name))
    assert lowest > -0.002
    assert speed < 0.001
