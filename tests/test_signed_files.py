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


def test_a_new_key_is_owner_only_from_its_creation(tmp_path, monkeypatch):
    """The key file is made with mode 0600 by os.open itself: no moment in which others can read it."""
    import os

    from vhgrasp import signed_files

    made = []
    real_open = os.open

    def watched_open(path, flags, mode=0o777, *args, **kwargs):
        if flags & os.O_CREAT:
            made.append((path, mode))
        return real_open(path, flags, mode, *args, **kwargs)

    monkeypatch.setattr(signed_files.os, "open", watched_open)
    monkeypatch.setattr(signed_files.os, "chmod", lambda *_: pytest.fail("the key's mode is os.open's, not a chmod's"))
    key = signed_files.signing_key()
    assert len(key) == 32 and signing_key_path().stat().st_mode & 0o777 == 0o600
    assert [mode for _, mode in made] == [0o600]
    assert signing_key_path().parent.stat().st_mode & 0o077 == 0  # its new folder too
    assert list(signing_key_path().parent.iterdir()) == [signing_key_path()]  # no temporary file left
    assert signed_files.signing_key() == key  # made once, then read


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620])
def test_a_key_others_can_read_or_change_is_refused_with_the_fix(tmp_path, mode):
    from vhgrasp.config import ConfigError

    write_signed(tmp_path / "a.pkl", [1])
    path = signing_key_path()
    path.chmod(mode)
    with pytest.raises(ConfigError, match=rf"{path}.*open to other users.*chmod 600 {path}$"):
        read_signed(tmp_path / "a.pkl")
    with pytest.raises(ConfigError, match="chmod 600"):
        write_signed(tmp_path / "b.pkl", [2])
    assert not (tmp_path / "b.pkl").exists()
    path.chmod(0o600)
    assert read_signed(tmp_path / "a.pkl") == [1]


def test_the_evaluate_command_refuses_an_open_key_in_one_line_with_exit_code_2(tmp_path, capsys):
    from apps.cli import main

    write_signed(tmp_path / "a.pkl", [1])  # makes the key
    signing_key_path().chmod(0o644)
    code = main(["evaluate", "--touches", "0", "--trials", "1", "--scorer", "baseline", "--names", "cylinder",
                 "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "report"), "--no-progress"])
    error = capsys.readouterr().err
    assert code == 2
    assert error == f"vhgrasp evaluate: the signing key {signing_key_path()} is open to other users (mode 0644), " \
                    f"who could sign files this user loads; make it private: chmod 600 {signing_key_path()}\n"
    assert not (tmp_path / "report").exists() and not (tmp_path / "cache").exists()
