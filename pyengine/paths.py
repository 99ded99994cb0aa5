"""Where Duet's files are: the embedded default data and the cache of graphs built from it.

The bottom of the package (it imports only `pyengine.system`), so every room may ask it."""

from __future__ import annotations

import os
from pathlib import Path

from pyengine.system import cache_home

DATA_ENV = "DUET_DATA_DIR"
"""The variable that points at another folder of default takes."""
CACHE_ENV = "DUET_CACHE_DIR"
"""The variable that points the cache elsewhere (the tests use a folder of their own)."""


def default_data_dir() -> Path:
    """The folder of the embedded default takes (with its ``manifest.toml``).

    ``$DUET_DATA_DIR`` overrides it; otherwise it is ``default_data/`` inside the package (the
    repository's ``data/default`` links there, and the wheel ships it).
    """
    candidates = []
    if os.environ.get(DATA_ENV):
        candidates.append(Path(os.environ[DATA_ENV]))
    candidates.append(Path(__file__).resolve().parent / "default_data")
    for c in candidates:
        if (c / "manifest.toml").is_file():
            return c
    raise FileNotFoundError(
        "the default motion data was not found (looked in "
        + ", ".join(str(c) for c in candidates)
        + f"); set {DATA_ENV} to a folder holding manifest.toml"
    )


def cache_dir() -> Path:
    """Where built graphs are cached: ``$DUET_CACHE_DIR``, else the platform's cache folder
    for Duet (`pyengine.system.cache_home`: ``~/.cache/duet`` on Linux)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return cache_home()
