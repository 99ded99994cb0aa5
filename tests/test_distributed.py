"""Distributed builds on a local Dask cluster of two workers: the same graph byte for byte,
blocks of equal work that tile the matrix, candidates that travel, stopping."""

from __future__ import annotations

import itertools
import pickle
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import _core, build_graph
from pyengine.cli import main
from pyengine.library.distributed import STRIP, blocks
from pyengine.library.graph import dumps_graph, frames_in_window, joint_weights

if TYPE_CHECKING:
    from pathlib import Path

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def default_db() -> pyengine.Database:
    return pyengine.load_default_database()


def test_two_workers_build_the_same_graph(default_db: pyengine.Database) -> None:
    local = build_graph(default_db, progress=False)
    seen: list[tuple[int, int, str]] = []
    spread = build_graph(default_db, progress=lambda d, t, s: seen.append((d, t, s)), workers=2)
    assert dumps_graph(spread) == dumps_graph(local)
    blocks_done = [(d, t) for d, t, s in seen if s == "distances"]
    assert blocks_done[-1][0] == blocks_done[-1][1] > 2


def test_a_scheduler_at_a_tcp_address_builds_the_same_graph(
    default_db: pyengine.Database,
) -> None:
    # What `duet build --cluster tcp://HOST:8786` reaches: the address is probed as a Dask
    # scheduler first (so that a wrong one fails in seconds), then used.
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        spread = build_graph(default_db, progress=False, cluster=cluster.scheduler_address)
    assert dumps_graph(spread) == dumps_graph(build_graph(default_db, progress=False))


def test_blocks_tile_the_columns_biggest_first() -> None:
    for frames in (30_000, 5_000, 700, 100):
        parts = sorted(blocks(frames))
        assert parts[0][0] == 0
        assert parts[-1][1] == frames
        assert all(a[1] == b[0] for a, b in itertools.pairwise(parts))
        assert all(b - a == STRIP for a, b in parts[:-1])
        # The upper half's work grows with the column: the last columns go first.
        assert blocks(frames)[0] == parts[-1]


def test_candidates_travel_and_blocks_merge_into_the_whole(default_db: pyengine.Database) -> None:
    motions = [c.motion for c in default_db]
    k = frames_in_window(default_db.frame_time)
    w = joint_weights(default_db.joint_names)
    search = _core.PairSearch(_core.PairSearch.positions_of(motions), w, k, k)
    n = search.frames
    parts = [search.candidates((0, n), cols, one_strip=True) for cols in blocks(n, 700)]
    sent = [pickle.loads(pickle.dumps(p)) for p in parts]
    assert [p.to_bytes() for p in sent] == [p.to_bytes() for p in parts]
    whole = _core.Candidates().merged(sent).mirrored(k)
    minima, pairs = _core.transition_candidates(motions, k, w, k)
    assert np.array_equal(whole.minima(), minima)
    assert whole.pairs == pairs
    with pytest.raises(ValueError, match="whole records"):
        _core.Candidates.from_bytes(parts[0].to_bytes()[:-1])


def test_a_failing_progress_callback_stops_the_search(default_db: pyengine.Database) -> None:
    def stop(done: int, total: int, stage: str) -> None:
        raise RuntimeError("stopped by the user")

    with pytest.raises(RuntimeError, match="stopped by the user"):
        build_graph(default_db, progress=stop, workers=2)
    with pytest.raises(ValueError, match="measure-synchronous"):
        build_graph(default_db, measure=True, progress=False, workers=2)
    with pytest.raises(ValueError, match="not both"):
        build_graph(default_db, analysis_rate=50, progress=False, workers=2)


def test_duet_build_workers(tmp_path: Path) -> None:
    local, spread = tmp_path / "local.duetgraph", tmp_path / "spread.duetgraph"
    assert main(["build", "-q", "-o", str(local)]) == 0
    assert main(["build", "-q", "--workers", "2", "-o", str(spread)]) == 0
    assert local.read_bytes() == spread.read_bytes()


def test_two_workers_build_the_salsa_graph(
    salsa_graph: pyengine.MotionGraph, salsa_dir: Path
) -> None:
    spread = build_graph(pyengine.Database.load(salsa_dir), progress=False, workers=2)
    assert dumps_graph(spread) == dumps_graph(salsa_graph)
