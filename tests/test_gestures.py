"""Gestures (issue 15): key movements made in the middle of real takes (`tests.gestures`
makes them on the take's own skeleton, from the pose where the take stops) are recognised
by the core's spotter from recordings made on another take, and their actions play on the
engine; the recordings, actions, setup file, control channel and command line around them."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
import pyengine.library.data
from pyengine import _core
from pyengine.engine.gestures import (
    GestureError,
    GestureRecording,
    free_path,
    load_recordings,
    parse_action,
    parse_actions,
    pointed_at,
    record_from_motion,
)
from tests.conftest import telemetry
from tests.gestures import (
    GESTURES,
    gesture_frames,
    score,
    splice,
    trial,
    write_take_with_gestures,
)
from tests.reference import rest_of

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path


def recordings(m: _core.Motion, frames: list[int]) -> list[GestureRecording]:
    """Each gesture recorded once from each of ``frames`` of take ``m``."""
    return [
        GestureRecording(
            name,
            tuple(m.joint_names),
            rest_of(m),
            gesture_frames(m, f, name, seconds),
            m.frame_time,
            f"{f}",
        )
        for f in frames
        for name, seconds in GESTURES.items()
    ]


def spot(
    recs: list[GestureRecording], m: _core.Motion, positions: np.ndarray
) -> list[dict[str, object]]:
    sp = _core.GestureSpotter(m.joint_names, rest_of(m), [r.template() for r in recs])
    return sp.observe_all(positions, m.frame_time)


def test_gestures_spliced_into_the_embedded_takes_are_recognised() -> None:
    # Recorded from six stances of `party`, made in the other six takes every ~5 s, three
    # seeds: all 18 recognised within 0.13 s of their end, none falsely (and none in the
    # takes without gestures).
    db = pyengine.load_default_database()
    recs = recordings(db["party"].motion, [100, 250, 400, 550, 700, 850])
    hits, false, delays, clean = [], 0, [], 0
    for t in db:
        if t.name == "party":
            continue
        for seed in range(3):
            pos, truth = splice(t.motion, np.random.default_rng(seed), 5.0)
            r, f, d = score(spot(recs, t.motion, pos), truth)
            hits += [r] * len(truth)
            false += f
            delays += d
        clean += len(spot(recs, t.motion, t.motion.global_positions()))
    assert len(hits) >= 15
    assert np.mean(hits) >= 0.9, np.mean(hits)
    assert (false, clean) == (0, 0)
    assert max(delays) <= 0.5, delays


def test_gestures_spliced_into_salsa_are_recognised(salsa_dir: Path) -> None:
    # The targets: at least 90% recognised within 0.5 s of their end, at most one
    # false trigger per 10 minutes of salsa without gestures. Recorded from six stances of
    # the follow's take 61_01, made in every other take about every 5 s, four times over
    # (119 gestures). Measured: 95.0% recognised, within 0.25 s of their end, no false
    # trigger in the spliced takes, none in 15 minutes of salsa without gestures (the takes
    # as danced, mirrored and played backwards).
    db = pyengine.Database.load(salsa_dir)
    recs = recordings(db["61_01_scaled"].motion, [200, 500, 800, 1100, 1400, 1700])
    got = trial(db, [r.template() for r in recs], "61_01_scaled")
    hits, false, delays, clean, minutes = got.hits, got.false, got.delays, got.clean, got.minutes
    assert len(hits) >= 100
    assert np.mean(hits) >= 0.9, np.mean(hits)
    assert max(delays) <= 0.5, delays
    assert minutes >= 10
    assert (clean + false) / minutes * 10 <= 1.0, (clean, false, minutes)


def test_recordings_are_saved_found_and_refused_with_the_reason(tmp_path: Path) -> None:
    db = pyengine.load_default_database()
    m = db["travel"].motion
    take = tmp_path / "take.bvh"
    (name, start, end), *_ = write_take_with_gestures(m, take, [(300, "arms_up")])
    back = _core.load_bvh(take)
    rec = record_from_motion(back, name, start, end, str(take))
    assert rec.positions.shape[0] == round((end - start) / m.frame_time) + 1
    first = rec.save(free_path(tmp_path, "arms_up"))
    second = rec.save(free_path(tmp_path, "arms_up"))
    assert (first.name, second.name) == ("arms_up.npz", "arms_up-2.npz")
    loaded = load_recordings(tmp_path)
    assert [r.name for r in loaded] == ["arms_up", "arms_up"]
    np.testing.assert_array_equal(loaded[0].positions, rec.positions)
    assert loaded[0].template().threshold == rec.template().threshold
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(GestureError, match=r"junk\.npz: not a gesture recording"):
        load_recordings(tmp_path)
    with pytest.raises(GestureError, match="not within the take's"):
        record_from_motion(back, "late", 5.0, 99.0)
    still = GestureRecording(
        "still", rec.joint_names, rec.rest, np.repeat(rec.positions[:1], 40, axis=0), 0.01
    )
    with pytest.raises(GestureError, match="does not move"):
        still.template()
    with pytest.raises(GestureError, match="gesture name"):
        GestureRecording("a=b", (), np.zeros((0, 3), np.float32), np.zeros((1, 0, 3)), 0.01)


def test_actions_read_as_their_texts() -> None:
    for text in ("mode:partner,near=1", "param:min_distance=1.5", "target:pointed", "pause"):
        assert str(parse_action(text)) == text
    assert parse_action(" mode: echo ").mode == "echo"
    for bad, why in (
        ("mode:", "say which mode"),
        ("param:a", "is not NAME=NUMBER"),
        ("param:a=1,b=2", "give one parameter"),
        ("target:north", "one of performer, pointed, clear"),
        ("jump", "expected mode:NAME"),
    ):
        with pytest.raises(GestureError, match=why):
            parse_action(bad)
    assert parse_actions(["clap=pause", "arms_up=mode:echo"])["arms_up"].mode == "echo"
    with pytest.raises(GestureError, match="expected NAME=ACTION"):
        parse_actions(["clap"])


def test_pointing_follows_the_line_from_the_head_through_the_hand() -> None:
    pose = np.zeros((4, 3), dtype=np.float32)
    pose[0] = (1.0, 1.0, 2.0)  # pelvis
    pose[1] = (1.0, 1.7, 2.0)  # head
    pose[2] = (1.1, 1.2, 2.0)  # a hand by the side
    pose[3] = (1.5, 1.4, 2.3)  # the pointing hand
    # The line (0.5, -0.3, 0.3) per unit from the head reaches the floor after 1.7 / 0.3.
    x, z = pointed_at(pose, 1, (2, 3), 0)
    assert (x, z) == pytest.approx((1.0 + 0.5 * 1.7 / 0.3, 2.0 + 0.3 * 1.7 / 0.3), rel=1e-5)
    pose[3, 1] = 1.9  # a hand over the head points at no floor
    assert pointed_at(pose, 1, (2, 3), 0) is None


def _performer_with_gestures(at: list[tuple[int, str]]) -> tuple[_core.Motion, np.ndarray, list]:
    db = pyengine.load_default_database()
    m = db["travel"].motion
    pos = m.global_positions()
    parts, truth, done, t = [], [], 0, 0.0
    for frame, name in at:
        parts.append(pos[done:frame])
        t += (frame - done) * m.frame_time
        g = gesture_frames(m, frame, name, GESTURES[name])
        parts.append(g)
        truth.append((name, t, t + len(g) * m.frame_time))
        t += len(g) * m.frame_time
        done = frame
    parts.append(pos[done:])
    return m, np.concatenate(parts), truth


def test_the_engine_applies_each_gestures_action() -> None:
    db = pyengine.load_default_database()
    recs = recordings(db["party"].motion, [100, 400, 700])
    m, stream, _ = _performer_with_gestures([(200, "arms_up"), (450, "right_up"), (700, "clap")])
    eng = pyengine.Engine(pyengine.library.data.default_graph(), seed=0, start=(2.0, 1.0, 0.0))
    eng.set_mode("avoid")
    eng.set_performer_body(m.joint_names, rest_of(m))
    eng.set_gestures(
        recs,
        {"arms_up": "mode:partner,near=1.5", "right_up": "target:performer", "clap": "pause"},
    )
    seen: list[tuple[str, int, str, tuple[float, float] | None]] = []
    for p in stream:
        eng.set_performer(pose=p)
        snap = eng.step(1)
        g = snap.gesture
        if g is not None and (not seen or seen[-1][1] != g.number):
            seen.append((g.name, g.number, snap.mode, snap.target))
            if g.name == "right_up":
                where = (float(p[0, 0]), float(p[0, 2]))
    assert [(n, k) for n, k, *_ in seen] == [("arms_up", 1), ("right_up", 2), ("clap", 3)]
    assert seen[0][2] == "partner"
    assert eng.mode_params["near"] == 1.5
    assert seen[1][3] == pytest.approx(where)
    assert eng.paused
    assert snap.gesture is not None
    assert snap.gesture.action == "pause"
    assert snap.gestures_on
    assert snap.gestures_read
    # An action that could never work is refused when mapped; one that fails when it fires
    # (a parameter out of range for the mode danced then) is reported, never raised.
    with pytest.raises(ValueError, match="unknown mode 'no_such_mode'"):
        eng.map_gesture("arms_up", "mode:no_such_mode")
    eng.map_gesture("arms_up", "param:near=1e9")
    eng.gesture_actions_on = True
    for p in gesture_frames(m, 800, "arms_up", 1.2):
        eng.set_performer(pose=p)
        snap = eng.step(1)
    for _ in range(30):
        eng.set_performer(pose=p)
        snap = eng.step(1)
    assert snap.gesture is not None
    assert snap.gesture.number == 4
    assert snap.gesture.error is not None
    assert "near" in snap.gesture.error
    assert snap.note is not None
    assert "arms_up" in snap.note


def test_a_gesture_resumes_a_paused_show() -> None:
    db = pyengine.load_default_database()
    recs = recordings(db["party"].motion, [100, 400, 700])
    m = db["travel"].motion
    eng = pyengine.Engine(pyengine.library.data.default_graph(), seed=0)
    eng.set_performer_body(m.joint_names, rest_of(m))
    eng.set_gestures(recs, {"arms_up": "resume"})
    g = gesture_frames(m, 300, "arms_up", 1.2)
    still = np.repeat(g[:1], 50, axis=0)
    stream = np.concatenate([still, g, np.repeat(g[-1:], 100, axis=0)])
    began = time.monotonic()

    def source() -> None:
        # A performer stream paced by the wall clock, as NatNet's is.
        k = min(int((time.monotonic() - began) / m.frame_time), len(stream) - 1)
        eng.set_performer(pose=stream[k])

    handle = eng.while_paused(source)
    eng.paused = True
    tick0 = eng.snapshot.tick
    done = threading.Event()
    worker = threading.Thread(target=lambda: (eng.run(seconds=0.5), done.set()), daemon=True)
    worker.start()
    assert done.wait(10.0), "the gesture did not resume the show"
    assert not eng.paused
    snap = eng.snapshot
    assert snap.gesture is not None
    assert snap.gesture.name == "arms_up"
    assert snap.gesture.action == "resume"
    assert snap.tick == tick0 + 50
    handle.unsubscribe()
    assert not eng._idle, "a source that unsubscribes is no longer called"
    # A performer skeleton without a head, hands and feet: said, not silently ignored.
    eng.set_performer_body(["a", "b"], np.array([[0, 0, 0], [0, 1, 0]], dtype=np.float32))
    assert eng.step(1).note is not None
    assert "gestures cannot be read" in eng.snapshot.note


def test_the_monitor_shows_the_gesture() -> None:
    import dataclasses
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.records import GestureEvent

    eng = pyengine.Engine(pyengine.library.data.default_graph(), seed=0)
    eng.set_performer((-2.0, -1.0))
    snap = eng.step(200)
    g = GestureEvent("arms_up", 0.5, snap.time - 1.25, 3, 1.1, "mode:echo", None)
    tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
    console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(dataclasses.replace(snap, gesture=g), tel, 120, 30))
    assert "#3 arms_up (0.50) 1.2 s ago: mode:echo" in console.export_text()


def test_the_setup_file_and_the_command_line_map_gestures(tmp_path: Path) -> None:
    from pyengine.show.config import Config, ConfigError
    from pyengine.show.settings import apply_gestures, resolve

    db = pyengine.load_default_database()
    folder = tmp_path / "gestures"
    folder.mkdir()
    for r in recordings(db["party"].motion, [100]):
        r.save(free_path(folder, r.name))
    setup = tmp_path / "stage.toml"
    setup.write_text(
        '[gestures]\nrecordings = "gestures"\nrefractory = 2.0\n'
        '[gestures.actions]\narms_up = "mode:echo"\nclap = "pause"\n'
    )
    cfg = Config.load(setup)
    eng = pyengine.Engine(pyengine.library.data.default_graph())
    settings = resolve(cfg, {"gesture": ["clap=resume"]}).gestures
    assert settings is not None
    assert settings.refractory == 2.0
    apply_gestures(eng, settings)
    assert {k: str(v) for k, v in eng.gesture_actions.items()} == {
        "arms_up": "mode:echo",
        "clap": "resume",
    }
    settings = resolve(cfg, {"gesture": ["wave=pause"]}).gestures
    assert settings is not None
    with pytest.raises(GestureError, match="no recording of the gesture wave"):
        apply_gestures(eng, settings)
    setup.write_text("[gestures]\nrecordings = 3\n")
    with pytest.raises(ConfigError, match="recordings = 3 has the wrong type"):
        Config.load(setup)


def test_the_control_channel_maps_gestures() -> None:
    from pyengine.show.control import GesturesOn, MapGesture, decode_request, encode_request
    from pyengine.show.server import Show

    for req in (MapGesture("clap", "pause"), MapGesture("clap"), GesturesOn(False)):
        assert decode_request(encode_request(req)) == req
    eng = pyengine.Engine(pyengine.library.data.default_graph())
    with Show(eng) as show:
        # No gestures are read yet: nothing to map (and nothing stored).
        none = show.handle(MapGesture("clap", "pause"))
        assert not none.ok
        assert "no gesture is called 'clap'" in (none.error or "")
        assert not eng.gesture_actions
        eng.set_gestures(recordings(pyengine.load_default_database()["party"].motion, [100]))
        assert show.handle(MapGesture("clap", "target:performer")).ok
        assert str(eng.gesture_actions["clap"]) == "target:performer"
        bad = show.handle(MapGesture("clap", "fly"))
        assert not bad.ok
        assert bad.error is not None
        assert "gesture action 'fly'" in bad.error
        assert show.handle(GesturesOn(False)).ok
        assert not eng.gesture_actions_on
        assert show.handle(MapGesture("clap", None)).ok
        assert "clap" not in eng.gesture_actions


def test_duet_gesture_records_lists_and_tests(tmp_path: Path) -> None:
    db = pyengine.load_default_database()
    take = tmp_path / "take.bvh"
    truth = write_take_with_gestures(
        db["party"].motion, take, [(150, "arms_up"), (400, "arms_up"), (650, "arms_up")]
    )
    out = tmp_path / "g"
    duet = [sys.executable, "-m", "pyengine"]
    for name, start, end in truth:
        cmd = [*duet, "gesture", "record", name, "--bvh", str(take), "--out", str(out)]
        run = subprocess.run(
            [*cmd, "--start", f"{start}", "--end", f"{end}"],
            capture_output=True,
            text=True,
            check=True,
        )
        assert "gesture 'arms_up'" in run.stdout
    assert sorted(p.name for p in out.iterdir()) == [
        "arms_up-2.npz",
        "arms_up-3.npz",
        "arms_up.npz",
    ]
    listed = subprocess.run(
        [*duet, "gesture", "list", str(out)], capture_output=True, text=True, check=True
    )
    assert listed.stdout.count("arms_up") == 3
    other = tmp_path / "other.bvh"
    write_take_with_gestures(db["travel"].motion, other, [(500, "arms_up")])
    tested = subprocess.run(
        [*duet, "gesture", "test", str(out), str(other)], capture_output=True, text=True, check=True
    )
    assert "1 gestures in" in tested.stdout, tested.stdout
    assert "arms_up" in tested.stdout
    bad = subprocess.run(
        [*duet, "gesture", "record", "x", "--bvh", str(take)], capture_output=True, text=True
    )
    assert bad.returncode != 0
    assert "--bvh needs --start and --end" in bad.stderr


def _recording() -> GestureRecording:
    m = pyengine.load_default_database()["travel"].motion.slice(0, 60)
    return record_from_motion(m, "wave", 0.0, 0.5, "travel")


def _npz(path: Path, **arrays: object) -> None:
    np.savez(path, **arrays)  # type: ignore[arg-type]


def _fields(rec: GestureRecording) -> dict[str, object]:
    return {
        "name": np.array(rec.name),
        "joint_names": np.array(rec.joint_names),
        "rest": rec.rest,
        "positions": rec.positions,
        "frame_time": np.array(rec.frame_time),
        "source": np.array(rec.source),
        "threshold": np.array(np.nan),
        "root": np.array(rec.root),
    }


def _huge_header(path: Path, rec: GestureRecording) -> None:
    """A well-formed archive whose ``positions`` header claims 4 TB (numpy's reader would
    allocate it before finding the data short)."""
    import io
    import zipfile

    with zipfile.ZipFile(path, "w") as zf:
        for key, value in _fields(rec).items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(value))
            raw = buf.getvalue()
            if key == "positions":
                header = {"descr": "<f4", "fortran_order": False, "shape": (10**12, 21, 3)}
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, header)
                raw = buf.getvalue() + raw[-64:]
            zf.writestr(f"{key}.npy", raw)


def _bomb(path: Path, rec: GestureRecording) -> None:
    """A tenth of a megabyte compressed, 105 MB unpacked (the file that cost 2 GB was this,
    larger)."""
    import zipfile

    fields = _fields(rec)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in fields.items():
            if key == "positions":
                with zf.open("positions.npy", "w", force_zip64=True) as f:
                    header = {"descr": "<f4", "fortran_order": False, "shape": (1_250_000, 7, 3)}
                    np.lib.format.write_array_header_1_0(f, header)
                    left = 1_250_000 * 7 * 3 * 4
                    while left:
                        chunk = min(left, 1 << 24)
                        f.write(bytes(chunk))
                        left -= chunk
            else:
                import io

                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(value))
                zf.writestr(f"{key}.npy", buf.getvalue())


@pytest.mark.parametrize(
    ("make", "said"),
    [
        (lambda p, r: np.save(p.with_suffix(".npy"), r.positions), "not a gesture recording"),
        (lambda p, r: _npz(p, **{**_fields(r), "threshold": np.ones(3)}), "'threshold' is"),
        (lambda p, r: _npz(p, **{**_fields(r), "joint_names": np.array("Hips")}), "joint_names"),
        (lambda p, r: _npz(p, **{**_fields(r), "name": np.array(["a", "b"])}), "'name' is"),
        (lambda p, r: _npz(p, **{**_fields(r), "root": np.array(-1)}), "root -1 is not one of"),
        (lambda p, r: _npz(p, **{**_fields(r), "root": np.array(1.5)}), "'root' is float64"),
        (lambda p, r: _npz(p, **{**_fields(r), "positions": np.ones((3, 2))}), "'positions' is"),
        (lambda p, r: _npz(p, **{k: v for k, v in _fields(r).items() if k != "rest"}), "'rest'"),
        (_huge_header, "says (1000000000000, 21, 3)"),
        (_bomb, "unpacks to 1050"),
    ],
    ids=[
        "npy",
        "threshold",
        "names-0d",
        "name-array",
        "root",
        "root-float",
        "positions",
        "missing",
        "4TB-header",
        "zip-bomb",
    ],
)
def test_a_malformed_recording_is_named_not_an_internal_error(
    make: Callable[[Path, GestureRecording], None], said: str, tmp_path: Path
) -> None:
    import tracemalloc

    rec = _recording()
    path = tmp_path / "bad.npz"
    make(path, rec)
    if not path.exists():  # np.save added .npy: rename it, as a user would have
        path.with_suffix(".npy").rename(path)
    tracemalloc.start()
    try:
        with pytest.raises(GestureError, match=r"bad\.npz: ") as info:
            GestureRecording.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert said in str(info.value)
    assert peak < 16 << 20  # the 981 KB file that cost 2 GB
    assert GestureRecording.load(_saved(rec, tmp_path)).root == rec.root


def _saved(rec: GestureRecording, folder: Path) -> Path:
    return rec.save(folder / "good.npz")
