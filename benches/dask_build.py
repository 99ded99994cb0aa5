"""Benchmark: the all-pairs search of the salsa database on local Dask clusters.

Run by hand (not a test): ``pip install -e '.[cluster]' && python benches/dask_build.py``.

In the same run, best of ``--repeat``: the single-process search (`PairSearch` over the whole
upper half, all cores) and `pyengine.library.distributed.search` on local clusters of 1, 2, ...
``--workers`` processes sharing this machine's cores (`pyengine.library.distributed.local_cluster`,
each started beforehand; the time includes connecting, sending the positions, the strips and
merging). Prints the
throughput in strips (512 columns) per second, the ratio to one process (target: two workers
reach at least 0.8x), and checks that every result is the single-process one.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import pyengine
from pyengine import _core, distributed
from pyengine.library.graph import frames_in_window, joint_weights

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if not SALSA.is_dir():
        sys.exit(f"the salsa data is not at {SALSA}")
    db = pyengine.Database.load(SALSA)
    motions = [c.motion for c in db]
    k = frames_in_window(db.frame_time)
    w = joint_weights(db.joint_names)
    cores = os.cpu_count() or 1
    positions = _core.PairSearch.positions_of(motions)
    search = _core.PairSearch(positions, w, k, k)
    n = search.frames
    strips = n / 512
    print(f"CMU salsa: {n} frames, {cores} cores, {strips:.0f} strips of 512 columns")

    def one() -> _core.Candidates:
        return search.candidates((0, n), (0, n))

    best = float("inf")
    for _ in range(args.repeat):
        t = time.perf_counter()
        want = one().mirrored(k)
        best = min(best, time.perf_counter() - t)
    print(f"one process           {best:7.3f} s  {strips / best:7.1f} strips/s")
    base = best
    for workers in range(1, args.workers + 1):
        with distributed.local_cluster(workers) as cluster:
            best = float("inf")
            for _ in range(args.repeat):
                t = time.perf_counter()
                got = distributed.search(motions, w, k, k, cluster=cluster.scheduler_address)
                best = min(best, time.perf_counter() - t)
                if got.to_bytes() != want.to_bytes():
                    sys.exit(f"{workers} workers found other candidates")
        print(
            f"{workers} worker{'s' if workers > 1 else ' '} (Dask)      {best:7.3f} s  "
            f"{strips / best:7.1f} strips/s  {base / best:5.2f}x one process  (identical)"
        )
    print("target: 2 workers >= 0.8x one process")


if __name__ == "__main__":
    main()
