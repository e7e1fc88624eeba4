"""scripts/view_coverage.py: how much of the object the head camera sees."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

from view_coverage import coverage  # noqa: E402

from systems.station import StationConfig  # noqa: E402


def test_the_camera_sees_the_cans_front_and_top_not_its_back():
    row = coverage(StationConfig(object_name="cylinder", object_seed=None), seed=0)
    print(row)
    assert row["front_seen"] > 0.8 > 0.3 > row["back_seen"]
    assert 0.2 < row["back_share"] < 0.6  # looking down at 50 degrees: the top faces the camera
    assert 0.3 < row["seen"] < 0.9 and 0.3 < row["kept_cover"] <= 1.0
    assert 40.0 < row["camera_elevation_deg"] < 60.0 and 0.4 < row["camera_distance"] < 0.8
