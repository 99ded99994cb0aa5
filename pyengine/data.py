"""Where the embedded default motion data lives, and loading it."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine.database import Database

if TYPE_CHECKING:
    from pyengine.graph import MotionGraph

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


def default_graph(progress: bool = False, measure: bool = False) -> MotionGraph:
    """The motion graph of the embedded data, built once and cached (``$XDG_CACHE_HOME/duet``,
    keyed by the data's bytes, Duet's version and the graph format's), so later starts load
    it in milliseconds.
    ``measure`` gives its measure-synchronous graph (the one a beat clock phase-locks)."""
    from pyengine import __version__
    from pyengine._core import GRAPH_FILE_VERSION
    from pyengine.graph import build_graph, load_graph, save_graph

    folder = default_data_dir()
    digest = hashlib.sha256(__version__.encode() + (b"measure" if measure else b""))
    digest.update(GRAPH_FILE_VERSION.to_bytes(4, "little"))
    for f in sorted(folder.iterdir()):
        if f.is_file():
            digest.update(f.name.encode() + f.read_bytes())
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "duet"
    path = cache / f"default-{digest.hexdigest()[:16]}.duetgraph"
    if path.is_file():
        try:
            return load_graph(path)
        except (OSError, ValueError):
            pass  # a damaged cache is rebuilt
    graph = build_graph(load_default_database(), measure=measure, progress=progress)
    try:
        cache.mkdir(parents=True, exist_ok=True)
        save_graph(graph, path)
    except OSError:
        pass  # a read-only home: no cache, still a graph
    return graph
