"""Fixtures every test gets."""

import pytest


@pytest.fixture(autouse=True, scope="session")
def _signing_key_outside_the_home(tmp_path_factory):
    """Signed cache files (`vhgrasp.signed_files`) use a key made for the test session, not
    the user's own (tests never write to the home folder)."""
    patch = pytest.MonkeyPatch()
    patch.setenv("VHGRASP_SIGNING_KEY", str(tmp_path_factory.mktemp("signing") / "signing.key"))
    yield
    patch.undo()
