"""Benchmark: gestures (issue 15).

Run by hand (not a test): ``python benches/gestures.py``. Prints, with the issue's targets:

- recognition: three gestures (both arms raised, the right arm raised, a clap), recorded from
  six stances of the follow's salsa take 61_01 and made in every other salsa take about every
  5 s (`tests.gestures`), four times over: the share recognised within 0.5 s of their end
  (target 90%), the delay, the false triggers; then false triggers per 10 minutes of salsa
  without gestures (the takes as danced, mirrored and played backwards; target at most 1).
  Without the salsa folder, the embedded takes instead.
- cost: the spotter's time per performer frame (43 joints, 18 templates) in the core,
  against numpy in the same run doing the same warping update on vectors of the same size
  (the open-begin DTW column of each template, one sample every 0.05 s).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine import _core

ROOT = Path(__file__).resolve().parents[1]
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa"
sys.path.insert(0, str(ROOT))

from tests.gestures import GESTURES, gesture_frames, trial  # noqa: E402
from tests.reference import rest_of  # noqa: E402


def templates(m: _core.Motion, frames: list[int]) -> list[_core.GestureTemplate]:
    return [
        _core.GestureTemplate(
            n, m.joint_names, rest_of(m), gesture_frames(m, f, n, s), m.frame_time
        )
        for f in frames
        for n, s in GESTURES.items()
    ]


def numpy_spring(stream: np.ndarray, tpls: list[np.ndarray]) -> None:
    """The same open-begin DTW column update as the core's, in numpy, per sample."""
    cols = [np.full(len(t) + 1, np.inf) for t in tpls]
    for x in stream:
        for c, t in zip(cols, tpls, strict=True):
            d = np.linalg.norm(t - x, axis=1)
            prev = c.copy()
            c[0] = 0.0
            for i in range(1, len(t) + 1):
                c[i] = d[i - 1] + min(prev[i - 1], prev[i], c[i - 1])


def main() -> None:
    if SALSA.is_dir():
        db = pyengine.Database.load(SALSA)
        source, frames, where = "61_01_scaled", [200, 500, 800, 1100, 1400, 1700], "salsa"
    else:
        db = pyengine.load_default_database()
        source, frames, where = "party", [100, 250, 400, 550, 700, 850], "embedded takes"
    tpls = templates(db[source].motion, frames)
    got = trial(db, tpls, source)
    hits, false, delays, clean, minutes = got.hits, got.false, got.delays, got.clean, got.minutes
    print(f"{where}: {len(hits)} gestures made, {len(tpls)} templates from {source}")
    print(
        f"  recognised within 0.5 s of their end: {100 * np.mean(hits):.1f}% (target 90%); "
        f"delay after the end median {np.median(delays):.2f} s, max {max(delays):.2f} s; "
        f"{false} false triggers in the spliced takes"
    )
    print(
        f"  without gestures: {clean} false triggers in {minutes:.1f} minutes = "
        f"{clean / minutes * 10:.2f} per 10 minutes (target at most 1)"
    )
    per_frame = got.seconds / got.frames
    joints = db[source].motion.num_joints
    lengths = [round(t.duration / 0.05) for t in tpls]
    rng = np.random.default_rng(0)
    fake = [rng.normal(size=(k, 28)) for k in lengths]
    stream = rng.normal(size=(200, 28))
    start = time.perf_counter()
    numpy_spring(stream, fake)
    numpy_per_sample = (time.perf_counter() - start) / len(stream)
    # One sample every 0.05 s: at 120 fps, one sample for every six frames.
    frame_rate = 1 / db[source].motion.frame_time
    numpy_per_frame = numpy_per_sample * 20 / frame_rate
    print(
        f"  cost: {per_frame * 1e6:.2f} us per {joints}-joint frame at {frame_rate:.0f} fps "
        f"with {len(tpls)} templates (numpy, the same update: {numpy_per_frame * 1e6:.0f} us, "
        f"{numpy_per_frame / per_frame:.0f}x)"
    )


if __name__ == "__main__":
    main()
