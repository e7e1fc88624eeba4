"""Real object masses (vhgrasp/scene/masses.py, configs/object_masses.csv) and add_object_to_plant's use of them."""

from __future__ import annotations

import csv

import pytest
from pydrake.multibody.plant import MultibodyPlant

from vhgrasp.scene import masses

from vhgrasp import paths
from vhgrasp.scene.masses import CATEGORY_DENSITY, MASSES_CSV, object_mass, read_masses
from vhgrasp.scene.object_bodies import add_object_to_plant
from vhgrasp.scene.objects import ObjectError, ObjectLibrary

SHARED = paths.shared_objects_dir()
needs_shared = pytest.mark.skipif(SHARED is None, reason="../shared/objects is absent")


def plant_mass(obj) -> float:
    plant = MultibodyPlant(time_step=0.0)
    body = add_object_to_plant(plant, obj, name="object")
    plant.Finalize()
    return body.get_mass(plant.CreateDefaultContext())


@pytest.fixture
def masses_csv(tmp_path, monkeypatch):
    """A masses table of one procedural object, in place of the committed one."""
    path = tmp_path / "masses.csv"
    path.write_text("name,mass_kg,source\nbox,0.5,a test\n")
    monkeypatch.setattr(masses, "MASSES_CSV", path)
    return path


def test_an_object_of_the_table_gets_its_mass_and_a_scaled_variant_scale_cubed(masses_csv):
    library = ObjectLibrary()
    assert plant_mass(library.load("box")) == pytest.approx(0.5, rel=1e-12)
    variant = library.load("box", seed=4)
    assert abs(variant.scale - 1.0) > 0.02
    assert plant_mass(variant) == pytest.approx(0.5 * variant.scale**3, rel=1e-12)


def test_a_procedural_box_is_its_categorys_density_times_its_volume():
    library = ObjectLibrary()
    box = library.load("box")  # 10 x 6 x 4 cm, in no table
    assert box.name not in read_masses()
    assert plant_mass(box) == pytest.approx(CATEGORY_DENSITY["box"] * 0.10 * 0.06 * 0.04, rel=1e-9)
    variant = library.load("box", seed=4)
    assert abs(variant.scale - 1.0) > 0.02
    assert plant_mass(variant) == pytest.approx(CATEGORY_DENSITY["box"] * 0.10 * 0.06 * 0.04 * variant.scale**3,
                                                rel=1e-9)


def test_an_explicit_density_is_used_as_given():
    box = ObjectLibrary().load("box")
    plant = MultibodyPlant(time_step=0.0)
    body = add_object_to_plant(plant, box, density=800.0)
    plant.Finalize()
    assert body.get_mass(plant.CreateDefaultContext()) == pytest.approx(800.0 * 0.10 * 0.06 * 0.04, rel=1e-9)


@needs_shared
def test_a_ycb_object_weighs_what_the_ycb_set_publishes():
    library = ObjectLibrary(SHARED)
    box = library.load("gag-ddg-ycb_003_cracker_box")
    assert read_masses()[box.name].mass_kg == 0.411  # YCB 003 cracker box: 411 g
    assert plant_mass(box) == pytest.approx(0.411, rel=1e-12)
    variant = library.load("gag-ddg-ycb_003_cracker_box", seed=3)
    assert abs(variant.scale - 1.0) > 0.02
    assert object_mass(variant) == pytest.approx(0.411 * variant.scale**3, rel=1e-12)
    assert plant_mass(variant) == pytest.approx(0.411 * variant.scale**3, rel=1e-12)


@needs_shared
def test_the_committed_table_holds_the_real_size_ycb_meshes_of_the_shared_folder_and_only_those():
    table = read_masses()
    with open(SHARED / "index.csv", newline="", encoding="utf-8") as stream:
        index = {row["name"]: row for row in csv.DictReader(stream)}
    ycb = {name for name, row in index.items()
           if ("ycb" in name.lower() or "YCB" in row["license"]) and row["nominal_scale"] == "false"}
    assert set(table) == ycb
    assert all("Calli et al. 2015" in entry.source for entry in table.values())
    assert 0.01 < min(e.mass_kg for e in table.values()) and max(e.mass_kg for e in table.values()) < 1.2


@pytest.mark.parametrize("text, line, words", [
    ("name,mass_kg,source\nbox,heavy,a test\n", 2, "has mass_kg 'heavy'; it must be a positive number"),
    ("name,mass_kg,source\nbox,0.2,a test\nsphere,-0.1,a test\n", 3, "has mass_kg '-0.1'"),
    ("name,mass_kg,source\nbox,0.2,a test\nbox,0.3,again\n", 3, "duplicate object 'box' (first on line 2)"),
    ("name,mass_kg,source\nbox,0.2,Calli, p. 43\n", 2, "expected 3 fields (name, mass_kg, source), got 4"),
    ("name,mass_kg,source\nbox,0.2\n", 2, "expected 3 fields"),
    ("name,mass_kg,source\nbox,0.2,\n", 2, "has no source"),
    ("name,mass_kg,source\n,0.2,a test\n", 2, "empty name"),
])
def test_a_malformed_masses_csv_is_one_line_naming_the_file_and_the_row(tmp_path, text, line, words):
    path = tmp_path / "masses.csv"
    path.write_text(text)
    with pytest.raises(ObjectError) as error:
        read_masses(path)
    message = str(error.value)
    assert message.startswith(f"{path.resolve()}:{line}: ") and words in message and "\n" not in message


def test_a_masses_csv_without_its_columns_or_at_all_is_named(tmp_path, masses_csv):
    path = tmp_path / "columns.csv"
    path.write_text("name,kg\nbox,0.2\n")
    with pytest.raises(ObjectError, match=r"columns\.csv: missing column\(s\) mass_kg, source"):
        read_masses(path)
    masses_csv.unlink()
    with pytest.raises(ObjectError, match=r"masses\.csv: object masses not readable"):
        plant_mass(ObjectLibrary().load("box"))  # add_object_to_plant reads the table


def test_the_committed_table_reads():
    table = read_masses(MASSES_CSV)
    assert len(table) > 30 and all(entry.source for entry in table.values())
