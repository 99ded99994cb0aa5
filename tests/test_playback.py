"""A show log played back to frontends: its timeline (seek, step, speed, pause) lands on the
ticks the checked replay makes, and every frontend shows and steers it."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

import pyengine.log as plog
from pyengine.show.control import Pause, Resume, Seek, SetMode, Speed, Status, Step
from pyengine.show.playback import Playback
from pyengine.show.replay import Replayer
from pyengine.show.server import apply_request
from tests.test_log import logged_show

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = tmp_path_factory.mktemp("playback") / "show.duetlog"
    logged_show(path, 4.0, clock="fixed:120/4")
    return plog.open(path)


@pytest.fixture(scope="module")
def made(log: Any) -> dict[int, Any]:
    """Every tick of the checked replay."""
    out: dict[int, Any] = {}
    report = Replayer(log).run(on_tick=lambda snap, _t: out.__setitem__(snap.tick, snap))
    assert report.mismatch is None
    return out


def test_seek_and_step_land_on_the_replays_own_ticks(log: Any, made: dict[int, Any]) -> None:
    p = Playback(log)
    assert p.tick == 1
    assert p.ticks == len(made)
    for request, tick in (
        (Seek(3.0), 300),
        (Seek(1.0), 100),  # back: from the start again
        (Step(1), 101),
        (Step(-1), 100),
        (Step(5), 105),
        (Seek(1e6), len(made)),  # past the end: the last tick
        (Seek(-3.0), 1),
    ):
        reply = p.handle(request)
        assert reply.ok, reply.error
        assert reply.tick == tick == p.tick, request
        snap, tel = p.latest()  # type: ignore[misc]
        np.testing.assert_array_equal(snap.positions, made[tick].positions)
        assert snap.mode == made[tick].mode
        assert tel.playback is not None
        assert tel.playback.tick == tick
    assert p.paused  # stepping pauses


def test_the_timeline_takes_its_own_requests_and_refuses_the_shows(log: Any) -> None:
    p = Playback(log)
    assert p.handle(Speed(2.0)).ok
    assert p.latest()[1].playback.speed == 2.0  # type: ignore[index,union-attr]
    bad = p.handle(Speed(10.0))
    assert not bad.ok
    assert "0.25 to 4" in (bad.error or "")
    no = p.handle(SetMode("mirror"))
    assert not no.ok
    assert "what if" in (no.error or "")
    assert p.handle(Status()).ok
    assert p.handle(Pause()).paused is True
    assert p.handle(Resume()).paused is False
    # A live show refuses the timeline's requests, saying why.
    live = apply_request(p.ensemble, Seek(2.0))
    assert not live.ok
    assert "for a replay" in (live.error or "")


def test_it_plays_to_the_end_and_stands_there(log: Any, made: dict[int, Any]) -> None:
    p = Playback(log, speed=4.0)
    runner = threading.Thread(target=p.run, daemon=True)
    runner.start()
    try:
        deadline = time.monotonic() + 60
        while not p.ended and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.ended
        snap, tel = p.latest()  # type: ignore[misc]
        assert snap.tick == len(made)
        assert tel.paused
        np.testing.assert_array_equal(snap.positions, made[len(made)].positions)
    finally:
        p.stop()
        runner.join(10)


def test_the_stage_views_keys_drive_the_timeline(log: Any) -> None:
    from frontends import timeline_caption, timeline_request
    from frontends.stage import keys_help

    p = Playback(log)
    p.handle(Seek(2.0))
    snap, tel = p.latest()  # type: ignore[misc]
    assert timeline_request("right", snap, tel) == Seek(7.0)
    assert timeline_request("left", snap, tel) == Seek(0.0)  # not before the start
    assert timeline_request(",", snap, tel) == Step(-1)
    assert timeline_request(".", snap, tel) == Step(1)
    assert timeline_request("]", snap, tel) == Speed(2.0)
    assert timeline_request("[", snap, tel) == Speed(0.5)
    assert timeline_request("x", snap, tel) is None
    assert any("seek" in what for _, what in keys_help(tel))
    assert timeline_caption(tel) == f"REPLAY  0:02 / 0:{p.ticks // 100:02d}  x1"
    # A live show's telemetry has no timeline: the keys ask nothing of it.
    import dataclasses

    live = dataclasses.replace(tel, playback=None)
    assert timeline_request("right", snap, live) is None
    assert not any("seek" in what for _, what in keys_help(live))
    assert timeline_caption(live) == ""


def test_the_monitor_and_the_stage_view_show_the_timeline(log: Any, tmp_path: Path) -> None:
    import io

    from rich.console import Console

    from frontends import monitor

    p = Playback(log)
    p.handle(Seek(1.0))
    snap, tel = p.latest()  # type: ignore[misc]
    console = Console(file=io.StringIO(), width=80, height=24, color_system=None)
    console.print(monitor.render(snap, tel, 80, 24))
    text = console.file.getvalue()  # type: ignore[attr-defined]
    assert f"replay 100/{p.ticks} x1" in text
    pytest.importorskip("pygame")
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from frontends import stage

    stage.screenshot(p.latest, str(tmp_path / "replay.png"), size=(800, 600))
    import pygame

    img = np.transpose(pygame.surfarray.array3d(pygame.image.load(str(tmp_path / "replay.png"))))
    rgb = np.transpose(img, (1, 2, 0)).astype(int)  # rows, columns, channels
    bar = rgb[-70:]  # the timeline along the bottom, in the target's yellow
    yellow = np.abs(bar - np.array(stage.TARGET)).sum(axis=2) < 40
    played = p.tick / p.ticks
    cols = np.flatnonzero(yellow.any(axis=0))
    assert len(cols) > 5
    # The bar's yellow part is as long as the share played.
    assert (cols.max() - 12) / (800 - 24) == pytest.approx(played, abs=0.03)


def test_what_if_beside_the_show(log: Any, made: dict[int, Any]) -> None:
    from pyengine.show.replay import settings_of, what_if

    p = Playback(log, what_if(settings_of(log), mode="mirror"), beside=True)
    p.handle(Seek(2.5))
    snap, tel = p.latest()  # type: ignore[misc]
    new, shown = snap.dancers
    assert (new.dancer, new.mode) == ("dancer", "mirror")
    assert shown.dancer == "dancer (show)"
    # The show's own dancer is the show's, tick for tick; the new one dances otherwise.
    np.testing.assert_array_equal(shown.positions, made[250].positions)
    assert shown.mode == made[250].mode
    assert not np.array_equal(new.positions, shown.positions)
    assert [d.name for d in tel.dancers] == ["dancer", "dancer (show)"]
    assert tel.playback is not None
    assert tel.playback.what_if
