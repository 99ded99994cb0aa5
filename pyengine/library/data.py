"""The embedded default data as a database, and its graph, built once and cached."""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

from pyengine.library.database import Database
from pyengine.paths import cache_dir, default_data_dir

if TYPE_CHECKING:
    from pyengine.library.graph import MotionGraph


def load_default_database() -> Database:
    """The embedded default database: dance-like takes on the original lab's skeleton."""
    return Database.from_manifest(default_data_dir() / "manifest.toml")


def default_graph(progress: bool = False, measure: bool = False) -> MotionGraph:
    """The motion graph of the embedded data, built once and cached (`cache_dir`,
    keyed by the data's bytes, Duet's version and the graph format's), so later starts load
    it in milliseconds.
    ``measure`` gives its measure-synchronous graph (the one a beat clock phase-locks)."""
    from pyengine._core import GRAPH_FILE_VERSION, __version__
    from pyengine.library.graph import build_graph, load_graph, save_graph

    folder = default_data_dir()
    digest = hashlib.sha256(__version__.encode() + (b"measure" if measure else b""))
    digest.update(GRAPH_FILE_VERSION.to_bytes(4, "little"))
    for f in sorted(folder.iterdir()):
        if f.is_file():
            digest.update(f.name.encode() + f.read_bytes())
    cache = cache_dir()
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
