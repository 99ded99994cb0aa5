"""Distributed graph builds on Dask: the all-pairs search's column blocks on a cluster.

A free graph's cost is its all-pairs search. The core computes any block of the distance
matrix's upper half bit for bit the same wherever it runs (`pyengine._core.PairSearch`), so
the columns are cut into strips, each worker thread runs the same Rust kernel on a strip at
a time, and the driver merges what they found: the graph is identical to a
single-machine build. The rest of the build (thresholds, blends, pruning, annotations) is
cheap and stays on the driver.

`search` is what `pyengine.library.graph.build_graph` calls with ``cluster=`` or ``workers=``. Each
worker holds the joint positions (sent once) and the prepared search (made once, cached by
job); what it sends back is a strip's candidates. Memory per worker is the positions and the
prepared features (about 0.5 KB a frame for a 31-joint skeleton) plus a few megabytes per
strip in progress, whatever the database's size.
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pyengine._core import Candidates, PairSearch
from pyengine.system import keep_heap

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from distributed import Client, LocalCluster

    from pyengine._core import Motion

CONNECT_TIMEOUT = 5.0
"""Seconds to reach a Dask scheduler (a wrong address, or something that is not one, fails
within them)."""


def max_workers() -> int:
    """The most local workers a build may start: this machine's cores (each worker runs a
    strip per core it has; more would only compete for them, and cost memory)."""
    return os.cpu_count() or 1


def check_workers(workers: int) -> None:
    """ValueError unless a local cluster of ``workers`` can be made (1 to `max_workers`)."""
    most = max_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= most:
        raise ValueError(
            f"a local cluster has 1 to {most} workers (this machine's cores), not {workers!r}"
        )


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
    every call, so each then costs page faults (the search ran 1.5x slower). Raising both
    thresholds keeps those buffers on the heap (`pyengine.system.keep_heap`, glibc only)."""
    keep_heap()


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
    if cluster is None:
        assert workers is not None
        check_workers(workers)
    positions = PairSearch.positions_of(list(motions))
    frames = sum(p.shape[0] for p in positions)
    job = Job(uuid.uuid4().hex, positions, list(weights), window, band)
    local = None
    where: str | LocalCluster
    if cluster is None:
        assert workers is not None
        where = local = local_cluster(workers)
    else:
        where = cluster
    try:
        with _client(Client, where) as client:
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


def _client(make: Callable[..., Client], where: str | LocalCluster) -> Client:
    """A Dask client of ``where``; a scheduler that does not answer as one (a closed port, a
    web server, a silent listener, a bad host) is an OSError within `CONNECT_TIMEOUT`."""
    if not isinstance(where, str):
        return make(where)
    try:
        _probe(where)
        return make(where, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as e:
        detail = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise OSError(
            f"no Dask scheduler answered at {where} within {CONNECT_TIMEOUT:g} s ({detail}): "
            "is `dask scheduler` running there, and is it its address (tcp://HOST:8786)?"
        ) from None


def _probe(address: str) -> None:
    """Check that ``address`` speaks as a Dask scheduler does when a connection opens: it
    sends its handshake, a length (eight bytes) and that many bytes. Dask's own client waits
    forever on a listener that says nothing, and takes the first bytes of a web server's
    answer for the length of a message of exabytes; this says so within `CONNECT_TIMEOUT`.
    Addresses other than ``tcp://`` are left to Dask."""
    import socket
    import struct
    import time

    scheme, sep, rest = address.rpartition("://")
    if sep and scheme != "tcp":
        return
    host, _, port = rest.rpartition(":")
    if not port.isdigit():
        raise ValueError(f"{address!r} has no port (tcp://HOST:8786)")
    deadline = time.monotonic() + CONNECT_TIMEOUT

    def left() -> float:
        return max(0.01, deadline - time.monotonic())

    with socket.create_connection((host.strip("[]"), int(port)), timeout=left()) as sock:

        def read(n: int) -> bytes:
            got = b""
            while len(got) < n:
                sock.settimeout(left())
                try:
                    chunk = sock.recv(min(n - len(got), 1 << 16))
                except TimeoutError:
                    raise TimeoutError("it accepted the connection and said nothing") from None
                if not chunk:
                    raise OSError("it closed the connection without a handshake")
                got += chunk
            return got

        (size,) = struct.unpack("<Q", read(8))
        if not 0 < size <= 1 << 20:
            raise ValueError("what it sent is not a Dask handshake")
        read(size)


__all__ = [
    "CONNECT_TIMEOUT",
    "STRIP",
    "Job",
    "blocks",
    "check_workers",
    "local_cluster",
    "max_workers",
    "search",
    "search_block",
]
