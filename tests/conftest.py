"""Fixtures every test gets, and those several test modules share."""

import pytest


@pytest.fixture(autouse=True, scope="session")
def _signing_key_outside_the_home(tmp_path_factory):
    """Signed cache files (`vhgrasp.signed_files`) use a key made for the test session, not
    the user's own (tests never write to the home folder)."""
    patch = pytest.MonkeyPatch()
    patch.setenv("VHGRASP_SIGNING_KEY", str(tmp_path_factory.mktemp("signing") / "signing.key"))
    yield
    patch.undo()


@pytest.fixture(scope="module")
def can():
    """The procedural soup can (radius 3.38 cm, 10 cm high, standing on z = 0), one per module."""
    from vhgrasp.scene.objects import ObjectLibrary

    return ObjectLibrary().load("cylinder").mesh


@pytest.fixture(scope="module")
def hand_geometry():
    """The default hand's open geometry (the planners' collision points)."""
    from vhgrasp.grasping.planners.common import OpenHandGeometry

    return OpenHandGeometry.from_model()
