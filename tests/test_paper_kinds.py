"""configs/paper_kinds.csv: the evaluation set of the paper's Fig. 4 kinds."""

import csv

import pytest

from vhgrasp.scene.objects import ObjectError, names_from_csv
from vhgrasp.paths import REPO_ROOT, shared_objects_dir

PAPER_KINDS = REPO_ROOT / "configs" / "paper_kinds.csv"
FIG4 = {"power drill", "apple", "racquetball", "jello box", "bottle", "shampoo", "spray bottle", "cereal box",
        "soup can", "chocolate-marshmallow box", "candy tin", "fruit-drink carton"}


def test_every_fig4_kind_has_one_unseen_object_with_a_reason():
    rows = list(csv.DictReader(open(PAPER_KINDS, newline="")))
    assert {row["fig4_object"] for row in rows} == FIG4 and len(rows) == len(FIG4)
    assert all(len(row["why"]) > 20 for row in rows)
    names = names_from_csv(PAPER_KINDS)
    assert len(set(names)) == len(names) == 12
    folder = shared_objects_dir()
    if folder is None:
        pytest.skip("../shared/objects is absent: the meshes of the list cannot be checked")
    from vhgrasp.scene.objects import ObjectLibrary

    library = ObjectLibrary(folder)
    _, validation = library.split()
    assert set(names) <= set(validation), "an object of the list was trained on"


def test_a_names_file_must_have_a_name_column(tmp_path):
    bad = tmp_path / "objects.csv"
    bad.write_text("object\ndrill\n")
    with pytest.raises(ObjectError, match="'name' column"):
        names_from_csv(bad)
    with pytest.raises(ObjectError, match="no such object list"):
        names_from_csv(tmp_path / "missing.csv")
