"""Benchmark: adding one 20-second take to the salsa graph against building it all again.

Run by hand (not a test): ``python benches/incremental.py [--repeat N]``.

The database is every CMU salsa take but the longest; the new take is that one slowed to
20 seconds (so none of its frames are already in the graph, and it is a take a dancer
could dance). In the same run it times, best of
``--repeat``:

- **full**: `build_graph` of the database with the new take;
- **add**: `extend_graph` of the graph without it (built once beforehand, not timed);

checks that the two graphs are the same byte for byte, and prints the ratio (target: adding
costs under 10% of a full build). It also times saving and loading the graph file.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from takes import time_warped

import pyengine
from pyengine import Database, build_graph, extend_graph
from pyengine.library.graph import dumps_graph, load_graph, save_graph

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"
SECONDS = 20.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if not SALSA.is_dir():
        sys.exit(f"the salsa data is not at {SALSA}")
    db = Database.load(SALSA)
    clips = list(db)
    held = max(clips, key=lambda c: c.num_frames)
    frames = round(SECONDS / db.frame_time)
    base = Database(db.frame_time, reference=db.reference)
    for c in clips:
        if c is not held:
            base.add(c.motion, name=c.name, unit="m")
    new = Database(db.frame_time, reference=db.reference)
    slow = time_warped(held.motion, (frames - 1) / (held.num_frames - 1))
    new.add(slow, name=f"{held.name}-20s", unit="m")
    everything = Database(db.frame_time, reference=db.reference)
    for part in (base, new):
        for c in part:
            everything.add(c.motion, name=c.name, unit="m")
    print(
        f"CMU salsa: {len(base)} takes, {base.total_frames} frames; adding {new[0].name} "
        f"({frames} frames, {SECONDS:g} s at {db.frame_rate:.0f} fps)"
    )
    graph = build_graph(base, progress=False)

    fulls, adds = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        full = build_graph(everything, progress=False)
        fulls.append(time.perf_counter() - t)
        t = time.perf_counter()
        added = extend_graph(graph, new, progress=False)
        adds.append(time.perf_counter() - t)
    same = dumps_graph(full) == dumps_graph(added)
    f, a = min(fulls), min(adds)
    n_old, n = base.total_frames, everything.total_frames
    share = 1 - n_old * n_old / (n * n)
    print(f"full build          {f:7.3f} s  ({n} frames)")
    print(f"add the take        {a:7.3f} s  (new pairs are {share:.1%} of all pairs)")
    print(f"  the same graph byte for byte: {same}")
    print(f"ratio add / full    {a / f:7.1%}  (target < 10%)")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "salsa.duetgraph"
        t = time.perf_counter()
        save_graph(added, path)
        saved = time.perf_counter() - t
        t = time.perf_counter()
        load_graph(path)
        loaded = time.perf_counter() - t
        size = path.stat().st_size
    print(f"graph file          {size / 2**20:7.1f} MiB: save {saved:.3f} s, load {loaded:.3f} s")
    for line in pyengine.graph_report(added)[:5]:
        print(f"    {line}")
    if not same:
        sys.exit("the added graph differs from the full build")


if __name__ == "__main__":
    main()
