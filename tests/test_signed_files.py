"""Signed pickles: what this user wrote loads; anything else is refused before unpickling."""

import pickle

import numpy as np
import pytest

from planted_pickles import RunsCodeWhenLoaded
from vhgrasp.signed_files import MAGIC, read_signed, signing_key_path, write_signed


@pytest.fixture(autouse=True)
def key(tmp_path, monkeypatch):
    monkeypatch.setenv("VHGRASP_SIGNING_KEY", str(tmp_path / "keys" / "signing.key"))


def test_round_trip_and_an_owner_only_key(tmp_path):
    write_signed(tmp_path / "a.pkl", {"poses": np.eye(4)[None]})
    np.testing.assert_array_equal(read_signed(tmp_path / "a.pkl")["poses"], np.eye(4)[None])
    assert signing_key_path().stat().st_mode & 0o077 == 0


def test_unsigned_tampered_and_foreign_files_are_not_unpickled(tmp_path, monkeypatch):
    marker = tmp_path / "ran"
    planted = tmp_path / "planted.pkl"
    planted.write_bytes(pickle.dumps(RunsCodeWhenLoaded(marker)))
    with pytest.warns(UserWarning, match="not signed"):
        assert read_signed(planted) is None
    # A signed file whose payload was swapped.
    write_signed(tmp_path / "b.pkl", [1, 2, 3])
    data = (tmp_path / "b.pkl").read_bytes()
    (tmp_path / "b.pkl").write_bytes(data[:len(MAGIC) + 32] + pickle.dumps(RunsCodeWhenLoaded(marker)))
    with pytest.warns(UserWarning, match="not signed"):
        assert read_signed(tmp_path / "b.pkl") is None
    # Signed with another user's key.
    monkeypatch.setenv("VHGRASP_SIGNING_KEY", str(tmp_path / "other.key"))
    write_signed(tmp_path / "c.pkl", [4])
    monkeypatch.setenv("VHGRASP_SIGNING_KEY", str(tmp_path / "keys" / "signing.key"))
    with pytest.warns(UserWarning, match="not signed"):
        assert read_signed(tmp_path / "c.pkl") is None
    assert not marker.exists()
