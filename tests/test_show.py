"""The live show: publishing, the control channel, recording the dancer, the terminal monitor,
and `duet run` / `duet demo` / `duet monitor` with their errors."""

from __future__ import annotations

import io
import math
import os
import socket
import subprocess
import sys
import threading
from typing import TYPE_CHECKING

import msgpack
import numpy as np
import pytest
import zmq
from rich.console import Console

import pyengine
from frontends import monitor
from pyengine.engine.engine import Engine
from pyengine.show.config import Config, ConfigError
from pyengine.show.remote import EngineUnreachable, RemoteEngine
from pyengine.show.server import Show
from pyengine.show.wire import decode, encode
from tests.conftest import telemetry
from tests.ports import free_tcp_pair

if TYPE_CHECKING:
    from pathlib import Path

    from pyengine.records import Telemetry, TickSnapshot


def walked(graph: pyengine.MotionGraph) -> Engine:
    e = Engine(graph, seed=4, start=(-2.0, 1.0, 0.0))
    e.set_mode("avoid", min_distance=1.1)
    e.set_target((2.5, -2.0))
    for _ in range(300):
        e.set_performer((1.5, 1.0))
        e.step(1)
    return e


def test_snapshots_survive_the_wire(graph: pyengine.MotionGraph) -> None:
    s = walked(graph).snapshot
    back, tel = decode(encode(s, telemetry(parents=(-1, 0, 1))))
    np.testing.assert_array_equal(back.positions, s.positions)
    np.testing.assert_array_equal(back.rotations, s.rotations)
    assert back.performer is not None
    assert s.performer is not None
    assert back.performer.position == s.performer.position
    assert (back.tick, back.clip, back.edge, back.mode, back.target) == (
        s.tick,
        s.clip,
        s.edge,
        s.mode,
        s.target,
    )
    assert back.decision == s.decision
    assert dict(back.mode_params) == dict(s.mode_params)
    assert tel.parents == (-1, 0, 1)


def screen(snap: TickSnapshot, tel: Telemetry, w: int, h: int) -> str:
    console = Console(width=w, height=h, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, w, h))
    return console.export_text()


def test_the_monitor_shows_the_walk_in_80_by_24(graph: pyengine.MotionGraph) -> None:
    from pyengine.natnet import NatNetStats

    e = walked(graph)
    s = e.snapshot
    stats = NatNetStats(
        True, "Motive 3.1", "4.1", False, 1200, 119.0, 3, 0, 0, 2, 0, 0, 1, 4.2, 6.0, 0.01, None
    )
    text = screen(s, telemetry(natnet=stats, source="natnet 10.0.0.5:1510"), 80, 24)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) <= 24
    assert max(len(x) for x in lines) <= 80
    assert f"tick {s.tick}" in text
    assert "mode avoid" in text
    assert "min_distance=1.1" in text
    assert s.clip in text
    assert f"edge {s.edge}" in text
    assert s.performer is not None
    dist = math.dist((s.root[0], s.root[2]), s.performer.position)
    assert f"distance {dist:.2f} m" in text
    tgt = math.dist((s.root[0], s.root[2]), (2.5, -2.0))
    assert f"{tgt:.2f} m away" in text
    assert s.decision is not None
    assert s.decision.reason[:30] in text
    assert "119 fps" in text
    assert "drops 3" in text
    assert "latency 4.2 ms" in text
    # The map: D, P and X where the positions say, relative to each other.
    rows = [x for x in lines if "|" in x]
    where = {
        ch: next((r, row.index(ch)) for r, row in enumerate(rows) if ch in row) for ch in "DPX"
    }
    assert (where["P"][1] > where["D"][1]) == (s.performer.position[0] > s.root[0])
    assert (where["X"][1] > where["D"][1]) == (s.root[0] < 2.5)
    assert (where["X"][0] < where["P"][0]) == (s.performer.position[1] > -2.0)


def test_the_monitor_warns_while_the_dancer_is_off_the_stage(
    graph: pyengine.MotionGraph,
) -> None:
    # The map just lost the D and nothing warned. (The core keeps the root within 0.05 m of
    # the stage: here a snapshot says more, as a remote engine might.)
    import dataclasses

    s = walked(graph).snapshot
    assert s.off_stage == (0.0, 0.0, 0.0)
    calm = screen(s, telemetry(), 80, 30)
    assert "OFF STAGE" not in calm
    assert "off stage" not in calm
    off = dataclasses.replace(s, root=(4.3, 0.9, 0.0), off_stage=(0.3, 0.45, 2.5))
    text = screen(off, telemetry(), 80, 30)
    assert "OFF STAGE 0.30 m" in text
    assert "2.5 s, at most 0.45 m past" in text
    back, _ = decode(encode(off, telemetry()))
    assert back.off_stage == (0.3, 0.45, 2.5)  # on the wire by the derived codec


def test_the_monitor_degrades_in_a_small_terminal(graph: pyengine.MotionGraph) -> None:
    s = walked(graph).snapshot
    text = screen(s, telemetry(paused=True), 40, 12)
    lines = text.rstrip("\n").split("\n")
    assert max(len(x) for x in lines) <= 40
    assert "PAUSED" in text
    assert "mode avoid" in text
    assert "|" not in text


def show_thread(show: Show, seconds: float, realtime: bool) -> threading.Thread:
    t = threading.Thread(target=show.run, args=(seconds, realtime), daemon=True)
    t.start()
    return t


def test_the_control_channel_steers_the_dancer(graph: pyengine.MotionGraph) -> None:
    port = free_tcp_pair()
    target = (3.0, -2.0)
    engine = Engine(graph, seed=9, start=(-2.5, 2.0, 0.0))
    engine.paused = True
    # The closest the dancer comes: seek arrives, then walks on (seed 9 reaches 0.55 m at
    # 25 s and is 5 m away at 40 s on the embedded graph), so the end is not the measure.
    closest = [math.inf]
    engine.subscribe(
        lambda s: closest.__setitem__(0, min(closest[0], math.dist((s.root[0], s.root[2]), target)))
    )
    twin = Engine(graph, seed=9, start=(-2.5, 2.0, 0.0))
    with Show(engine, publish=f"tcp://127.0.0.1:{port}") as show:
        # A subscriber that never reads: the engine must not wait for it.
        ctx = zmq.Context()
        stuck = ctx.socket(zmq.SUB)
        stuck.setsockopt(zmq.SUBSCRIBE, b"")
        stuck.setsockopt(zmq.RCVHWM, 1)
        stuck.connect(f"tcp://127.0.0.1:{port}")
        worker = show_thread(show, 40.0, realtime=False)
        with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
            assert remote.status().paused is True
            remote.set_mode("seek")
            remote.set_target(target)
            with pytest.raises(ValueError, match="unknown mode"):
                remote.set_mode("nope")
            assert remote.resume().paused is False
            worker.join(timeout=60)
            assert not worker.is_alive()
            latest = remote.latest(wait=2.0)
        stuck.close(0)
        ctx.term()
        assert show.published > 1000
    twin.step(engine.tick)
    assert latest is not None
    snap = engine.snapshot
    free = math.dist((twin.snapshot.root[0], twin.snapshot.root[2]), target)
    assert snap.mode == "seek"
    assert closest[0] < free
    assert closest[0] < 1.0


def test_a_frontend_joining_late_sees_the_present(graph: pyengine.MotionGraph) -> None:
    port = free_tcp_pair()
    engine = Engine(graph, seed=1)
    with (
        Show(engine, publish=f"tcp://127.0.0.1:{port}"),
        RemoteEngine(f"127.0.0.1:{port}") as remote,
    ):
        for _ in range(2000):  # until the subscription is up (no clock: ticks, then a look)
            engine.step(1)
            if remote.latest(wait=0.01) is not None:
                break
        assert remote.latest() is not None
        before = remote.received
        for _ in range(100):  # a frontend that falls behind: a second of ticks it did not read
            engine.step(1)
        last = engine.tick
        got = None
        for _ in range(1000):  # it looks again while the engine goes on, as a live one does
            got = remote.latest(wait=0.01, after=last - 1)
            if got is not None:
                break
            engine.step(1)
        assert got is not None
        # It gets the present, not the oldest unread tick: fewer reads than ticks sent.
        assert got[0].tick >= last
        assert remote.received - before < 100


def test_an_absent_engine_is_a_clear_error() -> None:
    port = free_tcp_pair()
    with RemoteEngine(f"127.0.0.1:{port}", timeout=0.3) as remote:
        with pytest.raises(EngineUnreachable, match=f"127.0.0.1:{port + 1}"):
            remote.status()
        assert remote.latest(wait=0.1) is None


def test_recording_the_dancer(graph: pyengine.MotionGraph, tmp_path: Path) -> None:
    out = tmp_path / "dancer.bvh"
    engine = Engine(graph, seed=2, start=(1.0, -1.0, 0.5))
    engine.set_mode("random")
    seen = []
    with Show(engine, record=out) as show, engine.subscribe(seen.append):
        show.run(3.0, realtime=False)
    m = pyengine.load_bvh(out)
    assert m.num_frames == len(seen) == 300
    g = m.global_positions()
    ref = np.stack([s.positions for s in seen])
    np.testing.assert_allclose(g, ref, atol=2e-5)


def test_a_config_file(tmp_path: Path) -> None:
    good = tmp_path / "stage.toml"
    good.write_text(
        '[stage]\nwidth = 10\ndepth = 7.5\n[engine]\nmode = "seek"\ntarget = [1, -1]\n'
        '[modes.seek]\nradius = 0.3\n[publish]\naddress = "tcp://127.0.0.1:6000"\n'
    )
    cfg = Config.load(good)
    assert cfg.stage == {"width": 10, "depth": 7.5}
    assert cfg.modes["seek"] == {"radius": 0.3}
    bad = tmp_path / "bad.toml"
    bad.write_text("[natnet]\nhost = 'x'\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: unknown key 'host' in \[natnet\]"):
        Config.load(bad)
    bad.write_text("[stage]\nwidth = 'wide'\n")
    with pytest.raises(ConfigError, match="width = 'wide' has the wrong type"):
        Config.load(bad)


def duet(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.Popen(
        [sys.executable, "-m", "pyengine", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=e,
    )


def test_duet_run_and_a_monitor_attached_over_the_network(tmp_path: Path) -> None:
    port = free_tcp_pair()
    take = pyengine.default_data_dir() / "wander.bvh"
    config = tmp_path / "stage.toml"
    config.write_text('[engine]\nmode = "avoid"\n[modes.avoid]\nmin_distance = 1.3\n')
    run = duet(
        "run", "--replay", str(take), "--seconds", "12", "--config", str(config),
        "--publish", f"tcp://127.0.0.1:{port}", "-q",
    )  # fmt: skip
    try:
        mon = duet(
            "monitor", "--connect", f"127.0.0.1:{port}", "--seconds", "2", "--timeout", "20",
            env={"COLUMNS": "80", "LINES": "24"},
        )  # fmt: skip
        out, err = mon.communicate(timeout=30)
        assert mon.returncode == 0, err
        assert f"@ 127.0.0.1:{port}" in out
        assert "mode avoid" in out
        assert "min_distance=1.3" in out
        assert "replay wander.bvh" in out
        assert "fps" in out
        _, err = run.communicate(timeout=30)
        assert run.returncode == 0, err
    finally:
        run.kill()


def test_duet_demo_runs_and_ends(tmp_path: Path) -> None:
    demo = duet("demo", "--seconds", "3", env={"COLUMNS": "80", "LINES": "24"})
    out, err = demo.communicate(timeout=120)
    assert demo.returncode == 0, err
    assert "mode avoid" in out
    assert "replay wander.bvh" in out
    assert "performer" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--mode", "nope", "--no-publish", "--seconds", "1"], "unknown mode 'nope'"),
        (["run", "missing.duetgraph", "--no-publish"], "missing.duetgraph"),
        (
            ["monitor", "--connect", "127.0.0.1:{port}", "--timeout", "0.3"],
            "nothing listens there: start an engine with duet run",
        ),
        (
            ["run", "--natnet", "127.0.0.1", "--command-port", "{port}", "--no-publish"],
            "no NatNet server answered",
        ),
    ],
)
def test_errors_are_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    port = free_tcp_pair()
    argv = [a.replace("{port}", str(port)) for a in args]
    p = duet(*argv)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 1
    assert err.strip().count("\n") == 0, err
    assert message in err
    assert err.startswith("duet: error: ")


def test_a_bad_graph_file_and_a_taken_port_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.duetgraph"
    bad.write_bytes(b"not a graph")
    p = duet("run", str(bad), "--no-publish")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 1
    assert err.count("\n") == 1
    assert "bad.duetgraph" in err
    port = free_tcp_pair()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        p = duet("run", "--publish", f"tcp://127.0.0.1:{port}", "--seconds", "1")
        _, err = p.communicate(timeout=60)
    assert p.returncode == 1
    assert err.count("\n") == 1
    assert f"cannot publish on tcp://127.0.0.1:{port}" in err


def test_any_framing_on_the_control_channel_gets_an_answer(graph: pyengine.MotionGraph) -> None:
    """A multipart message (or garbage) is answered with an error and the show goes on."""
    port = free_tcp_pair()
    engine = Engine(graph, seed=1)
    with Show(engine, publish=f"tcp://127.0.0.1:{port}") as show:
        worker = show_thread(show, 3.0, realtime=True)
        ctx = zmq.Context()
        try:
            for frames in ([b"\x81\xa3cmd\xa6status", b"more"], [b"\xc1 not msgpack"]):
                req = ctx.socket(zmq.REQ)
                req.setsockopt(zmq.LINGER, 0)
                req.connect(f"tcp://127.0.0.1:{port + 1}")
                req.send_multipart(frames)
                assert req.poll(5000), "no answer"
                reply = msgpack.unpackb(req.recv())
                assert reply["ok"] is False
                assert reply["error"]
                req.close(0)
            with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
                assert remote.status().ok
        finally:
            ctx.term()
        worker.join(timeout=10)
    assert engine.tick > 100
