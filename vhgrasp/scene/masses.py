"""Real masses of the objects: the published mass of a YCB object, else a density of its category.

Until this table every object got a uniform 500 kg/m^3 (a 24 cm cereal box 1.1 kg, a soup can
0.16 kg), so the simulated lift judged grasps on masses no real object has. `object_mass(obj)`:

1. `configs/object_masses.csv` (`MASSES_CSV`; columns `name`, `mass_kg`, `source`): the masses
   the YCB Object and Model Set publishes (Calli et al. 2015, "Benchmarking in Manipulation
   Research: The YCB Object and Model Set and Benchmarking Protocols", IEEE Robotics and
   Automation Magazine, Sept. 2015, p. 43), for every YCB mesh of `../shared/objects` whose size
   is the real object's (metric sources, and the get-a-grip meshes rescaled to the real largest
   extent). Each row's `source` says where its number was read. Left out on purpose, so that
   they take the density of their category: the meshes whose size is nominal (index.csv's
   `nominal_scale`: 063 marbles, 070 colored wood blocks, 072 toy airplane, 073 lego duplo,
   scaled to a drawn 8-22 cm, so a published mass of a 2.5 cm block would be a wrong density),
   and parts the paper gives no mass of.
2. Otherwise `CATEGORY_DENSITY[obj.category]` (kg/m^3) times the volume of the mesh's solid
   (the mesh, or its convex hull where it is not watertight, as `objects.mass_properties`).

A seeded variant (`ObjectLibrary.load(name, seed)`) is the canonical mesh scaled uniformly by
`obj.scale`: its mass is the table's x scale^3 (the density's case scales with the volume by
itself). Inertia follows from the mass and the mesh as a solid of uniform density
(`object_bodies.add_object_to_plant`).

The ground truth does not use the mass (force closure of the contacts alone); the simulated
station does (touches push the object, the lift holds it against gravity).
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vhgrasp.scene.objects import CATEGORIES, ObjectError, mass_properties
from vhgrasp.paths import CONFIGS_DIR

if TYPE_CHECKING:
    from vhgrasp.scene.objects import GraspObject

__all__ = ["CATEGORY_DENSITY", "MASSES_CSV", "MassEntry", "object_mass", "read_masses"]

MASSES_CSV = CONFIGS_DIR / "object_masses.csv"
MASS_COLUMNS = ("name", "mass_kg", "source")

# kg per m^3 of the mesh's solid, for objects without a published mass. The "YCB" figures are
# the published masses of the table over the volumes of their meshes in ../shared/objects (the
# soup can's 349 g and the power drill's 895 g, test objects not in that folder, are from the
# same source as the table).
CATEGORY_DENSITY: dict[str, float] = {
    # Sports balls are 400-1100 (tennis ball 400, softball 400, baseball 670, golf ball 1100),
    # YCB's plastic fruit 200-340; the median of the eight YCB balls is 370. A 7 cm sphere: 71 g.
    "ball": 400.0,
    # Filled cans and bottles are ~1000 (YCB potted meat can 1010-1050, mustard bottle 990; YCB's
    # 349 g soup can in the procedural can's 0.36 l, 970), cans of dry goods far less (chips can
    # 180, coffee can 370-390); 700 is the middle of the YCB cylinders (median 690). The
    # procedural can: 0.25 kg.
    "cylinder": 700.0,
    # Packaged goods span 150-800: the dry light ones (YCB cracker box 190, foam brick 150-160)
    # and the dense ones (sugar box 740-810, pudding box 550, wood block 430, rubik's cube 560);
    # the median of the nine YCB box meshes is 430. The procedural 10 x 6 x 4 cm box: 96 g.
    "box": 400.0,
    # Tools and spray bottles: plastic housings (1000-1400) with metal parts or liquid inside;
    # the YCB tools come to 800-2500 on their thin meshes (median 1540), YCB's 895 g power drill
    # over the procedural drill's 652 cm^3 to 1370. 1200: the procedural drill 0.78 kg.
    "complex": 1200.0,
    # Everything else (most of them Google Scanned Objects and KIT packages: toys, shoes,
    # containers, packets) is mostly hollow plastic, cardboard or fabric around air: the YCB
    # ones come to 200-500 (cups 210-280, fruit 250-390, marker 500; outliers pitcher 66, bleach
    # bottle 1030, padlock 4000), median 280.
    "other": 300.0,
}
assert set(CATEGORY_DENSITY) == set(CATEGORIES)


@dataclass(frozen=True)
class MassEntry:
    name: str
    mass_kg: float
    source: str


def read_masses(path: Path | str | None = None) -> dict[str, MassEntry]:
    """The rows of a masses CSV (default `MASSES_CSV`) by object name; ObjectError (one line,
    the file and the row) for a missing file or column, a row of the wrong number of fields, an
    empty name or source, a duplicate name, or a mass that is not a positive number. Read once
    per file version (cached by its modification time)."""
    path = Path(MASSES_CSV if path is None else path)
    try:
        stamp = path.stat().st_mtime_ns
    except OSError as error:
        raise ObjectError(f"{path}: object masses not readable ({error.strerror}); it needs the columns "
                          f"{', '.join(MASS_COLUMNS)}") from None
    return dict(_read_masses(path.resolve(), stamp))


@functools.lru_cache(maxsize=8)
def _read_masses(path: Path, _stamp: int) -> dict[str, MassEntry]:
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.DictReader(stream)
        header = [column.strip() for column in (reader.fieldnames or [])]
        missing = [column for column in MASS_COLUMNS if column not in header]
        if missing:
            found = ", ".join(header) or "no header"
            raise ObjectError(f"{path}: missing column(s) {', '.join(missing)} (found: {found}); the columns are "
                              f"{', '.join(MASS_COLUMNS)}")
        entries: dict[str, MassEntry] = {}
        lines: dict[str, int] = {}
        for raw in reader:
            line = reader.line_num
            extra = raw.pop(None, None)
            if extra is not None or any(value is None for value in raw.values()):
                got = sum(value is not None for value in raw.values()) + len(extra or [])
                raise ObjectError(f"{path}:{line}: expected {len(header)} fields ({', '.join(header)}), got {got}; "
                                  "quote a source that holds a comma")
            row = {key.strip(): value.strip() for key, value in raw.items()}
            name, text, source = row["name"], row["mass_kg"], row["source"]
            if not name:
                raise ObjectError(f"{path}:{line}: empty name")
            if name in entries:
                raise ObjectError(f"{path}:{line}: duplicate object {name!r} (first on line {lines[name]})")
            try:
                mass = float(text)
            except ValueError:
                mass = math.nan
            if not (math.isfinite(mass) and mass > 0):
                raise ObjectError(f"{path}:{line}: object {name!r} has mass_kg {text!r}; it must be a positive "
                                  "number of kilograms")
            if not source:
                raise ObjectError(f"{path}:{line}: object {name!r} has no source; say where its mass was published")
            entries[name], lines[name] = MassEntry(name, mass, source), line
    return entries


def object_mass(obj: GraspObject, masses: dict[str, MassEntry] | None = None) -> float:
    """The mass (kg) of `obj` as loaded: its published mass x obj.scale^3 where `masses`
    (default: `read_masses()`, configs/object_masses.csv) holds its name, else
    CATEGORY_DENSITY[obj.category] x the volume of its mesh."""
    masses = read_masses() if masses is None else masses
    entry = masses.get(obj.name)
    if entry is not None:
        return entry.mass_kg * float(obj.scale) ** 3
    if obj.category not in CATEGORY_DENSITY:
        raise ObjectError(f"object {obj.name!r}: category {obj.category!r} has no density; expected one of "
                          f"{', '.join(CATEGORY_DENSITY)}")
    volume, _, _ = mass_properties(obj.mesh, 1.0)  # the solid's mass at 1 kg/m^3: its volume
    return CATEGORY_DENSITY[obj.category] * volume
