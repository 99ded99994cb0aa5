"""Stage outputs (issue 16, first slice): the dancer as OSC. A receiver written from the
README's description of the ``/duet`` scheme, on python-osc's own server, rebuilds every
tick's pose from what the show sends and checks it against the snapshots; bundles stay under
the UDP limit, sending never raises, and the counts reach the telemetry and the monitor."""

from __future__ import annotations

import collections
import struct
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import ThreadingOSCUDPServer

import pyengine
import pyengine.data
from pyengine.outputs import MAX_DATAGRAM, OscOutput, _bundles, osc_name, parse_target

if TYPE_CHECKING:
    from pyengine.records import TickSnapshot


class Receiver:
    """Everything received, by address, in order; served on a free loopback port."""

    def __init__(self) -> None:
        self.got: dict[str, list[tuple[object, ...]]] = collections.defaultdict(list)
        self.lock = threading.Lock()
        d = Dispatcher()
        d.set_default_handler(self._on)
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _on(self, address: str, *args: object) -> None:
        with self.lock:
            self.got[address].append(args)

    def wait(self, address: str, n: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if len(self.got[address]) >= n:
                    return
            time.sleep(0.01)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver() -> collections.abc.Iterator[Receiver]:
    r = Receiver()
    yield r
    r.close()


def test_a_receiver_rebuilds_every_tick_from_the_duet_scheme(receiver: Receiver) -> None:
    graph = pyengine.data.default_graph()
    eng = pyengine.Engine(graph, seed=3)
    eng.set_mode("avoid")
    eng.set_performer((-2.0, -1.0))
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names, dancer="ada")
    snaps: list[TickSnapshot] = []

    def send(s: TickSnapshot) -> None:
        snaps.append(s)
        out.send(s)

    with eng.subscribe(send):
        for _ in range(300):
            eng.step(1)
            time.sleep(0.0005)  # a show's pace, not a flood
        eng.set_mode("seek")
        eng.set_target((1.0, 1.0))
        eng.step(5)
    receiver.wait("/duet/ada/tick", len(snaps))
    ticks = receiver.got["/duet/ada/tick"]
    assert [t for t, _ in ticks] == [s.tick for s in snaps], "every tick, in order"
    names = graph.joint_names
    for j, name in enumerate(names):
        got = np.array(receiver.got[f"/duet/ada/{osc_name(name)}"], dtype=np.float64)
        assert got.shape == (len(snaps), 7)
        want_p = np.array([s.positions[j] for s in snaps], dtype=np.float64)
        want_q = np.array([s.rotations[j] for s in snaps], dtype=np.float64)
        np.testing.assert_allclose(got[:, :3], want_p, atol=1e-6)
        np.testing.assert_allclose(got[:, 3:], want_q, atol=1e-6)
    root = np.array(receiver.got["/duet/ada/root"])
    np.testing.assert_allclose(root[:, :3], [s.root for s in snaps], atol=1e-5)
    np.testing.assert_allclose(root[:, 3], [s.heading for s in snaps], atol=1e-6)
    assert receiver.got["/duet/ada/mode"] == [("seek",)]
    state = out.state()
    assert (state.bundles, state.dropped, state.last_error) == (len(snaps), 0, None)
    assert state.datagrams == len(snaps)
    out.close()


def test_events_cue_beats_mode_changes_and_gestures(receiver: Receiver) -> None:
    import dataclasses

    from pyengine.records import GestureEvent

    graph = pyengine.data.default_graph(measure=True)
    eng = pyengine.Engine(graph, seed=0)
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names)
    snaps = []
    for _ in range(600):
        snaps.append(eng.step(1))
    g = GestureEvent("clap", 0.5, snaps[-1].time, 1, 1.0, "pause")
    snaps.append(dataclasses.replace(eng.step(1), gesture=g))
    for s in snaps:
        out.send(s)
        time.sleep(0.0005)  # a show's pace: a flood would overrun the receiver's buffer
    receiver.wait("/duet/dancer/tick", len(snaps))
    beats = [(s.beat, s.measure) for s in snaps]
    changes = [b for k, b in enumerate(beats) if k == 0 or b != beats[k - 1]]
    assert receiver.got["/duet/dancer/beat"] == [(b, m) for b, m in changes]
    assert len(changes) >= 10  # 6 s at 120 BPM
    assert receiver.got["/duet/dancer/gesture"] == [("clap", 0.5, 1)]
    out.close()


def test_bundles_are_split_under_the_udp_limit() -> None:
    from pythonosc.osc_bundle import OscBundle

    from pyengine.outputs import _message

    msgs = [_message(f"/duet/d/joint{k}", *[float(k)] * 7) for k in range(400)]
    dgrams = _bundles([struct.pack(">i", m.size) + m.dgram for m in msgs])
    assert len(dgrams) > 1
    assert all(len(d) <= MAX_DATAGRAM for d in dgrams)
    back = [m for d in dgrams for m in OscBundle(d)]
    assert [m.address for m in back] == [f"/duet/d/joint{k}" for k in range(400)]


def test_bad_targets_and_a_dead_receiver_are_reported_not_raised() -> None:
    assert parse_target("10.0.0.5:9000") == ("10.0.0.5", 9000)
    assert parse_target("stage-pc", 39539) == ("stage-pc", 39539)
    for bad in ("10.0.0.5", "host:0", ":9000", "host:abc"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            parse_target(bad)
    with pytest.raises(ValueError, match=r"OSC output no-such-host\.invalid"):
        OscOutput("no-such-host.invalid", 9000, ["Hips"])
    graph = pyengine.data.default_graph()
    eng = pyengine.Engine(graph)
    # Nothing listens there: UDP does not care, and the engine must not either.
    out = OscOutput("127.0.0.1", 9, graph.joint_names)
    for _ in range(50):
        out.send(eng.step(1))
    assert out.state().rate > 0
    out.close()


def test_the_show_sends_and_the_monitor_reports(receiver: Receiver) -> None:
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.show.server import Show

    graph = pyengine.data.default_graph()
    eng = pyengine.Engine(graph)
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names)
    with Show(eng, outputs=[out]) as show:
        show.run(seconds=0.5, realtime=False)
        latest = show.latest()
        assert latest is not None
        snap, tel = latest
    receiver.wait("/duet/dancer/tick", 50)
    assert len(receiver.got["/duet/dancer/tick"]) == 50
    (state,) = tel.outputs
    assert state.kind == "osc/duet"
    assert state.target == f"127.0.0.1:{receiver.port}"
    console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, 120, 30))
    assert f"out osc/duet 127.0.0.1:{receiver.port}" in console.export_text()
