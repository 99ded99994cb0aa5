"""A running engine seen from another process or machine (`duet ... --connect HOST:PORT`).

Snapshots come on a ZeroMQ SUB socket that keeps only the newest message (``CONFLATE``): a
frontend that falls behind skips to the present, and one that reconnects picks up where the
engine is. Control requests go on a REQ socket with a timeout; a request that times out drops
the socket and opens a fresh one (ZeroMQ's "lazy pirate"), so a lost engine never wedges the
frontend.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import msgpack
import zmq

from pyengine.show import control_address, tcp_address
from pyengine.wire import Telemetry, WireError, decode

if TYPE_CHECKING:
    from pyengine.engine import TickSnapshot


class EngineUnreachable(OSError):
    """The engine did not answer a control request in time."""


class RemoteEngine:
    """Snapshots from, and control of, the engine publishing at ``address``."""

    def __init__(self, address: str, control: str | None = None, timeout: float = 1.0) -> None:
        self.address = tcp_address(address)
        self.control = tcp_address(control) if control else control_address(self.address)
        self.timeout = timeout
        self._ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
        self._sub = self._ctx.socket(zmq.SUB)
        self._sub.setsockopt(zmq.CONFLATE, 1)
        self._sub.setsockopt(zmq.LINGER, 0)
        self._sub.setsockopt(zmq.SUBSCRIBE, b"")
        self._sub.connect(self.address)
        self._req: zmq.Socket[bytes] | None = None
        self._last: tuple[TickSnapshot, Telemetry] | None = None
        self.errors = 0
        self.received = 0
        self.last_received: float | None = None

    def latest(self, wait: float = 0.0) -> tuple[TickSnapshot, Telemetry] | None:
        """The newest snapshot (waiting up to ``wait`` seconds for one), or the last one seen."""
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
        return self._last

    def request(self, **request: Any) -> dict[str, Any]:
        """Send one control request; raises `EngineUnreachable` after ``timeout``."""
        if self._req is None:
            self._req = self._ctx.socket(zmq.REQ)
            self._req.setsockopt(zmq.LINGER, 0)
            self._req.connect(self.control)
        self._req.send(msgpack.packb(request, use_bin_type=True))
        if not self._req.poll(int(self.timeout * 1000)):
            self._req.close(0)
            self._req = None
            raise EngineUnreachable(
                f"no engine answered on {self.control} within {self.timeout:g} s"
            )
        reply = msgpack.unpackb(self._req.recv(), raw=False)
        if not isinstance(reply, dict):
            raise EngineUnreachable(f"{self.control} answered something that is not a reply")
        if not reply.get("ok", False):
            raise ValueError(str(reply.get("error", "the engine refused the request")))
        return reply

    def set_mode(self, name: str, **params: Any) -> dict[str, Any]:
        return self.request(cmd="mode", name=name, params=params)

    def set_target(self, target: tuple[float, float] | None) -> dict[str, Any]:
        return self.request(cmd="target", target=None if target is None else list(target))

    def pause(self) -> dict[str, Any]:
        return self.request(cmd="pause")

    def resume(self) -> dict[str, Any]:
        return self.request(cmd="resume")

    def status(self) -> dict[str, Any]:
        return self.request(cmd="status")

    def close(self) -> None:
        self._sub.close(0)
        if self._req is not None:
            self._req.close(0)
        self._ctx.term()

    def __enter__(self) -> RemoteEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
