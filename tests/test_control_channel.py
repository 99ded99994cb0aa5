"""The control channel under floods: requests bounded in size and count, decoded off the
engine's thread, applied a bounded number a tick; idle connections cannot lock it; a paused
show still shows what its requests changed."""

from __future__ import annotations

import collections
import contextlib
import socket
import subprocess
import sys
import threading
import time
from typing import TYPE_CHECKING

import msgpack
import pytest
import zmq

from pyengine.engine.engine import Engine
from pyengine.show.channel import MAX_PENDING, PER_TICK
from pyengine.show.control import MAX_REQUEST_BYTES, Pause, Resume, SetMode, SetTarget, Status
from pyengine.show.remote import RemoteEngine
from pyengine.show.server import Show
from tests.ports import free_tcp_pair

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

    import pyengine


def _running(show: Show, seconds: float) -> threading.Thread:
    t = threading.Thread(target=show.run, args=(seconds, True), daemon=True)
    t.start()
    return t


def _dealer(ctx: zmq.Context, port: int) -> zmq.Socket:
    # A DEALER pipelines: it sends without waiting for replies, as a hostile client would.
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(f"tcp://127.0.0.1:{port}")
    return s


def _replies(sock: zmq.Socket, n: int, seconds: float) -> list[dict]:
    out = []
    deadline = time.monotonic() + seconds
    while len(out) < n and time.monotonic() < deadline:
        if sock.poll(200):
            frames = sock.recv_multipart()
            out.append(msgpack.unpackb(frames[-1]))
    return out


@contextlib.contextmanager
def _live(graph: pyengine.MotionGraph) -> Iterator[tuple[Show, Engine, int, zmq.Context]]:
    """A show publishing on free loopback ports, running on a thread, with a context for
    the test's own sockets; all stopped afterwards."""
    port = free_tcp_pair()
    engine = Engine(graph, seed=1)
    with Show(engine, publish=f"tcp://127.0.0.1:{port}") as show:
        worker = _running(show, 30.0)
        ctx = zmq.Context()
        try:
            yield show, engine, port, ctx
        finally:
            ctx.destroy(linger=0)
            show.stop()
            worker.join(timeout=10)


def test_pipelined_requests_are_applied_a_bounded_number_a_tick(
    graph: pyengine.MotionGraph,
) -> None:
    # 2000 pipelined requests were all applied in one pause of 0.39 s with no tick between.
    with _live(graph) as (_, _, port, ctx):
        dealer = _dealer(ctx, port + 1)
        body = msgpack.packb({"cmd": "status"})
        for _ in range(2000):
            dealer.send_multipart([b"", body])
        got = _replies(dealer, 2000, 25.0)
        assert len(got) == 2000  # every request is answered: applied, or refused as busy
        applied = [r for r in got if r["ok"]]
        busy = [r for r in got if not r["ok"]]
        assert all("busy" in r["error"] for r in busy)
        assert len(applied) >= MAX_PENDING
        per_tick = collections.Counter(r["tick"] for r in applied)
        assert max(per_tick.values()) <= PER_TICK
        assert len(per_tick) >= len(applied) // PER_TICK
        with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
            assert remote.status().ok  # and the channel serves the next client at once


def test_oversized_requests_never_reach_the_engine(graph: pyengine.MotionGraph) -> None:
    # A 13 MB request froze the show for 4.7 s; 1 MB with 100k keys for 441 ms.
    with _live(graph) as (_, engine, port, ctx):
        big = _dealer(ctx, port + 1)
        big.send_multipart([b"", b"\x00" * (13 << 20)])  # dropped unread by ZeroMQ
        mid = _dealer(ctx, port + 1)
        mid.send_multipart([b"", msgpack.packb({"cmd": "gesture", "name": "x" * 200_000})])
        (reply,) = _replies(mid, 1, 10.0)
        assert reply["ok"] is False
        assert f"at most {MAX_REQUEST_BYTES} are read" in reply["error"]
        keys = _dealer(ctx, port + 1)
        keys.send_multipart([b"", msgpack.packb({"cmd": "mode", "name": "avoid", "params": {}})])
        (reply,) = _replies(keys, 1, 10.0)
        assert reply["ok"] is True
        before = engine.tick
        with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
            assert remote.status().ok
        deadline = time.monotonic() + 10.0
        while engine.tick <= before and time.monotonic() < deadline:
            time.sleep(0.02)
        assert engine.tick > before  # the show went on


def test_idle_connections_cannot_lock_the_control_channel_out(tmp_path: Path) -> None:
    # 1213 idle TCP connections used up the engine's file descriptors and control never
    # answered again. The engine here may hold only 256 (its hard limit): 400 connections
    # that never speak ZeroMQ are closed after the handshake interval, and a frontend gets in.
    import resource

    port = free_tcp_pair()

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (256, 256))

    argv = ["run", "-q", "--frontend", "none", "--seconds", "90"]
    log = tmp_path / "engine.log"
    idle: list[socket.socket] = []
    with (
        log.open("w") as err,
        subprocess.Popen(
            [sys.executable, "-m", "pyengine", *argv, "--publish", f"tcp://127.0.0.1:{port}"],
            preexec_fn=limit,
            stdout=subprocess.DEVNULL,
            stderr=err,
        ) as engine,
    ):
        try:
            with RemoteEngine(f"127.0.0.1:{port}", timeout=60.0) as remote:
                assert remote.status().ok  # the engine is up
            for _ in range(400):
                s = socket.socket()
                s.setblocking(False)
                s.connect_ex(("127.0.0.1", port + 1))
                idle.append(s)
            with RemoteEngine(f"127.0.0.1:{port}", timeout=30.0) as remote:
                assert remote.status().ok
            assert engine.poll() is None, log.read_text()
        finally:
            for s in idle:
                s.close()
            engine.terminate()
            engine.wait(timeout=10)


def test_a_paused_show_shows_what_its_requests_change(graph: pyengine.MotionGraph) -> None:
    # In process (the stage view's `duet demo --frontend stage`): space paused the engine but
    # the header never said PAUSED, a mode key changed nothing shown, and a paused demo never
    # ended, since no tick came to carry any of it.
    engine = Engine(graph, seed=2)
    with Show(engine) as show:
        worker = _running(show, 3.0)

        def latest_when(ok: object, seconds: float = 10.0) -> tuple:
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                got = show.latest()
                if got is not None and ok(got):  # type: ignore[operator]
                    return got
                time.sleep(0.01)
            pytest.fail("the in-process frontend never saw the change")

        latest_when(lambda g: g[0].tick > 10)
        show.submit(Pause())
        snap, tel = latest_when(lambda g: g[1].paused)
        tick = snap.tick
        show.submit(SetMode("seek"))
        show.submit(SetTarget((1.0, 1.0)))
        snap, tel = latest_when(lambda g: g[0].mode == "seek" and g[0].target == (1.0, 1.0))
        assert tel.paused
        assert snap.tick == tick  # shown, not danced
        show.submit(Resume())
        latest_when(lambda g: not g[1].paused and g[0].tick > tick)
        show.submit(Pause())
        # Three seconds of show, paused after about one: it ends all the same.
        worker.join(timeout=10)
        assert not worker.is_alive()
        assert show.paused_seconds > 0


def test_a_reply_says_from_which_tick_a_change_shows(graph: pyengine.MotionGraph) -> None:
    port = free_tcp_pair()
    engine = Engine(graph, seed=1)
    with Show(engine, publish=f"tcp://127.0.0.1:{port}") as show:
        worker = _running(show, 20.0)
        try:
            with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
                assert remote.latest(wait=5.0) is not None
                for target in [(1.0, -1.0), (-2.0, 0.5), (0.5, 2.0)]:
                    reply = remote.set_target(target)
                    assert reply.tick is not None
                    got = remote.latest(wait=5.0, after=reply.tick)
                    assert got is not None
                    assert got[0].tick > reply.tick
                    assert got[0].target == target
                assert remote.request(Status()).ok
        finally:
            show.stop()
            worker.join(timeout=10)
