"""The show log and its exact replay: a show's inputs, logged, make the same show again bit
for bit; a log cut anywhere (a kill, a full disk) reads to its last whole record; a changed
input is found at the tick it changes; "what if" runs the same inputs with one change."""

from __future__ import annotations

import dataclasses
import errno
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

import pyengine.log as plog
from pyengine.show import log as show_log
from pyengine.show.config import Config
from pyengine.show.control import Cue, Pause, Resume, SetMode, SetTarget, Tap
from pyengine.show.log import (
    Command,
    LogHeader,
    LogWriter,
    PerformerFrame,
    Tick,
    encode_record,
)
from pyengine.show.replay import Replayer, settings_of, what_if
from pyengine.show.settings import open_show, resolve

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path


def logged_show(
    path: Path, seconds: float, script: Callable[[Any], None] | None = None, **options: Any
) -> Any:
    """A show with a replayed performer on loopback, logged to ``path``, run in real time for
    ``seconds`` while ``script(show)`` sends it requests."""
    settings = resolve(Config(), {"log": str(path), **options}, demo=True)
    show = open_show(settings)
    runner = threading.Thread(target=show.run, args=(seconds,), daemon=True)
    runner.start()
    if script is not None:
        script(show)
    runner.join(seconds + 60)
    ticks = show.ensemble.tick
    show.close()
    return ticks


def steer(show: Any) -> None:
    """Mode changes, a target, a refused target, a pause and resume, taps and a cue."""

    def at(tick: int) -> None:
        while show.ensemble.tick < tick:
            time.sleep(0.005)

    at(50)
    show.submit(SetMode("seek"))
    show.submit(SetTarget((1.0, -1.0)))
    at(120)
    show.submit(SetTarget((50.0, 0.0)))  # refused: off the stage
    show.submit(Tap())
    at(200)
    show.submit(Pause())
    time.sleep(0.3)
    show.submit(Resume())
    show.submit(Tap())
    at(300)
    show.submit(SetMode("mirror"))
    show.submit(Cue())


def test_a_logged_show_replays_bit_for_bit(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    ticks = logged_show(path, 5.0, steer, clock="tap:4")
    log = plog.open(path)
    assert log.header.dancers == ("dancer",)
    kinds = Counter(type(r).__name__ for r in log.records())
    assert log.complete
    assert log.cut is None
    assert kinds["Tick"] == ticks
    assert kinds["Command"] == 9
    assert kinds["PerformerFrame"] > 100
    assert kinds["Paused"] > 0
    refused = [r for r in log.records() if isinstance(r, Command) and not r.reply.ok]
    assert len(refused) == 1
    assert "off the" in (refused[0].reply.error or "")
    report = Replayer(log).run()
    assert report.mismatch is None, report.mismatch
    assert report.ticks == ticks
    assert report.replies_differ == 0
    # Every keyframe the replay made is the logged one, field by field.
    made: dict[int, Any] = {}
    Replayer(log).run(
        on_tick=lambda snap, logged: made.__setitem__(snap.tick, (snap, logged.decoded()))
    )
    frames = [(s, k) for s, k in made.values() if k is not None]
    assert len(frames) >= 5
    for snap, kept in frames:
        np.testing.assert_array_equal(snap.positions, kept.positions)
        assert (snap.mode, snap.target, snap.clock) == (kept.mode, kept.target, kept.clock)
    modes = {s.mode for s, _ in made.values()}
    assert modes == {"avoid", "seek", "mirror"}


@pytest.mark.parametrize("clock", ["fixed:120/4", "audio"], ids=["fixed", "audio-file"])
def test_an_ensemble_replays_bit_for_bit(tmp_path: Path, clock: str) -> None:
    """Three dancers, commands, a pause; a fixed clock, or the embedded drum track heard
    (beat-tracked as it plays) leading a measure-synchronous graph."""
    path = tmp_path / "three.duetlog"
    # The track's beats are heard after a few seconds of it: a longer show.
    logged_show(path, 4.0 if clock != "audio" else 9.0, steer, dancers=3, clock=clock)
    log = plog.open(path)
    assert len(log.header.dancers) == 3
    tick = next(log.ticks())
    assert len(tick.digests) == 3
    report = Replayer(log).run()
    assert report.mismatch is None, report.mismatch
    assert report.ticks > 300
    assert report.commands == 9
    assert any(k.decoded().clock is not None for k in log.ticks() if k.snapshot)  # type: ignore[union-attr]


def _rewrite(src: Path, dst: Path, change: Callable[[Any], Any]) -> None:
    """``src``'s records, each through ``change``, written as a new log at ``dst``."""
    log = plog.open(src)
    with LogWriter(dst, log.header) as out:
        for r in log.records():
            if not isinstance(r, show_log.End):
                out.write(change(r))


def test_a_changed_input_is_found_at_the_tick_it_changes(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    logged_show(path, 3.0)
    frames = [r for r in plog.open(path).records() if isinstance(r, PerformerFrame)]
    victim = frames[len(frames) // 2]

    def moved(r: Any) -> Any:
        if isinstance(r, PerformerFrame) and r.tick == victim.tick:
            return dataclasses.replace(r, position=(r.position[0] + 0.3, r.position[1]))
        return r

    tampered = tmp_path / "tampered.duetlog"
    _rewrite(path, tampered, moved)
    report = Replayer(plog.open(tampered)).run()
    assert report.mismatch is not None
    # The engine sees the frame after the tick it is logged at: the next tick differs.
    assert report.mismatch.tick == victim.tick + 1
    assert report.mismatch.dancer == "dancer"
    # The untouched copy still replays.
    copy = tmp_path / "copy.duetlog"
    _rewrite(path, copy, lambda r: r)
    assert Replayer(plog.open(copy)).run().mismatch is None


def test_a_keyframe_names_the_field_that_differs(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    logged_show(path, 2.5)
    ticks = [r for r in plog.open(path).records() if isinstance(r, Tick) and r.snapshot]
    key = ticks[1]
    from pyengine.show.codec import pack, to_plain
    from pyengine.show.wire import pack_dancers

    snap = key.decoded()
    assert snap is not None
    wrong = dataclasses.replace(snap, clip="not-the-clip")
    whole, _ = pack_dancers(wrong)
    assert whole != pack(to_plain(snap))

    def broken(r: Any) -> Any:
        return (
            dataclasses.replace(r, snapshot=whole)
            if isinstance(r, Tick) and r.tick == key.tick
            else r
        )

    bad = tmp_path / "bad.duetlog"
    _rewrite(path, bad, broken)
    m = Replayer(plog.open(bad)).run().mismatch
    assert m is not None
    assert (m.tick, m.field) == (key.tick, "clip")
    assert "not-the-clip" in m.logged


def test_what_if_runs_the_same_inputs_with_one_change(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    logged_show(path, 3.0)
    log = plog.open(path)
    theirs: list[Any] = []
    report = Replayer(log, what_if(settings_of(log), mode="mirror")).run(
        on_tick=lambda snap, logged: theirs.append(snap)
    )
    assert report.mismatch is None  # nothing checked: it is another show
    assert report.ticks == sum(1 for _ in log.ticks())
    assert {s.mode for s in theirs} == {"mirror"}
    # The performer is the same one: the logged frames, in the same places.
    first_perf = next(s.performer for s in theirs if s.performer is not None)
    frame = next(r for r in log.records() if isinstance(r, PerformerFrame))
    assert first_perf.position == pytest.approx(frame.position)


def test_a_replay_refuses_another_graph(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    logged_show(path, 1.0)
    log = plog.open(path)
    header = dataclasses.replace(log.header, graph=log.header.graph ^ 1)
    forged = tmp_path / "forged.duetlog"
    with LogWriter(forged, header) as out:
        for r in log.records():
            if not isinstance(r, show_log.End):
                out.write(r)
    with pytest.raises(plog.LogError, match="another graph"):
        Replayer(plog.open(forged))


def test_a_log_cut_anywhere_reads_to_its_last_whole_record(tmp_path: Path) -> None:
    path = tmp_path / "show.duetlog"
    logged_show(path, 2.0)
    data = path.read_bytes()
    whole = list(plog.open(path).records())
    assert plog.open(path).complete
    cut = tmp_path / "cut.duetlog"
    previous = -1
    for size in sorted({*range(12, len(data), max(1, len(data) // 37)), len(data) - 1}):
        cut.write_bytes(data[:size])
        try:
            log = plog.open(cut)
        except plog.LogError:
            assert previous == -1  # only before the header is whole (its own first flush)
            assert size < 2000
            continue
        got = list(log.records())
        # Cut within the stream's last bytes, every record may still be there, its end too.
        assert log.complete == (len(got) == len(whole))
        assert (log.cut is None) == log.complete
        # A prefix of the whole, each record intact.
        assert [encode_record(r) for r in got] == [encode_record(r) for r in whole[: len(got)]]
        assert len(got) >= previous
        previous = len(got)
    assert previous > 0.9 * len(whole)
    (tmp_path / "junk.duetlog").write_bytes(b"not a log at all")
    with pytest.raises(plog.LogError, match="not a show log"):
        plog.open(tmp_path / "junk.duetlog")


def test_a_killed_shows_log_loads_to_its_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.duetlog"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pyengine", "demo", "--frontend", "none", "-q", "--log", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        # Wait until the show has logged a few seconds (its file grows every quarter second).
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > 30_000:
                break
            time.sleep(0.1)
        time.sleep(1.0)
        size = path.stat().st_size
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = plog.open(path)
    ticks = [r.tick for r in log.ticks()]
    assert not log.complete
    assert log.cut is not None
    assert ticks == list(range(1, len(ticks) + 1))
    # What was on disk a second before the kill is all there.
    assert path.stat().st_size >= size
    assert len(ticks) > 100
    assert Replayer(log).run().mismatch is None


def test_a_full_disk_stops_the_log_and_keeps_what_was_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "full.duetlog"
    header = LogHeader(1, "test", 0.0, {}, 0, 0.01, ("dancer",))
    real_write = os.write
    budget = [20_000]

    def write(fd: int, data: Any) -> int:
        if len(data) > budget[0]:
            raise OSError(errno.ENOSPC, "No space left on device")
        budget[0] -= len(data)
        return real_write(fd, data)

    monkeypatch.setattr(show_log.os, "write", write)
    log = LogWriter(path, header)
    rng = np.random.default_rng(1)
    for i in range(1, 400):
        log.write(Tick(i, i * 0.01, 0.0, (i,), rng.bytes(300)))
        if i % 40 == 0:
            log.flush()
    log.close()
    assert log.error is not None
    assert "No space left" in log.error
    back = plog.open(path)
    got = [r.tick for r in back.ticks()]
    assert got == list(range(1, len(got) + 1))  # a whole prefix
    assert 0 < len(got) < 399
    assert path.stat().st_size == log.size


def test_an_existing_file_is_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "kept.duetlog"
    path.write_text("a rehearsal")
    with pytest.raises(OSError, match="never overwritten"):
        LogWriter(path, LogHeader(1, "test", 0.0, {}, 0, 0.01, ()))
    assert path.read_text() == "a rehearsal"


def test_duet_replay_says_identical_or_where_it_differs(tmp_path: Path) -> None:
    path = tmp_path / "cli.duetlog"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pyengine",
            "demo",
            "--seconds",
            "2",
            "--frontend",
            "none",
            "-q",
            "--log",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert f"to {path}" in run.stderr
    ok = subprocess.run(
        [sys.executable, "-m", "pyengine", "replay", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    assert "bit-identical" in ok.stdout
    frames = [r for r in plog.open(path).records() if isinstance(r, PerformerFrame)]
    victim = frames[40]
    bad = tmp_path / "bad.duetlog"
    _rewrite(
        path,
        bad,
        lambda r: (
            dataclasses.replace(r, position=(r.position[0] + 1.0, r.position[1]))
            if isinstance(r, PerformerFrame) and r.frame == victim.frame
            else r
        ),
    )
    no = subprocess.run(
        [sys.executable, "-m", "pyengine", "replay", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert no.returncode == 1
    assert "MISMATCH at tick" in no.stdout


def test_a_graphs_identity_is_its_files_checksum(graph: Any, tmp_path: Path) -> None:
    import zlib

    import pyengine

    path = tmp_path / "g.duetgraph"
    pyengine.save_graph(graph, path)
    data = path.read_bytes()
    assert graph.identity() == int.from_bytes(data[24:28], "little")
    assert graph.identity() == zlib.crc32(data[28:])  # the payload's CRC-32, computed here
    assert pyengine.load_graph(path).identity() == graph.identity()


def test_an_exported_rehearsal_loads_back_and_builds_into_a_graph(tmp_path: Path) -> None:
    import csv

    import pyengine
    from pyengine.show.export import export, parse_when

    path = tmp_path / "rehearsal.duetlog"
    logged_show(path, 4.0, clock="fixed:120/4")
    log = plog.open(path)
    out = tmp_path / "export"
    done = export(log, out, 1.0, 3.0)
    assert done.mismatch is None
    assert done.ticks == 201  # ticks 100 to 300 at 100 ticks/s
    dancer = pyengine.load_bvh(out / "dancer.bvh")
    assert dancer.num_frames == 201
    # The take is what the replay showed: its FK gives the snapshots' joints.
    seen: dict[int, Any] = {}
    Replayer(log).run(on_tick=lambda snap, _t: seen.__setitem__(snap.tick, snap.positions))
    fk = dancer.global_positions()
    for i, tick in enumerate((100, 200, 300)):
        np.testing.assert_allclose(fk[tick - 100], seen[tick], atol=2e-4, err_msg=str(i))
    # The performer as Motive sent them: the take's FK is the logged frames' bones, posed on
    # their skeleton here (quaternions composed down the tree, rest offsets, root translated).
    performer = pyengine.load_bvh(out / "performer.bvh")
    assert performer.num_frames == done.performer_frames > 150
    body = next(r for r in log.records() if isinstance(r, show_log.PerformerBody))
    frames = {}
    for r in log.records():
        if isinstance(r, PerformerFrame):
            frames[r.tick] = r
    # A frame logged after tick t is the engine's from tick t + 1: the last tick's is before.
    last = frames[max(t for t in frames if t < 300)]
    assert last.rotations is not None
    assert last.translations is not None
    assert body.offsets is not None
    expected = _posed(body.parents, body.offsets, last.rotations, last.translations[0])
    np.testing.assert_allclose(performer.global_positions()[-1], expected, atol=2e-4)
    # Beats: the fixed clock's, every half second, the downbeat every fourth.
    with (out / "beats.csv").open() as f:
        beats = list(csv.DictReader(f))
    times = [float(b["time"]) for b in beats]
    assert times[0] >= 1.0
    assert np.allclose(np.diff(times), 0.5, atol=1e-3)
    assert all((float(b["time"]) % 2.0 < 1e-3) == (b["downbeat"] == "1") for b in beats)
    with (out / "ticks.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 201
    assert float(rows[0]["x"]) == pytest.approx(float(dancer.global_positions()[0][0, 0]), abs=1e-3)
    # It feeds the database: the exported take builds into a graph.
    db = pyengine.Database()
    db.add(dancer, name="rehearsal")
    graph = pyengine.build_graph(db, progress=False)
    assert graph.num_edges > 0
    # Times by the show's clock or since its start.
    assert parse_when("+1:30", log.header.started) == 90.0
    assert parse_when("12.5", log.header.started) == 12.5
    import datetime

    at = datetime.datetime.fromtimestamp(log.header.started + 2).strftime("%H:%M:%S")
    assert abs(parse_when(at, log.header.started) - 2.0) < 1.0
    with pytest.raises(ValueError, match="seconds"):
        parse_when("soon", log.header.started)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q`` (x, y, z, w)."""
    u, w = q[:3], q[3]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The quaternion product a * b (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _posed(parents: Any, offsets: Any, rotations: Any, root: Any) -> np.ndarray:
    """Global joint positions of local ``rotations`` on a skeleton of rest ``offsets``."""
    n = len(parents)
    pos, rot = np.zeros((n, 3)), np.zeros((n, 4))
    for j, p in enumerate(parents):
        q = np.asarray(rotations[j], dtype=np.float64)
        if p < 0:
            pos[j], rot[j] = np.asarray(root, dtype=np.float64), q
        else:
            pos[j] = pos[p] + _rotate(rot[p], np.asarray(offsets[j], dtype=np.float64))
            rot[j] = _compose(rot[p], q)
    return pos


def test_motive_records_its_own_take_and_the_log_keeps_its_timecode(tmp_path: Path) -> None:
    from pyengine.natnet.protocol import pack_timecode, timecode_text
    from pyengine.show.export import export

    path = tmp_path / "night-one.duetlog"
    seen: dict[str, Any] = {}

    def during(show: Any) -> None:
        while show.ensemble.tick < 100:
            time.sleep(0.01)
        seen["take"], seen["recording"] = show.server.take_name, show.server.recording
        seen["server"] = show.server

    logged_show(path, 2.0, during, motive_record=True)
    # Motive (here the replay server, which answers as Motive does) recorded under the log's
    # name while the show ran, and stopped when it ended.
    assert seen["take"] == "night-one"
    assert seen["recording"] is True
    assert seen["server"].recording is False
    frames = [r for r in plog.open(path).records() if isinstance(r, PerformerFrame)]
    codes = [r.timecode for r in frames]
    assert all(c != 0 for c in codes)
    assert codes == sorted(codes)  # the stream's timecode, as it came
    assert timecode_text(pack_timecode(21, 14, 3, 12)) == "21:14:03:12"
    done = export(plog.open(path), tmp_path / "out")
    assert done.timecode == timecode_text(frames[0].timecode, frames[0].subframe)


def test_a_show_with_gestures_replays_bit_for_bit(tmp_path: Path) -> None:
    """The performer (a take replayed over NatNet) raises both arms and claps: the gestures
    are read and their actions applied in the show, and the replay makes the same."""
    import pyengine
    from pyengine.engine.gestures import SUFFIX
    from tests.gestures import write_take_with_gestures
    from tests.test_gestures import recordings

    db = pyengine.load_default_database()
    take = tmp_path / "gestures.bvh"
    write_take_with_gestures(db["travel"].motion, take, [(150, "arms_up"), (450, "clap")])
    folder = tmp_path / "recordings"
    folder.mkdir()
    for i, r in enumerate(recordings(db["party"].motion, [100, 400, 700])):
        r.save(folder / f"{r.name}-{i}{SUFFIX}")
    path = tmp_path / "gestures.duetlog"
    logged_show(
        path,
        9.0,
        replay=str(take),
        gestures=str(folder),
        gesture=["arms_up=mode:partner", "clap=target:performer"],
    )
    log = plog.open(path)
    seen: list[Any] = []
    report = Replayer(log).run(on_tick=lambda snap, _t: seen.append(snap))
    assert report.mismatch is None, report.mismatch
    fired = {s.gesture.name for s in seen if s.gesture is not None}
    assert fired == {"arms_up", "clap"}
    assert "partner" in {s.mode for s in seen}
    assert any(s.target is not None for s in seen)
