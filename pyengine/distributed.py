"""Distributed graph builds on Dask: the all-pairs search's column blocks on a cluster.

A free graph's cost is its all-pairs search. The core computes any block of the distance
matrix's upper half bit for bit the same wherever it runs (`pyengine._core.PairSearch`), so
the columns are cut into strips, each worker thread runs the same Rust kernel on a strip at
a time, and the driver merges what they found: the graph is identical to a
single-machine build. The rest of the build (thresholds, blends, pruning, annotations) is
cheap and stays on the driver.

`search` is what `pyengine.graph.build_graph` calls with ``cluster=`` or ``workers=``. Each
worker holds the joint positions (sent once) and the prepared search (made once, cached by
job); what it sends back is a strip's candidates. Memory per worker is the positions and the
prepared features (about 0.5 KB a frame for a 31-joint skeleton) plus a few megabytes per
strip in progress, whatever the database's size.
"""

from __future__ import annotations

import ctypes
import os
import sys
import uuid
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pyengine._core import Candidates, PairSearch

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from distributed import LocalCluster

    from pyengine._core import Motion

STRIP = 512
"""Columns of one task: one strip of the core's pass (its widest, where the matrix products
run best), searched on one worker thread."""


@dataclass(frozen=True)
class Job:
    """What every worker needs for one build's search (sent to each worker once)."""

    token: str
    positions: list[npt.NDArray[np.float32]]
    weights: list[float]
    window: int
    band: int


_SEARCHES: dict[str, PairSearch] = {}
"""Per worker process: the prepared search of the job running (the newest few kept)."""


def _keep_heap() -> None:
    """Let this process reuse freed memory. Dask's nanny starts workers with
    ``MALLOC_TRIM_THRESHOLD_`` set, which in glibc also fixes the threshold above which every
    allocation is a fresh ``mmap``; the matrix products allocate their packing buffers on
    every call, so each then costs page faults (measured: the search ran 1.5x slower). Raising
    both thresholds keeps those buffers on the heap."""
    if sys.platform != "linux":
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameters
    libc.mallopt(m_mmap_threshold, 32 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)


def _search_of(job: Job) -> PairSearch:
    search = _SEARCHES.get(job.token)
    if search is None:
        _keep_heap()
        while len(_SEARCHES) >= 2:
            _SEARCHES.pop(next(iter(_SEARCHES)))
        search = PairSearch(job.positions, job.weights, job.window, job.band)
        _SEARCHES[job.token] = search
    return search


def search_block(job: Job, rows: tuple[int, int], cols: tuple[int, int]) -> Candidates:
    """Run on a worker thread: the candidates of one strip of the upper half."""
    return _search_of(job).candidates(rows, cols, one_strip=True)


def blocks(frames: int, width: int = STRIP) -> list[tuple[int, int]]:
    """The tasks: column strips of ``width`` over ``frames``, the widest (most rows of the
    upper half, most work) first, so that the last to finish are the smallest."""
    return [(c, min(c + width, frames)) for c in reversed(range(0, frames, width))]


def local_cluster(workers: int) -> LocalCluster:
    """A Dask cluster of ``workers`` processes on this machine, sharing its cores: each has
    its share as Dask threads, each thread one strip at a time."""
    from distributed import LocalCluster

    cores = os.cpu_count() or 1
    return LocalCluster(
        n_workers=workers,
        threads_per_worker=max(1, cores // workers),
        processes=True,
        dashboard_address=None,
        # Dask's threads run the strips; the core's own pool would only oversubscribe.
        env={"RAYON_NUM_THREADS": "1"},
    )


def search(
    motions: Sequence[Motion],
    weights: Sequence[float],
    window: int,
    band: int,
    *,
    cluster: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, str], object] | None = None,
) -> Candidates:
    """The whole matrix's candidates, searched on the Dask scheduler at ``cluster``
    (``tcp://host:8786``) or on a local cluster of ``workers`` processes on this machine
    (each with its share of the cores as threads, one strip on each).
    ``progress(done, total, "distances")`` is called as strips finish; Ctrl-C cancels what
    is queued or running."""
    try:
        from distributed import Client, as_completed
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            "distributed builds need Dask: pip install 'duet[cluster]'", name="distributed"
        ) from e
    if cluster is None and (workers is None or workers < 1):
        raise ValueError(f"a local cluster needs at least one worker, got {workers}")
    positions = PairSearch.positions_of(list(motions))
    frames = sum(p.shape[0] for p in positions)
    job = Job(uuid.uuid4().hex, positions, list(weights), window, band)
    local = None
    if cluster is None:
        assert workers is not None
        local = local_cluster(workers)
    try:
        with Client(local if local is not None else cluster) as client:
            parts = blocks(frames)
            shared = client.scatter(job, broadcast=True)
            futures = [
                client.submit(search_block, shared, (0, frames), cols, pure=False) for cols in parts
            ]
            found: list[Candidates] = []
            try:
                for done, future in enumerate(as_completed(futures), start=1):
                    found.append(future.result())
                    if progress is not None:
                        progress(done, len(parts), "distances")
            except BaseException:
                client.cancel(futures)
                raise
    finally:
        if local is not None:
            local.close()
    return Candidates().merged(found).mirrored(window)


__all__ = ["STRIP", "Job", "blocks", "local_cluster", "search", "search_block"]
