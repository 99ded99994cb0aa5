"""Where the embedded default motion data lives, and loading it."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from pyengine.database import Database

_ENV = "DUET_DATA_DIR"


def default_data_dir() -> Path:
    """The folder of the embedded default takes (with its ``manifest.toml``).

    Looked up in order: ``$DUET_DATA_DIR``; the repository's ``data/default`` beside the package
    (a source checkout or editable install); ``data/default`` installed with the wheel.
    """
    candidates = []
    if os.environ.get(_ENV):
        candidates.append(Path(os.environ[_ENV]))
    here = Path(__file__).resolve().parent
    candidates.append(here.parent / "data" / "default")
    candidates.extend(Path(p) / "data" / "default" for p in sys.path if p)
    for c in candidates:
        if (c / "manifest.toml").is_file():
            return c
    raise FileNotFoundError(
        "the default motion data was not found (looked in "
        + ", ".join(str(c) for c in candidates[:3])
        + f"); set {_ENV} to a folder holding manifest.toml"
    )


def load_default_database() -> Database:
    """The embedded default database: dance-like takes on the original lab's skeleton."""
    return Database.from_manifest(default_data_dir() / "manifest.toml")
