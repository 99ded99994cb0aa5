"""The control channel's server: requests read, bounded and decoded on a thread of their own,
applied by the engine's loop between ticks, a bounded number each time.

A ROUTER socket (REQ clients see a REP) lives on the channel's thread. There, every message
is checked before anything else is done with it: larger than `MAX_WIRE_BYTES` and ZeroMQ
drops the connection without buffering it; larger than `MAX_REQUEST_BYTES`, nested too
deeply or holding too many values and it gets an error reply (`pyengine.show.codec`); a request
that decodes waits in a queue of at most `MAX_PENDING`, past which the show answers that it
is busy. The engine's loop takes at most `PER_TICK` requests a tick (`take`), so no flood
of requests, however pipelined, stalls a tick; its replies go back to the thread over an
inproc pair and on to the client that asked. Connections that never complete ZeroMQ's
handshake are dropped after `HANDSHAKE_SECONDS`, so idle sockets cannot hold the port's file
descriptors, and the process may open as many as its hard limit allows (`raise_fd_limit`).
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import threading
from typing import TYPE_CHECKING

import zmq

from pyengine import system
from pyengine.show.control import ControlError, Reply, Request, decode_request, encode_reply

if TYPE_CHECKING:
    from collections.abc import Callable

    from pyengine.show.keys import ServerKeys

MAX_WIRE_BYTES = 1 << 20
"""A message larger than this is never read: ZeroMQ drops the connection that sent it."""

MAX_PENDING = 256
"""Requests decoded and waiting for the engine; past it, a request is answered "busy"."""

PER_TICK = 16
"""Requests the engine applies between two ticks, at most (the rest wait for the next)."""

HANDSHAKE_SECONDS = 2.0
"""A connection that has not finished ZeroMQ's handshake by then is closed."""

FD_LIMIT = 65536
"""File descriptors the show asks for (its hard limit if lower): idle connections exhaust a
soft limit of 1024 long before they exhaust this."""

_POLL_MS = 100


def raise_fd_limit(want: int = FD_LIMIT) -> int:
    """Raise this process's soft limit on open files towards ``want`` (`pyengine.system`);
    the limit in force (-1 where the OS has none to set)."""
    return system.raise_fd_limit(want)


def harden(sock: zmq.Socket[bytes]) -> None:
    """Options every listening socket of the show gets: bounded messages, a short handshake,
    no lingering on close."""
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.MAXMSGSIZE, MAX_WIRE_BYTES)
    sock.setsockopt(zmq.HANDSHAKE_IVL, int(HANDSHAKE_SECONDS * 1000))


_pairs = itertools.count()


class ControlChannel:
    """The control channel bound at ``address`` in ``ctx`` (CURVE with ``keys``), served on a
    thread until `close`."""

    def __init__(
        self,
        ctx: zmq.Context[zmq.Socket[bytes]],
        address: str,
        keys: ServerKeys | None = None,
        wake: Callable[[], object] | None = None,
    ) -> None:
        """``wake()`` is called on the channel's thread when a request is queued (the show's
        loop then answers it at once)."""
        from pyengine.show.keys import secure_server

        self.address = address
        self._wake = wake
        self.refused = 0
        """Requests answered with an error before reaching the engine (bad, too big, busy)."""
        self._pending: collections.deque[tuple[list[bytes], Request]] = collections.deque()
        self._stop = threading.Event()
        pair = f"inproc://duet-control-{id(self)}-{next(_pairs)}"
        self._router = ctx.socket(zmq.ROUTER)
        harden(self._router)
        if keys is not None:
            secure_server(self._router, keys)
        self._replies_in = ctx.socket(zmq.PAIR)
        self._replies_out = ctx.socket(zmq.PAIR)
        for s in (self._replies_in, self._replies_out):
            s.setsockopt(zmq.LINGER, 0)
        try:
            self._router.bind(address)
            self._replies_in.bind(pair)
            self._replies_out.connect(pair)
        except zmq.ZMQError:
            self._close_sockets()
            raise
        self.address = self._router.getsockopt_string(zmq.LAST_ENDPOINT)
        self._thread = threading.Thread(target=self._serve, name="duet-control", daemon=True)
        self._thread.start()

    # -- the channel's thread ---------------------------------------------------------------

    def _serve(self) -> None:
        poller = zmq.Poller()
        poller.register(self._router, zmq.POLLIN)
        poller.register(self._replies_in, zmq.POLLIN)
        while not self._stop.is_set():
            try:
                ready = dict(poller.poll(_POLL_MS))
            except zmq.ZMQError:
                return  # the context is ending
            if self._replies_in in ready:
                while True:
                    try:
                        frames = self._replies_in.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._send(frames)
            if self._router in ready:
                for _ in range(PER_TICK * 4):  # a burst, then the replies get their turn
                    try:
                        frames = self._router.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._read(frames)

    def _send(self, frames: list[bytes]) -> None:
        with contextlib.suppress(zmq.ZMQError):  # a client gone meanwhile: nobody to tell
            self._router.send_multipart(frames, zmq.NOBLOCK)

    def _read(self, frames: list[bytes]) -> None:
        # A REQ client's message is [identity, b"", body]; anything else is answered too.
        try:
            k = frames.index(b"", 1)
        except ValueError:
            k = 0
        route, body = frames[: k + 1], frames[k + 1 :]
        if len(body) != 1:
            self._refuse(route, f"a request is one frame, got {len(body)}")
            return
        try:
            request = decode_request(body[0])
        except ControlError as e:
            self._refuse(route, str(e))
            return
        if len(self._pending) >= MAX_PENDING:
            self._refuse(route, f"the show is busy: {MAX_PENDING} requests are waiting")
            return
        self._pending.append((route, request))
        if self._wake is not None:
            self._wake()

    def _refuse(self, route: list[bytes], error: str) -> None:
        self.refused += 1
        self._send([*route, encode_reply(Reply(ok=False, error=error))])

    # -- the engine's thread ----------------------------------------------------------------

    def take(self, most: int = PER_TICK) -> list[tuple[list[bytes], Request]]:
        """Up to ``most`` requests waiting, oldest first, each with where its reply goes."""
        out: list[tuple[list[bytes], Request]] = []
        while self._pending and len(out) < most:
            out.append(self._pending.popleft())
        return out

    def reply(self, route: list[bytes], reply: Reply) -> None:
        """Answer the request that came by ``route`` (from `take`)."""
        with contextlib.suppress(zmq.ZMQError):
            self._replies_out.send_multipart([*route, encode_reply(reply)])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2 * _POLL_MS / 1000 + 1)
        self._close_sockets()

    def _close_sockets(self) -> None:
        for s in (self._router, self._replies_in, self._replies_out):
            s.close(0)
