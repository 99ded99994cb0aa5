"""Phase lock (issue 14): in a measure-synchronous graph the engine time-warps playback so
that the dancer's measure boundaries land on the live downbeats. Boundaries are found from
the snapshots (the measure phase crossing 1, interpolated within the tick) and compared with
the clock's own beat grid or with the true downbeats of a generated drum track; the pose
speed is compared with the recordings' own."""

from __future__ import annotations

import io
import itertools
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from rich.console import Console

import pyengine
from frontends import monitor
from pyengine import _core
from pyengine.cli import main
from pyengine.music.audio import AudioFileClock, default_track, write_wav
from pyengine.music.clock import FixedClock, TapClock
from tests.conftest import music, telemetry

if TYPE_CHECKING:
    from pathlib import Path

BAND = _core.PHASE_LOCK["band"]


def run(engine: pyengine.Engine, ticks: int) -> list[pyengine.TickSnapshot]:
    snaps: list[pyengine.TickSnapshot] = []
    with engine.subscribe(snaps.append):
        engine.step(ticks)
    return snaps


def boundaries(snaps: list[pyengine.TickSnapshot], dt: float) -> np.ndarray:
    """Times the dancer's measure phase crossed 1."""
    out = []
    for a, b in itertools.pairwise(snaps):
        assert a.measure is not None
        assert b.measure is not None
        if b.measure > a.measure:
            pa, pb = a.measure_phase, b.measure_phase
            assert pa is not None
            assert pb is not None
            out.append(a.time + (1.0 - pa) / (pb + 1.0 - pa) * dt)
    return np.array(out)


def to_grid(times: np.ndarray, first: float, period: float) -> np.ndarray:
    """Signed seconds from each time to the nearest point of ``first + k * period``."""
    return ((times - first) / period + 0.5) % 1.0 * period - 0.5 * period


def peak_joint_speed(snaps: list[pyengine.TickSnapshot], dt: float) -> float:
    p = np.stack([s.positions for s in snaps])
    return float(np.linalg.norm(np.diff(p, axis=0), axis=2).max() / dt)


def source_peak(db: pyengine.Database) -> float:
    return max(
        float(np.linalg.norm(np.diff(c.motion.global_positions(), axis=0), axis=2).max())
        / db.frame_time
        for c in db
    )


@pytest.mark.parametrize(("bpm", "downbeat"), [(126.0, 0.6), (110.0, 1.3), (120.0, 0.05)])
def test_measures_land_on_a_fixed_clocks_downbeats(
    measure_graph: pyengine.MotionGraph, bpm: float, downbeat: float
) -> None:
    dt = measure_graph.frame_time
    clock = FixedClock(bpm, 4, downbeat=downbeat)
    snaps = run(pyengine.Engine(measure_graph, seed=4, clock=clock), 3000)
    period = 4 * 60.0 / bpm
    times = boundaries(snaps, dt)
    err = to_grid(times[times > 15.0], downbeat, period)
    assert len(err) >= 6
    assert np.abs(err).max() < 0.005, err
    # The rate: the tempo ratio once locked, never out of the band, never a jump.
    rates = np.array([s.warp for s in snaps])
    assert np.all(np.abs(rates - 1.0) <= BAND + 1e-12)
    assert np.abs(np.diff(rates)).max() < 0.01
    assert rates[-1] == pytest.approx(2.0 / period, abs=2e-3)
    last = snaps[-1]
    assert last.phase_locked
    assert last.phase_error is not None
    assert abs(last.phase_error) < 0.005
    assert last.phase_error == pytest.approx(err[-1], abs=0.01)
    # The monitor says so, with the rate and the error.
    tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
    console = Console(width=100, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(last, tel, 100, 30))
    text = console.export_text()
    assert f"phase lock locked  rate {100 * last.warp:.1f}%" in text
    early = next((s for s in snaps if s.phase_locked and abs(s.phase_error or 0) > 0.05), None)
    if early is not None:
        console.print(monitor.render(early, tel, 100, 30))
        assert "phase lock locking" in console.export_text()


def test_a_warped_dance_moves_no_faster_than_its_recordings_allow(
    measure_graph: pyengine.MotionGraph,
) -> None:
    # The fastest joint of the warped walk against the fastest of the takes, sped up by the
    # band at most (poses sampled between frames add no speed of their own).
    dt = measure_graph.frame_time
    snaps = run(pyengine.Engine(measure_graph, seed=9, clock=FixedClock(131.0, 4)), 3000)
    assert max(abs(s.warp - 1.0) for s in snaps) > 0.05
    peak = peak_joint_speed(snaps, dt)
    assert peak <= source_peak(pyengine.load_default_database()) * (1.0 + BAND) * 1.02


def test_an_unsure_clock_or_a_free_graph_keeps_the_recorded_tempo(
    measure_graph: pyengine.MotionGraph,
) -> None:
    plain = run(pyengine.Engine(measure_graph, seed=3), 600)
    # A tap clock with no taps has no tempo; one with two taps is not sure enough.
    taps = TapClock(4)
    unsure = run(pyengine.Engine(measure_graph, seed=3, clock=taps), 300)
    taps.tap(2.0)
    taps.tap(4.0)
    eng = pyengine.Engine(measure_graph, seed=3, clock=taps)
    unsure = run(eng, 600)
    assert unsure[-1].clock is not None
    assert unsure[-1].clock.confidence < 0.5
    for a, b in zip(plain, unsure, strict=True):
        assert b.warp == 1.0
        assert not b.phase_locked
        np.testing.assert_array_equal(a.positions, b.positions)
    free = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    snaps = run(pyengine.Engine(free, seed=3, clock=FixedClock(100.0)), 300)
    assert all(s.warp == 1.0 and s.phase_error is None and not s.phase_locked for s in snaps)
    assert snaps[-1].clock is not None  # informational: modes still read it


def test_a_plugin_mode_decides_under_the_warp(measure_graph: pyengine.MotionGraph) -> None:
    # Plugin decisions come between the frames a warped tick plays.
    from pyengine.engine.modes import register_mode, unregister_mode

    calls = []

    @register_mode("first-under-warp")
    class First:
        def choose(self, candidates: Any, context: Any) -> int:
            calls.append(context.tick)
            return 0

    try:
        eng = pyengine.Engine(measure_graph, seed=1, plugin_budget=None, clock=FixedClock(112.0))
        eng.set_mode("first-under-warp")
        snaps = run(eng, 2500)
    finally:
        unregister_mode("first-under-warp")
    assert [s.tick for s in snaps] == list(range(1, 2501))
    assert len(calls) >= 10
    err = to_grid(boundaries(snaps, measure_graph.frame_time)[-3:], 0.0, 4 * 60 / 112.0)
    assert np.abs(err).max() < 0.005


def test_the_band_is_the_users_and_checked(measure_graph: pyengine.MotionGraph) -> None:
    eng = pyengine.Engine(measure_graph, seed=1, clock=FixedClock(150.0), warp_band=0.05)
    snaps = run(eng, 1000)
    assert max(s.warp for s in snaps) == pytest.approx(1.05, abs=1e-6)  # 150 BPM is far
    assert eng.warp_band == 0.05
    with pytest.raises(ValueError, match=r"warp band of 0\.7 is outside 0 to 0\.5"):
        eng.warp_band = 0.7
    with pytest.raises(ValueError, match="warp band"):
        pyengine.Engine(measure_graph, warp_band=-0.1)


@pytest.mark.parametrize(("bpm", "drift"), [(112.0, 0.0), (125.0, 0.04)])
def test_the_dancer_locks_to_a_drum_track(
    tmp_path: Path, measure_graph: pyengine.MotionGraph, bpm: float, drift: float
) -> None:
    # Generated drums (steady, or 4% faster by the end of the minute) heard by the audio
    # clock: boundaries on the true downbeats once locked.
    samples, _, downbeats = music.drum_track(bpm, 60.0, 16000, drift=drift, first_downbeat=0.4)
    path = tmp_path / "drums.wav"
    write_wav(path, samples, 16000)
    dt = measure_graph.frame_time
    eng = pyengine.Engine(measure_graph, seed=5, clock=AudioFileClock(path, loop=False))
    snaps = run(eng, 6000)
    times = boundaries(snaps, dt)
    late = times[times > 20.0]
    err = np.array([t - downbeats[np.argmin(np.abs(downbeats - t))] for t in late])
    assert len(err) >= 15
    assert np.median(np.abs(err)) < 0.02, err
    assert np.percentile(np.abs(err), 95) < 0.04, err


def test_the_demo_runs_on_the_embedded_track(capsys: pytest.CaptureFixture[str]) -> None:
    # The command line: a measure graph of the default data on the embedded drum track.
    args = ["run", "--seconds", "1", "--no-publish", "--frontend", "none", "--clock", "audio"]
    assert main([*args, "--warp-band", "0.2"]) == 0
    assert main([*args, "--warp-band", "0.9"]) == 1
    assert "warp band of 0.9" in capsys.readouterr().err
    clock = AudioFileClock(default_track())
    assert clock.read(0.0) is None
