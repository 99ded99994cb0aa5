"""A running engine seen from another process or machine (`duet ... --connect HOST:PORT`).

Snapshots come on a ZeroMQ SUB socket that keeps only the newest message (``CONFLATE``): a
frontend that falls behind skips to the present, and one that reconnects picks up where the
engine is. Control requests go on a REQ socket with a timeout; a request that times out drops
the socket and opens a fresh one (ZeroMQ's "lazy pirate"), so a lost engine never wedges the
frontend. ``keys`` (a folder from ``duet keys`` holding ``client.key_secret`` and
``server.key``) speaks CURVE to an engine that was given keys.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import zmq

from pyengine.show.addresses import control_address, tcp_address
from pyengine.show.control import (
    ControlError,
    GesturesOn,
    MapGesture,
    Pause,
    Reply,
    Request,
    Resume,
    SetMode,
    SetTarget,
    Status,
    decode_reply,
    encode_request,
)
from pyengine.show.keys import AUTHORIZED, CLIENT, load_client_keys, secure_client
from pyengine.show.wire import WireError, decode

if TYPE_CHECKING:
    from pathlib import Path

    from pyengine.records import Telemetry, TickSnapshot


class EngineUnreachable(OSError):
    """The engine did not answer a control request in time."""


class RemoteEngine:
    """Snapshots from, and control of, the engine publishing at ``address``."""

    def __init__(
        self,
        address: str,
        control: str | None = None,
        timeout: float = 1.0,
        keys: str | Path | None = None,
        name: str = CLIENT,
    ) -> None:
        self.address = tcp_address(address)
        self.control = tcp_address(control) if control else control_address(self.address)
        self.timeout = timeout
        self._keys = None if keys is None else load_client_keys(keys, name)
        self._ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
        self._sub = self._ctx.socket(zmq.SUB)
        if self._keys is not None:
            secure_client(self._sub, self._keys)
        self._sub.setsockopt(zmq.CONFLATE, 1)
        self._sub.setsockopt(zmq.LINGER, 0)
        self._sub.setsockopt(zmq.SUBSCRIBE, b"")
        # What the connection went through, for `silence`: a frontend the engine's keys
        # refuse sees the same silence as one with no engine to talk to.
        self._monitor: zmq.Socket[bytes] | None = self._sub.get_monitor_socket(
            zmq.EVENT_CONNECTED
            | zmq.EVENT_HANDSHAKE_SUCCEEDED
            | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
            | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
            | zmq.EVENT_HANDSHAKE_FAILED_AUTH
        )
        self._link: dict[str, int] = {}
        self._sub.connect(self.address)
        self._req: zmq.Socket[bytes] | None = None
        self._last: tuple[TickSnapshot, Telemetry] | None = None
        self.errors = 0
        self.received = 0
        self.last_received: float | None = None

    def latest(
        self, wait: float = 0.0, after: int | None = None
    ) -> tuple[TickSnapshot, Telemetry] | None:
        """The newest snapshot (waiting up to ``wait`` seconds for one), or the last one seen.
        With ``after`` (a reply's ``tick``), wait up to ``wait`` seconds for a snapshot of a
        later tick, one that shows what the request changed; None if none came in time."""
        deadline = time.monotonic() + wait
        while True:
            self._receive(max(0.0, deadline - time.monotonic()))
            if after is None:
                return self._last
            if self._last is not None and self._last[0].tick > after:
                return self._last
            if time.monotonic() >= deadline:
                return None

    def _receive(self, wait: float) -> None:
        if self._sub.poll(int(wait * 1000)):
            try:
                raw = self._sub.recv(zmq.NOBLOCK)
                self._last = decode(raw)
                self.received += 1
                self.last_received = time.monotonic()
            except zmq.Again:
                pass
            except WireError:
                self.errors += 1

    def silence(self) -> str:
        """Why no snapshot has come, as far as the connection tells: nothing listens there,
        the engine wants keys (or none), it refused this frontend's keys, or it let this
        frontend in and has sent nothing."""
        from zmq.utils.monitor import recv_monitor_message

        while self._monitor is not None and self._monitor.poll(0):
            name = zmq.Event(recv_monitor_message(self._monitor)["event"]).name or "?"
            self._link[name] = self._link.get(name, 0) + 1
        seen = self._link
        keys = self._keys is not None
        if "HANDSHAKE_SUCCEEDED" in seen:
            return "an engine let this frontend in and has sent no snapshot"
        if "HANDSHAKE_FAILED_AUTH" in seen:
            return (
                "the engine refused this frontend's key: its public key is not in the "
                f"engine's keys folder's {AUTHORIZED}/ (add it with duet keys DIR --client NAME)"
            )
        if "HANDSHAKE_FAILED_PROTOCOL" in seen or "HANDSHAKE_FAILED_NO_DETAIL" in seen:
            if not keys:
                return "the engine there wants keys: pass --keys with its folder"
            if "HANDSHAKE_FAILED_PROTOCOL" in seen:
                return "the engine there takes no keys: leave out --keys"
            return (
                "the engine there does not know these keys: is server.key in the --keys "
                "folder that engine's?"
            )
        if "CONNECTED" in seen:
            return "something listens there that is not a Duet engine"
        return "nothing listens there: start an engine with duet run"

    def request(self, request: Request) -> Reply:
        """Send one control request; raises `EngineUnreachable` after ``timeout`` and
        ValueError with the engine's message when it refuses."""
        if self._req is None:
            self._req = self._ctx.socket(zmq.REQ)
            self._req.setsockopt(zmq.LINGER, 0)
            if self._keys is not None:
                secure_client(self._req, self._keys)
            self._req.connect(self.control)
        self._req.send(encode_request(request))
        if not self._req.poll(int(self.timeout * 1000)):
            self._req.close(0)
            self._req = None
            raise EngineUnreachable(
                f"no engine answered on {self.control} within {self.timeout:g} s"
            )
        try:
            reply = decode_reply(self._req.recv())
        except ControlError as e:
            raise EngineUnreachable(f"{self.control} answered {e}") from None
        if not reply.ok:
            raise ValueError(reply.error or "the engine refused the request")
        return reply

    def set_mode(self, name: str, dancer: str | None = None, **params: Any) -> Reply:
        """Mode ``name`` with ``params`` for ``dancer`` (every dancer for None)."""
        return self.request(SetMode(name, params, dancer))

    def set_target(self, target: tuple[float, float] | None, dancer: str | None = None) -> Reply:
        """The choreographer's point for ``dancer`` (every dancer for None)."""
        point = None if target is None else (target[0], target[1])
        return self.request(SetTarget(point, dancer))

    def pause(self) -> Reply:
        return self.request(Pause())

    def resume(self) -> Reply:
        return self.request(Resume())

    def map_gesture(self, name: str, action: str | None) -> Reply:
        """Make gesture ``name`` do ``action`` (None: only report it)."""
        return self.request(MapGesture(name, action))

    def gestures_on(self, on: bool) -> Reply:
        """Turn the gestures' actions on or off."""
        return self.request(GesturesOn(on))

    def status(self, dancer: str | None = None) -> Reply:
        """The state of ``dancer`` (the first for None) and every dancer's name."""
        return self.request(Status(dancer))

    def close(self) -> None:
        if self._monitor is not None:
            self._sub.disable_monitor()
            self._monitor.close(0)
            self._monitor = None
        self._sub.close(0)
        if self._req is not None:
            self._req.close(0)
        self._ctx.term()

    def __enter__(self) -> RemoteEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
