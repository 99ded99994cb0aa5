"""The beat clock (issue 14, first slice): fixed and tapped tempos read on the engine's clock,
in every snapshot, over the wire, on the control channel, in the monitor and from the
command line. Phases are checked against the analytic beat grid."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

import pyengine
from frontends import monitor
from pyengine.music.clock import ClockError, FixedClock, TapClock, parse_clock
from pyengine.show import wire
from pyengine.show.control import Cue, Status, Tap
from pyengine.show.server import Show
from tests.conftest import telemetry


def test_a_fixed_clock_follows_the_beat_grid() -> None:
    c = FixedClock(126.0, 3, downbeat=0.25)
    measure = 3 * 60 / 126.0
    for t in (0.25, 0.5, 1.0, 7.3, 100.0):
        s = c.read(t)
        want = ((t - 0.25) / measure) % 1.0
        assert s.phase == pytest.approx(want, abs=1e-12)
        assert s.downbeat == pytest.approx(t - want * measure)
        assert s.beat == pytest.approx(want * 3)
        assert s.confidence == 1.0
    c.cue(10.0)
    assert c.read(10.0).phase == 0.0
    assert c.read(10.0 + measure / 3).beat == pytest.approx(1.0)


def test_a_tap_clock_takes_its_tempo_from_the_taps() -> None:
    c = TapClock(4)
    assert c.read(0.0) is None
    c.tap(1.0)
    assert c.read(1.5) is None  # one tap is no tempo
    c.tap(3.0)
    two = c.read(3.5)
    assert two is not None
    assert two.bpm == pytest.approx(120.0)  # a 4-beat measure in 2 s
    assert two.confidence < 1.0
    for t in (5.0, 7.0, 9.0):
        c.tap(t)
    c.tap(9.1)  # a double tap: ignored
    steady = c.read(10.0)
    assert steady is not None
    assert steady.confidence == pytest.approx(1.0)
    assert steady.phase == pytest.approx(0.5)
    c.tap(11.3)  # late by 0.3 s: less sure
    late = c.read(11.5)
    assert late is not None
    assert late.confidence < 0.5
    c.tap(40.0)  # after a long silence the taps start afresh
    assert c.read(40.5) is None


def test_clock_specs_and_their_errors() -> None:
    fixed = parse_clock("fixed:126/3")
    assert isinstance(fixed, FixedClock)
    assert (fixed.bpm, fixed.beats_per_measure) == (126.0, 3)
    assert isinstance(parse_clock("tap"), TapClock)
    assert parse_clock("tap:3").read(0.0) is None
    for bad, why in (
        ("fixed", "give the tempo"),
        ("fixed:fast", "could not convert"),
        ("fixed:1000", "outside 20 to 400"),
        ("fixed:120/0", "1 to 32"),
        ("midi", "choose one of fixed, tap, performer, audio, live, link"),
        ("audio:nowhere.wav", "nowhere.wav: no such file"),
    ):
        with pytest.raises(ClockError, match=why):
            parse_clock(bad)
    with pytest.raises(ClockError, match="takes no taps"):
        FixedClock(120).tap(0.0)


def test_snapshots_carry_the_clock_on_the_engine_time(graph: pyengine.MotionGraph) -> None:
    e = pyengine.Engine(graph, seed=1, clock=FixedClock(90.0, 4))
    snap = e.step(150)
    assert snap.clock is not None
    assert snap.clock.time == pytest.approx(snap.time)
    measure = 4 * 60 / 90.0
    assert snap.clock.phase == pytest.approx((snap.time / measure) % 1.0)
    e.cue()
    assert e.step(1).clock.phase == pytest.approx(graph.frame_time / measure)  # type: ignore[union-attr]
    # Through the wire, as a remote frontend sees it.
    tel = telemetry(actual_rate=100.0, stage=e.stage, parents=(), source="test")
    back, _ = wire.decode(wire.encode(snap, tel))
    assert back.clock == snap.clock
    # Without a clock, none; tapping then is an error that says what to do.
    plain = pyengine.Engine(graph, seed=1)
    assert plain.step(1).clock is None
    with pytest.raises(ClockError, match="--clock"):
        plain.tap()


def test_the_control_channel_taps_and_the_monitor_shows_it(graph: pyengine.MotionGraph) -> None:
    e = pyengine.Engine(graph, seed=2, clock=TapClock(4))
    with Show(e, publish=None) as show:
        for _ in range(4):
            assert show.handle(Tap()).ok
            e.step(200)  # 2 s of engine time between taps: 120 BPM in 4/4
        assert show.handle(Cue()).ok
        snap = e.step(50)
        assert show.handle(Status()).ok
    assert snap.clock is not None
    assert snap.clock.source == "tap"
    assert snap.clock.bpm == pytest.approx(4 * 60 / 2.0, rel=1e-6)
    tel = show.telemetry()
    console = Console(width=80, height=24, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, 80, 24))
    assert re.search(r"clock +tap 120.0 BPM 4/4", console.export_text())
    plain = Show(pyengine.Engine(graph, seed=2), publish=None)
    reply = plain.handle(Tap())
    assert not reply.ok
    assert "no beat clock" in (reply.error or "")
    plain.close()


def test_the_command_line_takes_a_clock(capsys: pytest.CaptureFixture[str]) -> None:
    from pyengine.cli import main

    args = ["run", "--seconds", "0.3", "--no-publish", "--frontend", "none"]
    assert main([*args, "--clock", "fixed:126/3"]) == 0
    assert main([*args, "--clock", "midi"]) == 1
    assert "clock 'midi': choose one of fixed, tap" in capsys.readouterr().err


@pytest.mark.parametrize(
    "take", ["steps_and_turns", "travel", "salsa", "party", "wander", "promenade"]
)
def test_the_performer_clock_hears_the_dance(graph: pyengine.MotionGraph, take: str) -> None:
    # The embedded takes are danced at 120 BPM; a performer replaying one sets the tempo.
    from pyengine.music.clock import PerformerClock

    e = pyengine.Engine(graph, seed=1, clock=parse_clock("performer"))
    assert isinstance(e.clock, PerformerClock)
    pos = pyengine.load_default_database()[take].motion.global_positions()
    heard = []
    for f in range(len(pos)):
        e.set_performer(pose=pos[f])
        snap = e.step(1)
        if snap.time >= 7.0:
            assert snap.clock is not None
            heard.append(snap.clock.bpm)
    assert heard
    assert max(abs(b / 120.0 - 1.0) for b in heard) <= 0.02


def test_the_performer_clock_hears_claps() -> None:
    from pyengine.music.clock import PerformerClock
    from tests.test_claps import clapping_take

    take = pyengine.loads_bvh(clapping_take(104.0, 0.5, 40, 100.0, 12.0), "claps")
    clock = PerformerClock(4)
    pos = take.global_positions()
    for f in range(len(pos)):
        clock.observe(f / 100.0, pos[f])
    state = clock.read(len(pos) / 100.0)
    assert state is not None
    assert state.bpm == pytest.approx(104.0, rel=0.02)
