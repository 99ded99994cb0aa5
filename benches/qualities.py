"""Benchmark: qualities of movement (issue 15) for a 43-joint frame (the CMU salsa skeleton;
the embedded one if the salsa takes are absent).

Run by hand (not a test): ``python benches/qualities.py``. Measures, with the target of
20 us a frame for all qualities of a 43-joint performer frame:

- the live tracker (`_core.QualityTracker.observe`, smoothed, one call per frame through the
  binding, as the engine calls it for every performer pose);
- a whole take at once (`Motion.qualities`: FK and every frame's qualities in the core);
- the same definitions in numpy, one frame at a time, in the same run (the peer; without
  the tempo, which needs the stream's history).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine import _core

ROOT = Path(__file__).resolve().parents[1]
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa" / "60_02_scaled.bvh"


def numpy_frame(
    p: np.ndarray, prev: np.ndarray, ext: list[int], pairs: np.ndarray, size: float, dt: float
) -> tuple[float, float, float, float]:
    c = p.mean(axis=0)
    energy = float(np.linalg.norm(p - prev, axis=1).mean() / size / dt)
    expansion = float(np.linalg.norm(p[ext] - c, axis=1).mean() / size)
    level = float(0.5 * (p[0, 1] + p[4, 1]) / size)
    axis = p[pairs[:, 1]].sum(axis=0) - p[pairs[:, 0]].sum(axis=0)
    axis[1] = 0.0
    axis /= np.linalg.norm(axis)
    r = p[pairs[:, 1]]
    mirrored = r - 2.0 * ((r - c) @ axis)[:, None] * axis
    symmetry = float(1.0 - np.linalg.norm(p[pairs[:, 0]] - mirrored, axis=1).mean() / size)
    return energy, expansion, level, symmetry


def main() -> None:
    if SALSA.is_file():
        m = pyengine.load_bvh(SALSA)
        where = SALSA.name
    else:
        m = next(iter(pyengine.load_default_database())).motion
        where = "the embedded take (salsa absent)"
    pos = m.global_positions()
    frames, joints = pos.shape[:2]
    print(f"{where}: {frames} frames of {joints} joints")
    tracker = _core.QualityTracker(m.joint_names, pos[0])
    for f in range(min(frames, 200)):  # warm up
        tracker.observe(f * m.frame_time, pos[f])
    t0 = time.perf_counter()
    for f in range(frames):
        tracker.observe(1.0 + f * m.frame_time, pos[f])
    live = (time.perf_counter() - t0) / frames
    t0 = time.perf_counter()
    reps = 5
    for _ in range(reps):
        m.qualities()
    take = (time.perf_counter() - t0) / reps / frames
    ext = tracker.extremities
    pairs = np.array(tracker.pairs)
    size = tracker.size
    t0 = time.perf_counter()
    for f in range(1, frames):
        numpy_frame(pos[f].astype(np.float64), pos[f - 1], ext, pairs, size, m.frame_time)
    peer = (time.perf_counter() - t0) / (frames - 1)
    print(f"live tracker, one frame         {1e6 * live:7.2f} us  (target < 20)")
    print(f"whole take, per frame (with FK) {1e6 * take:7.2f} us")
    print(f"numpy, one frame                {1e6 * peer:7.2f} us  ({peer / live:.1f}x the tracker)")


if __name__ == "__main__":
    main()
