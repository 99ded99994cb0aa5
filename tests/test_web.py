"""The tablet page's server (`frontends.web`): what it sends, what it takes, who it lets in.

Spoken to here as a page would, with the `websockets` client and plain HTTP; the page itself
is driven in a real browser in `tests/test_web_browser.py`."""

from __future__ import annotations

import asyncio
import json
import re
import socket
import stat
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

import pyengine
from frontends import bones
from pyengine import _core
from pyengine.engine.engine import Engine
from pyengine.show.addresses import web_address
from pyengine.show.control import decode_request_json
from pyengine.show.server import Show
from tests.conftest import telemetry
from tests.ports import free_tcp_pair

pytest.importorskip("websockets")

from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from frontends.web import (
    ShowSource,
    WebServer,
    frame_message,
    keep_token,
    setup_message,
    warnings_of,
)

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path


class Running:
    """A show on its own thread with the page's server in front of it."""

    def __init__(self, show: Show, **web: Any) -> None:
        self.show = show
        self.thread = threading.Thread(target=show.run, daemon=True)
        self.thread.start()
        self.web = WebServer(ShowSource(show), 0, **web).start()
        self.url = f"http://127.0.0.1:{self.web.port}"
        self.ws = f"ws://127.0.0.1:{self.web.port}/ws"

    def close(self) -> None:
        self.web.stop()
        self.show.stop()
        self.thread.join(10)
        self.show.close()


def dancing(graph: pyengine.MotionGraph, **kw: Any) -> Engine:
    e = Engine(graph, seed=3, start=(-2.0, 1.0, 0.0), **kw)
    e.set_mode("avoid")
    e.subscribe(lambda _s: e.set_performer((1.5, 1.0)))  # a performer standing still
    return e


@pytest.fixture
def running(graph: pyengine.MotionGraph) -> Iterator[Running]:
    r = Running(Show(dancing(graph)))
    yield r
    r.close()


async def _until(ws: Any, kind: str, timeout: float = 20.0) -> dict[str, Any]:
    """The next message of ``kind``."""
    async with asyncio.timeout(timeout):
        while True:
            m = json.loads(await ws.recv())
            if m["t"] == kind:
                out: dict[str, Any] = m
                return out


async def _command(ws: Any, body: dict[str, Any]) -> dict[str, Any]:
    await ws.send(json.dumps(body))
    return await _until(ws, "reply")


def _get(url: str, **headers: str) -> tuple[int, bytes, Any]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers)) as r:
            return r.status, r.read(), r.headers
    except urllib.error.HTTPError as e:
        return e.code, e.read(), e.headers


# -- the messages ---------------------------------------------------------------------------


def test_a_frame_is_the_snapshot_seen_from_above(graph: pyengine.MotionGraph) -> None:
    e = dancing(graph)
    e.set_target((2.0, -1.0))
    for _ in range(40):
        snap = e.step(1)
    tel = telemetry(parents=tuple(int(p) for p in graph.clip_motion(0).parents))
    m = frame_message(snap, tel)
    (d,) = m["dancers"]
    xz = np.asarray(d["joints"]).reshape(-1, 2)
    np.testing.assert_allclose(xz, snap.positions[:, [0, 2]], atol=5e-4)  # to the millimetre
    assert d["root"] == pytest.approx([snap.root[0], snap.root[2]], abs=1e-4)
    assert d["target"] == [2.0, -1.0]
    assert d["mode"] == "avoid"
    assert d["params"]["min_distance"] == pytest.approx(snap.mode_params["min_distance"])
    assert m["performer"]["pos"] == pytest.approx([1.5, 1.0])
    assert m["tick"] == snap.tick
    json.dumps(m, allow_nan=False)  # plain JSON, nothing a browser cannot read


def test_the_setup_carries_the_engines_mode_table_and_the_stage(
    graph: pyengine.MotionGraph,
) -> None:
    from pyengine.show.control import Modes

    parents = (-1, 0, 1, 0)
    tel = telemetry(parents=parents, stage=(10.0, 5.0), modes=("random", "avoid", "orbit"))
    reply = Show(dancing(graph)).handle(Modes())  # what the engine answers a page's server
    m = json.loads(json.dumps(setup_message(tel, reply.modes)))  # as the page reads it
    assert m["stage"] == [10.0, 5.0]
    assert m["downstage"] == [0.0, 1.0]  # the audience at +Z
    assert m["bones"] == [[0, 1], [1, 2], [0, 3]] == [list(b) for b in bones(parents)]
    table = {mode["name"]: mode for mode in _core.builtin_modes()}
    assert [x["name"] for x in m["modes"]] == ["random", "avoid", "orbit"]
    avoid = next(x for x in m["modes"] if x["name"] == "avoid")
    assert [p["name"] for p in avoid["params"]] == [p["name"] for p in table["avoid"]["params"]]
    for p, q in zip(avoid["params"], table["avoid"]["params"], strict=True):
        assert (p["unit"], p["default"], p["min"], p["max"]) == (
            q["unit"],
            q["default"],
            q["min"],
            q["max"],
        )
    # A mode the engine did not describe (here: no plugin of that name) has a button, and
    # no sliders.
    assert next(x for x in m["modes"] if x["name"] == "orbit")["params"] == []
    assert m["grid"][0] == [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]


def test_warnings_name_what_the_operator_must_see(graph: pyengine.MotionGraph) -> None:
    import dataclasses

    from pyengine.records import PerformerState

    e = dancing(graph)
    snap = e.step(1)
    assert warnings_of(snap, telemetry()) == []
    stale = PerformerState((1.0, 1.0), (0.0, 0.0), 3.5, True, None)
    off = dataclasses.replace(
        snap, performer=stale, off_stage=(0.4, 0.4, 1.0), note="mode 'orbit' took too long"
    )
    w = warnings_of(off, telemetry())
    assert w[0] == "mode 'orbit' took too long"
    assert any("stale" in x and "3.5 s" in x for x in w)
    assert any("0.40 m off the stage" in x for x in w)


def test_a_web_address_reads_port_or_host_and_port() -> None:
    assert web_address("8765") == ("127.0.0.1", 8765)
    assert web_address(9000) == ("127.0.0.1", 9000)
    assert web_address("0.0.0.0:80") == ("0.0.0.0", 80)
    assert web_address("[::1]:8765") == ("::1", 8765)
    for bad in ("", "host:", "x:99999", "8765a"):
        with pytest.raises(ValueError, match=r"\[HOST:\]PORT"):
            web_address(bad)


def test_a_page_request_is_read_with_the_control_channels_bounds() -> None:
    ident, req = decode_request_json('{"cmd": "mode", "name": "seek", "id": 4}')
    assert ident == 4
    assert type(req).__name__ == "SetMode"
    for text, why in (
        ("[" * 60_000, "nested|not JSON"),
        ('{"cmd": "fly"}', "unknown command"),
        ('{"cmd": "mode"}', "name"),
        ("x" * 70_000, "at most"),
        ('{"cmd": "target", "target": [1, 2], "colour": 3}', "unknown fields"),
    ):
        _, err = decode_request_json(text)
        assert isinstance(err, ValueError)
        assert re.search(why, str(err)), (text[:20], err)


# -- a page connected -----------------------------------------------------------------------


def test_a_page_gets_the_setup_then_frames_and_steers_the_engine(running: Running) -> None:
    engine = running.show.engine

    async def page() -> None:
        async with connect(running.ws) as ws:
            setup = await _until(ws, "setup")
            assert setup["stage"] == list(engine.stage)
            first = await _until(ws, "frame")
            later = await _until(ws, "frame")
            assert later["tick"] > first["tick"]
            r = await _command(ws, {"cmd": "mode", "name": "seek", "params": {}, "id": 1})
            assert (r["id"], r["ok"], r["mode"]) == (1, True, "seek")
            r = await _command(ws, {"cmd": "target", "target": [1.0, -1.0], "id": 2})
            assert r["ok"]
            assert r["target"] == [1.0, -1.0]
            # The frames after the reply's tick show it.
            while (f := await _until(ws, "frame"))["tick"] <= r["tick"]:
                pass
            assert f["dancers"][0]["target"] == [1.0, -1.0]
            assert f["dancers"][0]["mode"] == "seek"

    asyncio.run(page())
    assert engine.mode == "seek"
    assert engine.target == (1.0, -1.0)


def test_refusals_come_back_with_their_reason(running: Running) -> None:
    async def page() -> None:
        async with connect(running.ws) as ws:
            r = await _command(ws, {"cmd": "mode", "name": "nope", "id": "a"})
            assert (r["id"], r["ok"]) == ("a", False)
            assert "unknown mode 'nope'" in r["error"]
            r = await _command(ws, {"cmd": "target", "target": [40.0, 0.0], "id": 2})
            assert not r["ok"]
            assert "off the 8 x 6 m stage" in r["error"]
            await ws.send("{not json")
            r = await _until(ws, "reply")
            assert r["id"] is None
            assert "not JSON" in r["error"]
            await ws.send(b"\x00\x01")
            assert "JSON text" in (await _until(ws, "reply"))["error"]
            # Still connected, still steering.
            r = await _command(ws, {"cmd": "pause", "id": 3})
            assert (r["ok"], r["paused"]) == (True, True)
            r = await _command(ws, {"cmd": "resume", "id": 4})
            assert (r["ok"], r["paused"]) == (True, False)

    asyncio.run(page())
    assert running.show.engine.mode == "avoid"


def test_a_second_page_sees_what_the_first_changed(running: Running) -> None:
    async def pages() -> None:
        async with connect(running.ws) as one, connect(running.ws) as two:
            await _until(two, "frame")
            r = await _command(one, {"cmd": "mode", "name": "random", "id": 1})
            while (f := await _until(two, "frame"))["tick"] <= r["tick"]:
                pass
            assert f["dancers"][0]["mode"] == "random"
            assert len(running.web.pages) == 2

    asyncio.run(pages())


def test_a_page_that_does_not_read_never_holds_back_the_show_or_another_page(
    graph: pyengine.MotionGraph,
) -> None:
    """One latest-frame slot a page: a page whose socket is full skips frames; the others
    and the engine go on. (Eight dancers: big frames fill the slow page's socket soon.)"""
    from pyengine.engine.ensemble import Ensemble

    running = Running(Show(Ensemble.create(graph, 8, seed=1)))
    slow = socket.socket()
    slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)  # before connecting: a tiny window
    slow.connect(("127.0.0.1", running.web.port))
    slow.sendall(
        (
            f"GET /ws?rate=60 HTTP/1.1\r\nHost: 127.0.0.1:{running.web.port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    try:

        def slow_sent() -> int:
            return min((p.sent for p in running.web.pages.values()), default=0)

        async def fast() -> tuple[list[int], int, int]:
            """Fresh frames while the slow page is stuck (its count standing still)."""
            async with connect(running.ws + "?rate=60") as ws:
                ticks: list[int] = []
                still, last = 0, -1
                while still < 60 and len(ticks) < 5000:
                    ticks.append((await _until(ws, "frame"))["tick"])
                    now = slow_sent()
                    still = still + 1 if now == last else 0
                    last = now
                return ticks, last, running.show.engine.tick

        ticks, stuck_at, tick = asyncio.run(fast())
        assert len(ticks) < 5000, "the slow page never filled its socket"
        tail = ticks[-60:]  # the frames that came while the slow page stood still
        assert len(set(tail)) == 60  # each one fresh
        assert tail == sorted(tail)
        assert stuck_at < len(ticks)  # the slow page got fewer: it skipped, nothing queued
        assert tick - ticks[-60] >= 59  # and the engine went on all the while
    finally:
        slow.close()
        running.close()


def test_a_page_asks_for_its_rate_within_bounds(running: Running) -> None:
    async def page(query: str) -> int:
        async with connect(running.ws + query) as ws:
            return int((await _until(ws, "setup"))["rate"])

    assert asyncio.run(page("")) == 30
    assert asyncio.run(page("?rate=60")) == 60
    assert asyncio.run(page("?rate=1000")) == 60
    assert asyncio.run(page("?rate=nonsense")) == 30


# -- who gets in ----------------------------------------------------------------------------


def test_beyond_loopback_nothing_is_served_without_the_token(graph: pyengine.MotionGraph) -> None:
    r = Running(Show(dancing(graph)), token="s3cret-token-for-tests", require_token=True)
    try:
        status, body, _ = _get(r.url + "/")
        assert status == 401
        assert b"access link" in body  # the unlock page: nothing of the show
        assert b"page.js" not in body
        assert _get(r.url + "/page.js")[0] == 401
        assert _get(r.url + "/session")[0] == 403
        assert _get(r.url + "/session", Authorization="Bearer wrong")[0] == 403
        with pytest.raises(InvalidStatus) as refused:
            asyncio.run(_frame_from(r.ws))
        assert refused.value.response.status_code == 401
        cookie = f"{r.web.cookie}=wrong"
        with pytest.raises(InvalidStatus):
            asyncio.run(_frame_from(r.ws, Cookie=cookie))

        # The link's token, traded for the cookie, opens everything.
        status, _, headers = _get(r.url + "/session", Authorization="Bearer s3cret-token-for-tests")
        assert status == 204
        set_cookie = headers["Set-Cookie"]
        assert "HttpOnly" in set_cookie
        assert "SameSite=Strict" in set_cookie
        cookie = set_cookie.split(";")[0]
        status, body, _ = _get(r.url + "/", Cookie=cookie)
        assert status == 200
        assert b"page.js" in body
        assert _get(r.url + "/page.js", Cookie=cookie)[0] == 200
        assert asyncio.run(_frame_from(r.ws, Cookie=cookie))["t"] == "frame"
        # So does the header, for scripts.
        frame = asyncio.run(_frame_from(r.ws, Authorization="Bearer s3cret-token-for-tests"))
        assert frame["t"] == "frame"
    finally:
        r.close()


async def _frame_from(url: str, **headers: str) -> dict[str, Any]:
    async with connect(url, additional_headers=headers) as ws:
        return await _until(ws, "frame")


def test_another_sites_page_and_a_rebound_name_are_refused(running: Running) -> None:
    with pytest.raises(InvalidStatus) as refused:
        asyncio.run(_frame_from(running.ws, Origin="http://evil.example"))
    assert refused.value.response.status_code == 403
    # Its own origin is fine.
    own = f"http://127.0.0.1:{running.web.port}"
    assert asyncio.run(_frame_from(running.ws, Origin=own))["t"] == "frame"
    # A name of another site's pointed at 127.0.0.1 gets nothing on loopback.
    status, body, _ = _get(running.url + "/", Host="evil.example")
    assert status == 403
    assert b"loopback" in body


def test_listening_beyond_loopback_needs_a_token(graph: pyengine.MotionGraph) -> None:
    source = ShowSource(Show(dancing(graph)))
    with pytest.raises(ValueError, match="needs an access token"):
        WebServer(source, "0.0.0.0:0")
    assert not WebServer(source, "127.0.0.1:0").require_token
    assert WebServer(source, "0.0.0.0:0", token="t" * 20).require_token


def test_the_token_is_kept_for_its_owner_only(tmp_path: Path) -> None:
    token = keep_token(tmp_path)
    assert len(token) >= 20
    assert keep_token(tmp_path) == token  # a restart keeps the tablets' cookies good
    mode = stat.S_IMODE((tmp_path / "web.token").stat().st_mode)
    if sys.platform != "win32":
        assert mode == 0o600


def test_a_second_server_on_a_taken_port_says_so(running: Running) -> None:
    source = ShowSource(running.show)
    with pytest.raises(OSError, match=f"cannot serve the page on 127.0.0.1:{running.web.port}"):
        WebServer(source, running.web.port).start()


# -- the commands ---------------------------------------------------------------------------


def _duet(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "pyengine", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _steer(url: str, timeout: float = 60.0) -> tuple[dict[str, Any], ...]:
    """Connect (retrying while the command starts), take the setup and a frame, switch to
    seek."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            async with connect(url) as ws:
                setup = await _until(ws, "setup", timeout=timeout)
                frame = await _until(ws, "frame", timeout=timeout)
                reply = await _command(ws, {"cmd": "mode", "name": "seek", "id": 1})
                return setup, frame, reply
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


def test_duet_demo_web_and_duet_web_connect_serve_the_page(tmp_path: Path) -> None:
    publish, web, attached = free_tcp_pair(), _free_port(), _free_port()
    log = tmp_path / "show.duetlog"
    demo = _duet(
        "demo",
        "--log",
        str(log),
        "--web",
        f"127.0.0.1:{web}",
        "--publish",
        f"tcp://127.0.0.1:{publish}",
        "--frontend",
        "none",
        "--seconds",
        "120",
        "-q",
    )
    page = None
    try:
        setup, frame, reply = asyncio.run(_steer(f"ws://127.0.0.1:{web}/ws"))
        assert frame["dancers"][0]["mode"] == "avoid"
        assert reply["ok"]
        assert reply["mode"] == "seek"
        page = _duet(
            "web",
            "--connect",
            f"127.0.0.1:{publish}",
            "--listen",
            f"127.0.0.1:{attached}",
            "--seconds",
            "60",
            "--timeout",
            "30",
        )
        remote_setup, frame, reply = asyncio.run(_steer(f"ws://127.0.0.1:{attached}/ws"))
        assert frame["dancers"][0]["mode"] == "seek"  # what the first page set
        assert reply["ok"]
        # The mode table came over the control channel: the same as in the show's process.
        assert remote_setup["modes"] == setup["modes"]
        assert any(m["params"] for m in setup["modes"])
    finally:
        said = {}
        for name, p in (("web", page), ("demo", demo)):
            if p is not None:
                p.terminate()
                said[name] = p.communicate(timeout=30)[1]
    assert f"the tablet page: http://127.0.0.1:{web}/" in said["demo"]
    assert f"the tablet page: http://127.0.0.1:{attached}/" in said["web"]
    # The show's log tells the page's coming and going, and its command.
    import pyengine.log as plog

    records = list(plog.open(log).records())
    events = [r.text for r in records if isinstance(r, plog.Event)]
    assert any("a tablet page connected from 127.0.0.1" in e for e in events), events
    commands = [r for r in records if isinstance(r, plog.Command)]
    assert any(c.request["cmd"] == "mode" and c.request["name"] == "seek" for c in commands)


def test_a_request_wakes_the_show_between_ticks(graph: pyengine.MotionGraph) -> None:
    """A command is answered as soon as it comes, not at the next tick: the page's (in
    process) and the control channel's both set the loop's waker."""
    import zmq

    from pyengine.show.channel import ControlChannel
    from pyengine.show.control import Reply, Status, decode_reply, encode_request

    show = Show(dancing(graph))
    try:
        waker = show.ensemble.waker
        assert waker is not None
        assert not waker.is_set()
        show.submit(Status())
        assert waker.is_set()
    finally:
        show.close()

    woken = threading.Event()
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    channel = ControlChannel(ctx, "tcp://127.0.0.1:0", wake=woken.set)
    req = ctx.socket(zmq.REQ)
    try:
        req.connect(channel.address)
        req.send(encode_request(Status()))
        assert woken.wait(10.0)
        ((route, request),) = channel.take()
        assert isinstance(request, Status)
        channel.reply(route, Reply(ok=True))
        assert req.poll(10_000)
        assert decode_reply(req.recv()).ok
    finally:
        req.close(0)
        channel.close()
        ctx.term()
