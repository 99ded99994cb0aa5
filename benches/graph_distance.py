"""Benchmark: the distance pass and the whole motion-graph build on the CMU salsa database.

Run by hand (not a test): ``python benches/graph_distance.py [--repeat N]``.

In the same run it times:

- **duet pass**: FK plus the all-pairs windowed distance with streaming local minima
  (`pyengine._core.transition_candidates`), every frame pair of every clip pair;
- **floor**: the same N x N inner products of (N x 5P) float32 features (P = joints) as numpy
  matrix multiplies over 2048-row tiles into one preallocated tile, never holding the whole
  output: the cost of the products alone, with nothing done with them;
- **whole build** (`build_graph`, default settings) and its peak memory (a child process's
  peak resident set size, Python and the loaded database included);
- **naive**: a straightforward per-pair numpy evaluation of the closed form on a random
  sample of pairs, extrapolated to all pairs;

and prints the ratios.
"""

from __future__ import annotations

import argparse
import json
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine import _core
from pyengine.library.graph import frames_in_window, joint_weights

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"
TILE = 2048


def floor(features: np.ndarray, joints: int, repeat: int) -> float:
    """numpy: [X|Z]·[X|Z]ᵀ, [X|-Z]·[Z|X]ᵀ and Y·Yᵀ over 2048-row tiles (best of `repeat`)."""
    p = joints
    x, y, z = features[:, :p], features[:, p : 2 * p], features[:, 2 * p : 3 * p]
    pairs = [
        (np.ascontiguousarray(np.hstack([x, z])), np.ascontiguousarray(np.hstack([x, z]))),
        (np.ascontiguousarray(np.hstack([x, -z])), np.ascontiguousarray(np.hstack([z, x]))),
        (np.ascontiguousarray(y), np.ascontiguousarray(y)),
    ]
    n = features.shape[0]
    out = np.empty((TILE, n), dtype=np.float32)
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for r0 in range(0, n, TILE):
            rows = min(TILE, n - r0)
            for left, right in pairs:
                np.matmul(left[r0 : r0 + rows], right.T, out=out[:rows])
        best = min(best, time.perf_counter() - t)
    return best


def naive_per_pair(
    positions: np.ndarray, starts: np.ndarray, w: np.ndarray, k: int, samples: int
) -> float:
    """Seconds per pair of a direct numpy evaluation of D (closed form, one pair at a time)."""
    rng = random.Random(0)
    ww = np.tile(w, k)
    big_w = ww.sum()
    t = time.perf_counter()
    for _ in range(samples):
        i, s = rng.choice(starts), rng.choice(starts)
        a = positions[i : i + k].reshape(-1, 3).astype(np.float64)
        b = positions[s : s + k].reshape(-1, 3).astype(np.float64)
        xb, zb = ww @ a[:, 0], ww @ a[:, 2]
        xb2, zb2 = ww @ b[:, 0], ww @ b[:, 2]
        ca = ww @ (a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]) - (xb * xb2 + zb * zb2) / big_w
        cb = ww @ (a[:, 0] * b[:, 2] - b[:, 0] * a[:, 2]) - (xb * zb2 - xb2 * zb) / big_w
        q1 = ww @ (a[:, 0] ** 2 + a[:, 2] ** 2) - (xb * xb + zb * zb) / big_w
        q2 = ww @ (b[:, 0] ** 2 + b[:, 2] ** 2) - (xb2 * xb2 + zb2 * zb2) / big_w
        _ = ww @ (a[:, 1] - b[:, 1]) ** 2 + q1 + q2 - 2 * np.hypot(ca, cb)
    return (time.perf_counter() - t) / samples


def child_build() -> None:
    """Run in a subprocess: build the salsa graph, print its time and peak memory as JSON."""
    db = pyengine.Database.load(SALSA)
    t = time.perf_counter()
    g = pyengine.build_graph(db, progress=False)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"seconds": seconds, "peak_bytes": peak, "report": pyengine.graph_report(g)}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--samples", type=int, default=3000, help="pairs for the naive estimate")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child_build()
        return
    if not SALSA.is_dir():
        sys.exit(f"the salsa data is not at {SALSA}")
    db = pyengine.Database.load(SALSA)
    motions = [c.motion for c in db]
    n = db.total_frames
    joints = len(db.joint_names)
    k = frames_in_window(db.frame_time)
    w = joint_weights(db.joint_names)
    print(f"CMU salsa: {len(motions)} clips, {n} frames, {joints} joints, window {k} frames")

    positions = np.concatenate([m.global_positions() for m in motions])
    sw = np.sqrt(np.array(w, dtype=np.float32))
    feats = np.concatenate(
        [positions[:, :, 0] * sw, positions[:, :, 1] * sw, positions[:, :, 2] * sw], axis=1
    ).astype(np.float32)
    # Interleaved, best of `repeat` each: a shared machine's load then hits both alike.
    passes, floors = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        minima, pairs = _core.transition_candidates(motions, k, w, k)
        passes.append(time.perf_counter() - t)
        floors.append(floor(feats, joints, 1))
    duet, fl = min(passes), min(floors)
    print(f"duet distance pass   {duet:8.3f} s  ({pairs} valid pairs, {len(minima)} local minima)")
    print(f"numpy GEMM floor     {fl:8.3f} s  (N x N x 5P products over {TILE}-row tiles)")
    ratios = sorted(p / f for p, f in zip(passes, floors, strict=True))
    print(f"  pass / floor per interleaved run: {', '.join(f'{r:.2f}' for r in ratios)}")

    starts = []
    base = 0
    for m in motions:
        starts.extend(range(base, base + m.num_frames - k + 1))
        base += m.num_frames
    per_pair = naive_per_pair(positions, np.array(starts), np.array(w), k, args.samples)
    naive = per_pair * pairs
    print(f"naive per-pair numpy {naive:8.1f} s  (extrapolated from {args.samples} pairs)")

    child = subprocess.run(
        [sys.executable, __file__, "--child"], capture_output=True, text=True, check=True
    )
    built = json.loads(child.stdout)
    print(
        f"whole build          {built['seconds']:8.3f} s  "
        f"(peak memory {built['peak_bytes'] / 2**20:.0f} MiB, whole process)"
    )
    for line in built["report"]:
        print(f"    {line}")
    print(f"ratio pass / floor      {duet / fl:6.2f}x  (target <= 2)")
    print(f"ratio naive / pass      {naive / duet:6.0f}x")
    print(f"ratio build / pass      {built['seconds'] / duet:6.2f}x")


if __name__ == "__main__":
    main()
