"""A show (the engine side): the engine with its performer source, publishing, control
channel and recording.

`Show.run` is the real-time loop of `duet run` and `duet demo`. On every tick the snapshot
goes to in-process frontends (`latest`) and, when publishing, out on a ZeroMQ PUB socket that
never blocks (a slow or absent subscriber loses old snapshots; the engine never waits). Control
commands (mode and parameters, target, pause, resume, status) arrive on a REP socket polled by
the engine's own loop, so they apply between ticks without locks.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
import warnings
from typing import TYPE_CHECKING

import numpy as np
import zmq

from pyengine._core import BvhWriter, global_to_local
from pyengine.outputs import Rate
from pyengine.records import Telemetry
from pyengine.show.addresses import control_address
from pyengine.show.control import (
    ControlError,
    Cue,
    GesturesOn,
    MapGesture,
    Pause,
    Reply,
    Request,
    Resume,
    SetMode,
    SetTarget,
    Status,
    Tap,
    decode_request,
    encode_reply,
)
from pyengine.show.keys import authenticator, is_loopback, load_server_keys, secure_server
from pyengine.show.wire import encode

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from zmq.auth.thread import ThreadAuthenticator

    from pyengine.engine import Engine
    from pyengine.natnet.client import NatNetClient
    from pyengine.natnet.server import ReplayServer
    from pyengine.outputs import Output
    from pyengine.records import TickSnapshot


class Show:
    """Run ``engine`` live: performer from ``client``, snapshots published on ``publish``
    (None: not at all), control on ``control`` (default: the port after ``publish``), the
    virtual dancer recorded to ``record``.

    ``keys`` (a folder made by ``duet keys``) encrypts both channels with CURVE and admits only
    the authorized frontends. Binding either beyond loopback without keys is refused unless
    ``insecure`` says the operator means it (anyone on the network could steer the show)."""

    def __init__(
        self,
        engine: Engine,
        *,
        client: NatNetClient | None = None,
        server: ReplayServer | None = None,
        source: str = "none",
        publish: str | None = None,
        control: str | None = None,
        record: str | Path | None = None,
        keys: str | Path | None = None,
        insecure: bool = False,
        outputs: Sequence[Output] = (),
    ) -> None:
        from pyengine.natnet.client import follow

        self.outputs = list(outputs)
        """The stage outputs every tick is sent to (`pyengine.outputs`)."""
        self.engine, self.client, self.server, self.source = engine, client, server, source
        self._ctx: zmq.Context[zmq.Socket[bytes]] | None = None
        self._pub: zmq.Socket[bytes] | None = None
        self._rep: zmq.Socket[bytes] | None = None
        self._auth: ThreadAuthenticator | None = None
        self.publish_address = publish
        self.control_address = None
        self.secure = False
        """Both channels are encrypted and only authorized frontends get in."""
        if publish is not None:
            control = control or control_address(publish)
            server_keys = None if keys is None else load_server_keys(keys)
            exposed = [a for a in (publish, control) if not is_loopback(a)]
            if exposed and server_keys is None and not insecure:
                raise OSError(
                    f"refusing to listen on {exposed[0]} without keys: anyone on that network "
                    "could watch and steer the show. Make keys with `duet keys DIR` and pass "
                    "--keys DIR (or [publish] keys), or pass --insecure on a closed network"
                )
            self._ctx = zmq.Context()
            try:
                if server_keys is not None:
                    self._auth = authenticator(self._ctx, server_keys)
                    self.secure = True
                self._pub = self._ctx.socket(zmq.PUB)
                self._pub.setsockopt(zmq.SNDHWM, 4)
                self._pub.setsockopt(zmq.LINGER, 0)
                self._rep = self._ctx.socket(zmq.REP)
                self._rep.setsockopt(zmq.LINGER, 0)
                if server_keys is not None:
                    secure_server(self._pub, server_keys)
                    secure_server(self._rep, server_keys)
                self._pub.bind(publish)
                self.control_address = control
                self._rep.bind(self.control_address)
            except zmq.ZMQError as e:
                self.close()
                what = self.control_address if self._pub is not None else publish
                raise OSError(f"cannot publish on {what}: {e} (is another engine running?)") from e
        graph = engine.graph
        ref = graph.clip_motion(0)
        self.parents = tuple(int(p) for p in ref.parents)
        self._rate = Rate()
        self._lock = threading.Lock()
        self._latest: tuple[TickSnapshot, Telemetry] | None = None
        self._stop = threading.Event()
        self._requests: collections.deque[Request] = collections.deque()
        self._last_paused_send = 0.0
        self.published = 0
        self.dropped = 0
        self.recorder: BvhWriter | None = None
        """The virtual dancer's take, on the database skeleton, one frame per tick."""
        self.record_error: str | None = None
        """Why the recording stopped early (a failed write), or None."""
        if record is not None:
            self.recorder = BvhWriter(record, ref, graph.frame_time)
        self._follow = follow(engine, client) if client is not None else None
        self._sub = engine.subscribe(self._on_tick)

    # -- the engine thread ----------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        perf_parents = None
        if self.client is not None and self.client.skeleton is not None:
            perf_parents = self.client.skeleton.parents
        return Telemetry(
            target_rate=1.0 / self.engine.graph.frame_time,
            actual_rate=self._rate.value(time.monotonic()),
            paused=self.engine.paused,
            stage=self.engine.stage,
            beats_per_measure=self.engine.graph.measure_beats,
            parents=self.parents,
            performer_parents=perf_parents,
            natnet=None if self.client is None else self.client.stats(),
            source=self.source,
            outputs=tuple(o.state() for o in self.outputs),
        )

    def _on_tick(self, snap: TickSnapshot) -> None:
        self._rate.tick(time.monotonic())
        for out in self.outputs:
            out.send(snap)  # never blocks, never raises: it counts what it could not send
        tel = self.telemetry()
        with self._lock:
            self._latest = (snap, tel)
        if self.recorder is not None:
            self._record(snap)
        self._send(snap, tel)

    def _record(self, snap: TickSnapshot) -> None:
        assert self.recorder is not None
        rot, trans = global_to_local(
            self.parents,
            snap.positions.astype(np.float64),
            snap.rotations.astype(np.float64),
        )
        try:
            self.recorder.append_local(rot.astype(np.float64), trans.astype(np.float64))
        except (OSError, ValueError) as e:
            # The recorder stops, loudly; the show (ticks, publishing, control) goes on.
            self.record_error = f"recording {self.recorder.path} stopped: {e}"
            self.engine.warn(self.record_error)
            warnings.warn(self.record_error, RuntimeWarning, stacklevel=2)
            with contextlib.suppress(OSError):
                self.recorder.close()
            self.recorder = None

    def _send(self, snap: TickSnapshot, tel: Telemetry) -> None:
        if self._pub is None:
            return
        try:
            self._pub.send(encode(snap, tel), zmq.NOBLOCK)
            self.published += 1
        except zmq.Again:
            self.dropped += 1  # a subscriber fell behind: it loses this one, we go on

    def submit(self, request: Request) -> None:
        """Queue a control request from another thread (an in-process frontend); the engine's
        loop applies it between ticks, exactly as one from the network."""
        self._requests.append(request)

    def _poll(self) -> bool:
        """Between ticks: answer control requests; True to stop."""
        while self._requests:
            reply = self.handle(self._requests.popleft())
            if not reply.ok:
                self.engine.warn(f"control request failed: {reply.error}")
        rep = self._rep
        while rep is not None:
            try:
                frames = rep.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            # Any framing gets an answer: a REP socket must reply before it reads again.
            if len(frames) != 1:
                reply = Reply(ok=False, error=f"a request is one frame, got {len(frames)}")
            else:
                try:
                    reply = self.handle(decode_request(frames[0]))
                except ControlError as e:
                    reply = Reply(ok=False, error=str(e))
            rep.send(encode_reply(reply))
        if self.engine.paused:
            latest = self.latest()
            if latest is not None:
                # Paused: keep frontends up to date (and a reconnecting one informed).
                snap, _ = latest
                now = time.monotonic()
                if now - self._last_paused_send > 0.1:
                    self._last_paused_send = now
                    self._send(snap, self.telemetry())
        return self._stop.is_set()

    def handle(self, request: Request) -> Reply:
        """Apply one control request; the reply says the engine's state, or what failed."""
        e = self.engine
        try:
            match request:
                case SetMode(name, params):
                    e.set_mode(name, **params)
                case SetTarget(target):
                    e.set_target(target)
                case Pause():
                    e.paused = True
                case Resume():
                    e.paused = False
                case Tap():
                    e.tap()
                case Cue():
                    e.cue()
                case MapGesture(name, action):
                    e.map_gesture(name, action)
                case GesturesOn(on):
                    e.gesture_actions_on = on
                case Status():
                    pass
        except (ValueError, TypeError) as err:
            return Reply(ok=False, error=f"{type(err).__name__}: {err}")
        return Reply(
            ok=True,
            tick=e.tick,
            mode=e.mode,
            paused=e.paused,
            target=e.target,
        )

    # -- running ----------------------------------------------------------------------------

    def latest(self) -> tuple[TickSnapshot, Telemetry] | None:
        """The newest snapshot and telemetry (for frontends in this process)."""
        with self._lock:
            return self._latest

    def run(self, seconds: float | None = None, realtime: bool = True) -> None:
        """The real-time loop, until ``seconds`` of show time, `stop` or Ctrl-C."""
        self.engine.run(seconds, realtime=realtime, should_stop=self._poll)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Stop everything the show owns (the recording stays complete)."""
        if getattr(self, "_sub", None) is not None:
            self._sub.unsubscribe()
        if getattr(self, "_follow", None) is not None:
            assert self._follow is not None
            self._follow.unsubscribe()
        if getattr(self, "recorder", None) is not None:
            assert self.recorder is not None
            self.recorder.close()
        for out in getattr(self, "outputs", ()):
            out.close()
        for s in (self._pub, self._rep):
            if s is not None:
                s.close(0)
        self._pub = self._rep = None
        if getattr(self, "_auth", None) is not None:
            assert self._auth is not None
            self._auth.stop()
            self._auth = None
        if self._ctx is not None:
            self._ctx.term()
            self._ctx = None
        if self.client is not None:
            self.client.close()
        if self.server is not None:
            self.server.stop()
        clock = self.engine.clock
        if clock is not None:
            clock.close()  # a sound card's stream, a Link session

    def __enter__(self) -> Show:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
