"""Python objects kept on disk that nobody else can make this process load: signed pickles.

A pickle runs code when it is loaded, so a file in a shared folder (`vhgrasp evaluate
--cache DIR`) must not be unpickled unless this user wrote it. `write_signed` stores
``MAGIC + HMAC-SHA256(key, payload) + payload``; `read_signed` checks the signature with
the user's secret key before unpickling and returns None (a cache miss: the entry is
recomputed and written again) for a file that was not signed with it. The key is 32
random bytes in ``$VHGRASP_SIGNING_KEY`` (a file path; default
``~/.config/vhgrasp/signing.key``), created on first use, readable by its owner only. A key
file that others may read or change is refused (as ssh refuses such a private key): whoever
reads it can sign a pickle this process will load.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import os
import pickle
import secrets
import warnings
from pathlib import Path

from vhgrasp.config import ConfigError

__all__ = ["read_signed", "signing_key", "signing_key_path", "write_signed"]

MAGIC = b"vhgrasp-signed-pickle-1\n"
_DIGEST = hashlib.sha256().digest_size


def signing_key_path() -> Path:
    """Where this user's signing key lives (``$VHGRASP_SIGNING_KEY`` overrides)."""
    configured = os.environ.get("VHGRASP_SIGNING_KEY")
    if configured:
        return Path(configured)
    base = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config"))
    return base / "vhgrasp" / "signing.key"


def signing_key() -> bytes:
    """This user's key (`signing_key_path`), made when there is none.

    Raises:
        ConfigError: the key file is open to other users (any group or other permission
            bits), or too short to be a key.
    """
    path = signing_key_path()
    if not path.exists():
        _create_key(path)
    with open(path, "rb") as handle:
        mode = os.fstat(handle.fileno()).st_mode & 0o777
        if mode & 0o077:
            raise ConfigError(f"the signing key {path} is open to other users (mode {mode:04o}), who could sign "
                              f"files this user loads; make it private: chmod 600 {path}")
        key = handle.read()
    if len(key) < 16:
        raise ConfigError(f"the signing key {path} is shorter than 16 bytes: delete it and a new one is made")
    return key


def _create_key(path: Path) -> None:
    """A new key at `path`: written whole to a temporary file that os.open makes owner-only
    (no moment in which others could read it, as there would be before a chmod), then linked
    to `path`. A reader never sees part of a key, and a key another process linked first stays."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            handle.write(secrets.token_bytes(32))
            handle.flush()
            os.fsync(handle.fileno())
        with contextlib.suppress(FileExistsError):
            os.link(temporary, path)
    finally:
        os.unlink(temporary)


def write_signed(path: str | Path, value) -> None:
    """Pickle `value` to `path` (atomically), signed with this user's key."""
    from vhgrasp.atomic import atomic_open

    payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    signature = hmac.new(signing_key(), payload, hashlib.sha256).digest()
    with atomic_open(Path(path), "wb") as handle:
        handle.write(MAGIC + signature + payload)


def read_signed(path: str | Path):
    """The object `write_signed` stored at `path`, or None (with a warning naming the file)
    when the file is not signed with this user's key: it is never unpickled then."""
    data = Path(path).read_bytes()
    signature, payload = data[len(MAGIC):len(MAGIC) + _DIGEST], data[len(MAGIC) + _DIGEST:]
    expected = hmac.new(signing_key(), payload, hashlib.sha256).digest()
    if not data.startswith(MAGIC) or not hmac.compare_digest(signature, expected):
        warnings.warn(f"{path} is not signed with this user's key ({signing_key_path()}): not loaded "
                      "(it could run code); it is recomputed and overwritten", stacklevel=2)
        return None
    return pickle.loads(payload)
