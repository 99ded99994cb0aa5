"""Benchmark: the music (issue 14), on generated audio and motion whose beats are known.

Run by hand (not a test): ``python benches/music.py [--quick]``; librosa (``pip install
duet[bench]``) is the peer. Measures, each figure printed with its target:

- phase lock: for drum tracks from 90 to 150 BPM and one drifting by 4% over a minute, the
  embedded takes time-stretched to a tempo 5% off the track's (so the warp has work to do),
  built measure-synchronous, and the engine with the audio clock on the track. Measure
  boundaries from 8 s on against the true downbeats (median, 95th percentile), the lock
  time, and the fastest joint against the recordings' own (sped up by the band at most);
- the live tracker (the audio clock as the engine reads it, every 10 ms): beat times against
  the truth, how long after each beat the clock has it, tempo error after lock, cost as a
  share of one core; librosa's offline `beat_track` on the same audio, in the same run;
- motion: the performer clock's tempo on the embedded takes, the claps' tempo and downbeat
  on the clapped takes.
"""

from __future__ import annotations

import argparse
import itertools
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import pyengine
from pyengine import _core
from pyengine.music.audio import AudioFileClock, write_wav
from pyengine.music.clock import PerformerClock
from pyengine.paths import default_data_dir

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from data.music import drum_track  # noqa: E402

RATE = 16000
SECONDS = 60.0
BAND = _core.PHASE_LOCK["band"]


def stretched_graph(bpm: float, folder: Path) -> pyengine.MotionGraph:
    """The embedded takes (120 BPM) played at ``bpm``: the same frames with a frame time
    scaled, resampled to 100 fps by the database, built measure-synchronous."""
    src = default_data_dir()
    scale = 120.0 / bpm
    out = folder / f"takes-{bpm:.2f}"
    out.mkdir()
    lines = ["[database]", "frame_rate = 100", ""]
    for clip in pyengine.Database.from_manifest(src / "manifest.toml"):
        text = Path(clip.source).read_text()
        text = re.sub(
            r"Frame Time:\s*([0-9.eE+-]+)",
            lambda m: f"Frame Time: {float(m.group(1)) * scale:.9f}",
            text,
        )
        name = Path(clip.source).name
        (out / name).write_text(text)
        lines += ["[[clip]]", f'file = "{name}"', 'unit = "cm"', f"bpm = {bpm:.6f}", ""]
    (out / "manifest.toml").write_text("\n".join(lines))
    db = pyengine.Database.from_manifest(out / "manifest.toml")
    return pyengine.build_graph(db, measure=True, progress=False)


def joint_peak(positions: np.ndarray, dt: float) -> float:
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=2).max() / dt)


def phase_lock(track: Path, downbeats: np.ndarray, graph: pyengine.MotionGraph) -> dict[str, Any]:
    dt = graph.frame_time
    eng = pyengine.Engine(graph, seed=1, clock=AudioFileClock(track, loop=False))
    snaps: list[pyengine.TickSnapshot] = []
    with eng.subscribe(snaps.append):
        eng.step(round(SECONDS / dt))
    times = []
    for a, b in itertools.pairwise(snaps):
        if b.measure is not None and a.measure is not None and b.measure > a.measure:
            pa, pb = a.measure_phase or 0.0, b.measure_phase or 0.0
            times.append(a.time + (1.0 - pa) / (pb + 1.0 - pa) * dt)
    t = np.array(times)
    err = np.array([x - downbeats[np.argmin(np.abs(downbeats - x))] for x in t])
    late = np.abs(err[t > 8.0])
    locked = next((float(x) for x, e in zip(t, err, strict=True) if abs(e) < 0.02), float("nan"))
    positions = np.stack([s.positions for s in snaps])
    rates = np.array([s.warp for s in snaps])
    return {
        "median": float(np.median(late)),
        "p95": float(np.percentile(late, 95)),
        "locked": locked,
        "peak": joint_peak(positions, dt),
        "rate": (float(rates.min()), float(rates.max())),
    }


def live_tracker(track: Path, beats: np.ndarray, true_bpm: Any) -> dict[str, Any]:
    clock = AudioFileClock(track, loop=False)
    t0 = time.process_time()
    states = [clock.read(i * 0.01) for i in range(round(SECONDS / 0.01))]
    cpu = time.process_time() - t0
    late = [s for s in states if s is not None and s.time >= 8.0]
    delays = []
    for b in beats[(beats > 10.0) & (beats < SECONDS - 1.0)]:
        for s in late:
            last = s.downbeat + np.floor(s.beat) * 60.0 / s.bpm
            if s.time >= b - 0.02 and abs(last - b) < 0.02:
                delays.append(s.time - b)
                break
    heard = np.array(clock.tracker.beat_times or [], dtype=float)
    if not len(heard):
        heard = np.array([np.nan])
    tempo_err = [abs(s.bpm / true_bpm(s.time) - 1.0) for s in late]
    return {
        "delay": float(np.median(delays)) if delays else float("nan"),
        "tempo": float(np.median(tempo_err)),
        "cpu": cpu / SECONDS,
    }


def librosa_beats(samples: np.ndarray, beats: np.ndarray) -> dict[str, Any] | None:
    try:
        import librosa
    except ImportError:
        return None
    t0 = time.process_time()
    tempo, frames = librosa.beat.beat_track(y=samples.astype(np.float32), sr=RATE, units="time")
    cpu = time.process_time() - t0
    found = np.asarray(frames)
    found = found[found > 8.0]
    err = np.array([abs(f - beats[np.argmin(np.abs(beats - f))]) for f in found])
    return {
        "bpm": float(np.atleast_1d(tempo)[0]),
        "median": float(np.median(err)) if len(err) else float("nan"),
        "cpu": cpu / SECONDS,
    }


def ours_offline(clock_track: Path, beats: np.ndarray) -> float:
    """Median error of the tracker's own beats (as heard, from 8 s on)."""
    from pyengine.music.audio import BeatTracker, read_wav

    samples, rate = read_wav(clock_track)
    tracker = BeatTracker(rate, keep_beats=True)
    tracker.feed(samples)
    heard = np.array([b for b in tracker.beat_times or [] if b > 8.0])
    err = [abs(h - beats[np.argmin(np.abs(beats - h))]) for h in heard]
    return float(np.median(err))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three tracks instead of six")
    args = ap.parse_args()
    tracks = [(90.0, 0.0), (105.0, 0.0), (120.0, 0.0), (135.0, 0.0), (150.0, 0.0), (120.0, 0.04)]
    if args.quick:
        tracks = [(90.0, 0.0), (150.0, 0.0), (120.0, 0.04)]
    source_peak = max(
        joint_peak(c.motion.global_positions(), 0.01) for c in pyengine.load_default_database()
    )
    print(
        f"phase lock band +-{100 * BAND:.0f}%, the dancer's recordings 5% faster than the "
        f"track, {SECONDS:.0f} s; the music starts with the show (downbeat at 0 s) or a "
        "third of a measure later (the dancer has to catch up)"
    )
    print(
        "track              start | boundaries from 8 s: median  p95 (20 / 40 ms) | "
        "within 20 ms from | peak joint speed"
    )
    rows = []
    graphs: dict[float, pyengine.MotionGraph] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for bpm, drift in tracks:
            name = f"{bpm:.0f} BPM" + (f" +{100 * drift:.0f}%/min" if drift else "")
            dancer = bpm * 1.05
            if dancer not in graphs:
                graphs[dancer] = stretched_graph(dancer, folder)
            # The recordings' own fastest joint at the dancer's tempo.
            peak_src = source_peak * dancer / 120.0
            for late_start in (False, True):
                first = 4 * 60.0 / bpm / 3 if late_start else 0.0
                samples, beats, downbeats = drum_track(
                    bpm, SECONDS, RATE, drift=drift, first_downbeat=first
                )
                path = folder / f"drums-{bpm:g}-{drift:g}-{first:.3f}.wav"
                write_wav(path, samples, RATE)
                lock = phase_lock(path, downbeats, graphs[dancer])
                print(
                    f"{name:16} {first:6.2f} s | {1000 * lock['median']:24.1f} "
                    f"{1000 * lock['p95']:6.1f}{'':14}| {lock['locked']:10.1f} s     | "
                    f"{lock['peak'] / peak_src:4.2f}x source (<= {1 + BAND:.2f}), rate "
                    f"{lock['rate'][0]:.3f}..{lock['rate'][1]:.3f}"
                )

            def true_bpm(t: float, bpm: float = bpm, drift: float = drift) -> float:
                return bpm * (1.0 + drift * t / SECONDS)

            live = live_tracker(path, beats, true_bpm)  # the late start's track
            peer = librosa_beats(samples, beats)
            rows.append((name, live, peer, ours_offline(path, beats)))
    print()
    print("live tracker (aubio, causal) vs librosa beat_track (offline), same audio")
    print("track            | beat known after | tempo err | beat err | cost/core | librosa")
    for name, live, peer, own in rows:
        lib = (
            "not installed"
            if peer is None
            else f"{peer['bpm']:.1f} BPM, beat err {1000 * peer['median']:.1f} ms, "
            f"cost {100 * peer['cpu']:.2f}%"
        )
        print(
            f"{name:16} | {1000 * live['delay']:8.1f} ms (30) | {100 * live['tempo']:6.2f}% (1)"
            f" | {1000 * own:5.1f} ms | {100 * live['cpu']:5.2f}% (5) | {lib}"
        )
    print()
    print("motion")
    db = pyengine.load_default_database()
    for clip in db:
        pos = clip.motion.global_positions()
        clock = PerformerClock(4)
        states = []
        for f in range(len(pos)):
            t = f * db.frame_time
            clock.observe(t, pos[f])
            states.append(clock.read(t))
        late = [s.bpm for s in states[700:] if s is not None]
        tempo = statistics.median(late) if late else float("nan")
        print(f"  performer clock on {clip.name:16} {tempo:7.2f} BPM ({tempo / 120 - 1:+.2%})")
    music = pyengine.Database.from_manifest(default_data_dir() / "music" / "manifest.toml")
    for b in music.detect_beats():
        assert b.bpm is not None
        assert b.first_downbeat is not None
        print(
            f"  claps in {b.clip:16} {b.bpm:.3f} BPM ({b.bpm / (1200 / 11) - 1:+.3%}, target 0.5%),"
            f" downbeat {1000 * (b.first_downbeat - 0.55):+.1f} ms (one frame: 10 ms)"
        )


if __name__ == "__main__":
    main()
