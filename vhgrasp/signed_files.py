"""Python objects kept on disk that nobody else can make this process load: signed pickles.

A pickle runs code when it is loaded, so a file in a shared folder (`vhgrasp evaluate
--cache DIR`) must not be unpickled unless this user wrote it. `write_signed` stores
``MAGIC + HMAC-SHA256(key, payload) + payload``; `read_signed` checks the signature with
the user's secret key before unpickling and returns None (a cache miss: the entry is
recomputed and written again) for a file that was not signed with it. The key is 32
random bytes in ``$VHGRASP_SIGNING_KEY`` (a file path; default
``~/.config/vhgrasp/signing.key``), created on first use, readable by its owner only.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import pickle
import secrets
import warnings
from pathlib import Path

__all__ = ["read_signed", "write_signed", "signing_key_path"]

MAGIC = b"vhgrasp-signed-pickle-1\n"
_DIGEST = hashlib.sha256().digest_size


def signing_key_path() -> Path:
    """Where this user's signing key lives (``$VHGRASP_SIGNING_KEY`` overrides)."""
    configured = os.environ.get("VHGRASP_SIGNING_KEY")
    if configured:
        return Path(configured)
    base = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config"))
    return base / "vhgrasp" / "signing.key"


def _key() -> bytes:
    path = signing_key_path()
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        fresh = secrets.token_bytes(32)
        # Created with owner-only permissions; O_EXCL: a key another process wrote first wins.
        try:
            descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass
        else:
            with os.fdopen(descriptor, "wb") as handle:
                handle.write(fresh)
    key = path.read_bytes()
    if len(key) < 16:
        raise ValueError(f"the signing key {path} is shorter than 16 bytes: delete it and a new one is made")
    return key


def write_signed(path: str | Path, value) -> None:
    """Pickle `value` to `path` (atomically), signed with this user's key."""
    from vhgrasp.atomic import atomic_open

    payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    signature = hmac.new(_key(), payload, hashlib.sha256).digest()
    with atomic_open(Path(path), "wb") as handle:
        handle.write(MAGIC + signature + payload)


def read_signed(path: str | Path):
    """The object `write_signed` stored at `path`, or None (with a warning naming the file)
    when the file is not signed with this user's key: it is never unpickled then."""
    data = Path(path).read_bytes()
    signature, payload = data[len(MAGIC):len(MAGIC) + _DIGEST], data[len(MAGIC) + _DIGEST:]
    expected = hmac.new(_key(), payload, hashlib.sha256).digest()
    if not data.startswith(MAGIC) or not hmac.compare_digest(signature, expected):
        warnings.warn(f"{path} is not signed with this user's key ({signing_key_path()}): not loaded "
                      "(it could run code); it is recomputed and overwritten", stacklevel=2)
        return None
    return pickle.loads(payload)
