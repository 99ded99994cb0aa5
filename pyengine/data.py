"""Where the embedded default motion data lives, and loading it."""

from __future__ import annotations

import os
from pathlib import Path

from pyengine.database import Database

_ENV = "DUET_DATA_DIR"


def default_data_dir() -> Path:
    """The folder of the embedded default takes (with its ``manifest.toml``).

    ``$DUET_DATA_DIR`` overrides it; otherwise it is ``default_data/`` inside the package (the
    repository's ``data/default`` links there, and the wheel ships it).
    """
    candidates = []
    if os.environ.get(_ENV):
        candidates.append(Path(os.environ[_ENV]))
    candidates.append(Path(__file__).resolve().parent / "default_data")
    for c in candidates:
        if (c / "manifest.toml").is_file():
            return c
    raise FileNotFoundError(
        "the default motion data was not found (looked in "
        + ", ".join(str(c) for c in candidates)
        + f"); set {_ENV} to a folder holding manifest.toml"
    )


def load_default_database() -> Database:
    """The embedded default database: dance-like takes on the original lab's skeleton."""
    return Database.from_manifest(default_data_dir() / "manifest.toml")
