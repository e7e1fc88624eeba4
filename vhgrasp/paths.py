"""Where the project's files are: the repository root, models/, configs/, the cache."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
PACKAGE_XML = MODELS_DIR / "package.xml"
PACKAGE_NAME = "vhgrasp_models"
CONFIGS_DIR = REPO_ROOT / "configs"  # the committed scenarios (systems/scenario.py)


def cache_dir() -> Path:
    """A writable folder for converted meshes and other derived files.

    VHGRASP_CACHE overrides the default `<repo>/cache`.
    """
    path = Path(os.environ.get("VHGRASP_CACHE", REPO_ROOT / "cache"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def shared_objects_dir() -> Path | None:
    """The real-object folder next to the checkout (`../shared/objects`), if present.

    VHGRASP_OBJECTS overrides the location.
    """
    env = os.environ.get("VHGRASP_OBJECTS")
    candidates = [Path(env)] if env else [REPO_ROOT.parent / "shared" / "objects"]
    for path in candidates:
        if (path / "index.csv").is_file():
            return path
    return None
