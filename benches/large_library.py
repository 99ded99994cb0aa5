"""Benchmark: a free graph of a 300,000-frame library, against the matrix-multiply floor.

Run by hand (not a test; about 15 minutes on 2 cores): ``python benches/large_library.py``.

The library is the CMU salsa takes played at ten speeds (0.85x to 1.3x, none at 1x), so its
frames are new poses, not copies: about 328,000 frames at 120 fps, 45 minutes of dance. In
the same run it measures:

- **the whole build** (`build_graph`, default settings) in a child process, with its peak
  memory (the child's peak resident set: Python, the database and the graph included;
  target under 3 GB), and the peak once the graph is saved (streamed out section by section);
- **the floor**: numpy (its BLAS, all cores) multiplying the same N x N x 5P float32
  features in 4096 x 4096 tiles into one preallocated tile, nothing done with the products
  (target: the build within 2.5x of it). The build computes half the matrix (it is
  symmetric), the floor all of it: the ratio counts that saving;
- **loading the graph file** the build wrote (target: well under a second).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from takes import time_warped

import pyengine
from pyengine.library.graph import joint_weights

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"
SPEEDS = (0.85, 0.9, 0.95, 1.05, 1.1, 1.15, 1.2, 1.25, 1.3, 1.35)
TILE = 4096


def library() -> pyengine.Database:
    """The salsa takes at every speed of `SPEEDS`."""
    salsa = pyengine.Database.load(SALSA)
    db = pyengine.Database(salsa.frame_time, reference=salsa.reference)
    for speed in SPEEDS:
        for c in salsa:
            db.add(time_warped(c.motion, speed), name=f"{c.name}@{speed:g}", unit="m")
    return db


def floor(db: pyengine.Database) -> float:
    """Seconds numpy takes for the N x N products of [X|Z]·[X|Z]ᵀ, [X|-Z]·[Z|X]ᵀ, Y·Yᵀ."""
    positions = np.concatenate([c.motion.global_positions() for c in db])
    sw = np.sqrt(np.array(joint_weights(db.joint_names), dtype=np.float32))
    x, y, z = (np.ascontiguousarray(positions[:, :, a] * sw) for a in range(3))
    pairs = [
        (np.hstack([x, z]), np.hstack([x, z])),
        (np.hstack([x, -z]), np.hstack([z, x])),
        (y, y),
    ]
    n = positions.shape[0]
    out = np.empty((TILE, TILE), dtype=np.float32)
    t = time.perf_counter()
    for r0 in range(0, n, TILE):
        r1 = min(n, r0 + TILE)
        for c0 in range(0, n, TILE):
            c1 = min(n, c0 + TILE)
            for left, right in pairs:
                np.matmul(left[r0:r1], right[c0:c1].T, out=out[: r1 - r0, : c1 - c0])
    return time.perf_counter() - t


def child(path: str) -> None:
    """In a subprocess: build the library's graph, save it, print time and peak memory."""
    db = library()
    t = time.perf_counter()
    g = pyengine.build_graph(db, progress=False)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    pyengine.save_graph(g, path)
    saved = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out = {"seconds": seconds, "peak": peak, "saved": saved, "report": pyengine.graph_report(g)}
    print(json.dumps(out | {"frames": db.total_frames}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", metavar="GRAPH", help=argparse.SUPPRESS)
    ap.add_argument(
        "--no-floor",
        action="store_true",
        help="skip the floor (half the run): build, memory and loading only",
    )
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    if not SALSA.is_dir():
        sys.exit(f"the salsa data is not at {SALSA}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "library.duetgraph"
        run = subprocess.run(
            [sys.executable, __file__, "--child", str(path)],
            capture_output=True,
            text=True,
            check=True,
        )
        built = json.loads(run.stdout)
        frames = built["frames"]
        print(f"library: the salsa takes at {len(SPEEDS)} speeds, {frames} frames")
        print(
            f"whole build      {built['seconds']:8.1f} s  "
            f"(peak memory {built['peak'] / 2**30:.2f} GiB, target < 3; "
            f"{built['saved'] / 2**30:.2f} GiB once saved)"
        )
        for line in built["report"]:
            print(f"    {line}")
        size = path.stat().st_size
        loads = []
        for _ in range(3):
            t = time.perf_counter()
            pyengine.load_graph(path)
            loads.append(time.perf_counter() - t)
        print(f"graph file {size / 2**20:.0f} MiB: load {min(loads):.3f} s (target well under 1)")
    if args.no_floor:
        return
    fl = floor(library())
    print(f"numpy GEMM floor {fl:8.1f} s  (N x N x 5P products, {TILE}-square tiles)")
    print(f"ratio build / floor {built['seconds'] / fl:.2f}x (target <= 2.5)")


if __name__ == "__main__":
    main()
