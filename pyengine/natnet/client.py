"""A NatNet client: the live performer from Motive (or `duet natnet-serve`).

One background thread owns the sockets: it drains every ready packet (so the newest frame is
never stuck behind stale ones), decodes, keeps the newest performer pose, sends keep-alives in
unicast and echo requests for clock sync, re-requests model definitions when the stream says
they changed or names an unknown skeleton, and reconnects when the server goes silent. A bad
packet is counted and skipped: nothing that arrives on the network stops ingestion.
"""

from __future__ import annotations

import collections
import contextlib
import math
import select
import socket
import struct
import threading
import time
import warnings
from concurrent.futures import Future
from typing import TYPE_CHECKING, Protocol

from pyengine.natnet.protocol import (
    DEFAULT_COMMAND_PORT,
    OUTPUT_APPLICATION,
    OUTPUT_MARK,
    DecodeError,
    FrameOfData,
    Message,
    ModelDefinitions,
    ServerInfo,
    SkeletonData,
    Version,
    check_version,
    decode_frame,
    decode_model_definitions,
    decode_response,
    decode_server_info,
    encode_connect,
    encode_request,
    packet,
    response_float,
    split_header,
)
from pyengine.natnet.skeleton import (
    Coordinates,
    PerformerPose,
    PerformerSkeleton,
    PoseSolver,
    VelocityEstimator,
    make_pose,
)
from pyengine.net import LOOPBACK, is_loopback_host
from pyengine.records import NatNetStats
from pyengine.system import multicast_receiver

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np
    import numpy.typing as npt

    from pyengine.engine.engine import Engine
    from pyengine.engine.engine import Subscription as EngineSubscription
    from pyengine.engine.ensemble import Ensemble

RECV_BUFFER = 1 << 16
RESTART_GAP = 1000
"""A frame number this far ahead of the last one is a restart or a seek, not a loss."""
REORDER_WINDOW = 64
"""A frame number at most this far behind the last one is a late packet (dropped); further
behind, the server's count started again (a restart or a loop) and the frame is followed."""
HOLD_LIMIT = 1.0
"""Seconds frames wait for the model definitions after a restart, then go on with the
skeleton known (or are dropped if none is)."""
HELD_FRAMES = 4096
"""Frames kept while waiting for definitions (over 10 s at 360 Hz): none lost to a restart."""
RECONNECT_AFTER = 0.25
"""Seconds without a packet after which the client says hello again: a restarted unicast
server streams to it again at once, well within the silence timeout."""
SUPPORTED = (Version(3, 0), Version(4, 2))
"""NatNet versions this client reads, inclusive."""


class NatNetTimeout(TimeoutError):
    """No NatNet server answered (or no frame came) in time."""


class Subscription:
    def __init__(self, client: NatNetClient, callback: Callable[[PerformerPose], object]) -> None:
        self._client, self.callback = client, callback

    def unsubscribe(self) -> None:
        self._client._unsubscribe(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.unsubscribe()


class NatNetClient:
    """Connect to a NatNet server and follow its skeleton stream.

    ``multicast``, ``group`` and ``data_port`` default to what the server announces.
    ``interface`` is the local address to join the multicast group on (default: loopback for a
    loopback server, otherwise any). ``skeleton`` picks a skeleton by name (default: the
    first). ``version`` asks a NatNet 4 server for another bitstream (unicast only).
    """

    def __init__(
        self,
        server: str = LOOPBACK,
        *,
        command_port: int = DEFAULT_COMMAND_PORT,
        data_port: int | None = None,
        multicast: bool | None = None,
        group: str | None = None,
        interface: str | None = None,
        skeleton: str | None = None,
        coordinates: Coordinates = "auto",
        version: Version | None = None,
        timeout: float = 3.0,
        keepalive: float = 1.0,
        silence: float = 1.0,
        name: str = "duet",
    ) -> None:
        self.server, self.command_port = server, command_port
        self._want_data_port, self._want_multicast, self._want_group = data_port, multicast, group
        self.interface = interface or (LOOPBACK if is_loopback_host(server) else "0.0.0.0")
        self.skeleton_name, self.coordinates = skeleton, coordinates
        self._want_version = None if version is None else check_version(version)
        self.timeout, self.keepalive, self.silence, self.name = timeout, keepalive, silence, name
        self.info: ServerInfo | None = None
        self.version: Version | None = None
        self.multicast = False
        self.frame_rate: float | None = None
        self.models: ModelDefinitions | None = None
        self.skeleton: PerformerSkeleton | None = None
        self._solver: PoseSolver | None = None
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._pose: PerformerPose | None = None
        self._new_pose = threading.Condition(self._lock)
        self._subs: list[Subscription] = []
        self._pending: collections.deque[tuple[str, Future[int | str | None]]] = collections.deque()
        self._velocity = VelocityEstimator()
        # Counters (the receive thread writes, `stats` reads a consistent copy under the lock).
        self._frames = self._drops = self._ooo = self._dups = 0
        self._errors = self._unknown = self._restarts = self._model_requests = 0
        self._rejected = self._non_finite = self._duet_frames = 0
        self._server_ip: str | None = None
        # Frames that came while the skeleton may be out of date (after a restart, before the
        # first definitions): posed once the definitions arrive, so none is lost or misread.
        self._held: collections.deque[tuple[FrameOfData, float]] = collections.deque(
            maxlen=HELD_FRAMES
        )
        self._hold_until: float | None = None
        self._reconnecting = False
        self._behind: list[tuple[FrameOfData, float]] = []
        self._last_error: str | None = None
        self._last_frame: int | None = None
        self._arrivals: collections.deque[tuple[float, float | None]] = collections.deque()
        self._last_packet = 0.0
        self._last_frame_time: float | None = None
        self._silent = False
        self._want_models = True
        self._next_models = 0.0
        self._first_models = threading.Event()
        self._offset: float | None = None
        self._echoes: collections.deque[tuple[float, float]] = collections.deque(maxlen=8)

    # -- connecting ---------------------------------------------------------------------------

    def connect(self) -> NatNetClient:
        """Handshake (CONNECT, server info, frame rate, model definitions) and start receiving.
        Raises `NatNetTimeout` naming host and ports when no server answers."""
        if self._thread is not None:
            return self
        try:
            # Replies and frames are accepted from this address only (see `_accepted`).
            self._server_ip = socket.gethostbyname(self.server)
            self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            # Unicast frames arrive here: room for a second of them if the thread is starved.
            self._cmd.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._cmd.bind((self.interface if self.interface != "0.0.0.0" else "", 0))
            self._cmd.setblocking(False)
            info = self._handshake()
        except NatNetTimeout:
            self._close_sockets()
            raise
        except OSError as e:
            self._close_sockets()
            raise OSError(
                f"NatNet client for {self.server}:{self.command_port}: {e.strerror or e}"
            ) from e
        except BaseException:
            self._close_sockets()
            raise
        self.info = info
        self.version = info.natnet_version
        self.multicast = info.multicast if self._want_multicast is None else self._want_multicast
        if self.multicast:
            try:
                self._data = self._join(
                    self._want_group or info.multicast_group, self._want_data_port or info.data_port
                )
            except OSError as e:
                self._close_sockets()
                raise OSError(
                    f"cannot join multicast group {self._want_group or info.multicast_group} "
                    f"port {self._want_data_port or info.data_port} on {self.interface}: {e}"
                ) from e
        self._last_packet = time.monotonic()
        self._hold_until = self._last_packet + self.timeout
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="natnet-client", daemon=True)
        self._thread.start()
        if self._want_version is not None and self._want_version != self.version:
            self._switch_bitstream(self._want_version)
        rate = self.request("FrameRate", timeout=1.0)
        if isinstance(rate, int):
            r = response_float(rate)
            self.frame_rate = r if math.isfinite(r) and r > 0 else None
        # Frames are posed only once the skeleton is described: connected means ready for the
        # first frame (a server that never answers is asked again in the background).
        self._first_models.wait(self.timeout)
        return self

    @property
    def stream(self) -> tuple[str, int] | None:
        """The multicast group and data port the frames come on once connected (None by
        unicast, or before `connect`)."""
        if not self.multicast or self.info is None:
            return None
        return (
            self._want_group or self.info.multicast_group,
            self._want_data_port or self.info.data_port,
        )

    def _handshake(self) -> ServerInfo:
        assert self._cmd is not None
        hello = encode_connect(self.name, requested=self._want_version)
        dest = (self.server, self.command_port)
        deadline = time.monotonic() + self.timeout
        resend = 0.0
        buf = bytearray(RECV_BUFFER)
        while True:
            now = time.monotonic()
            if now >= deadline:
                data = "as announced" if self._want_data_port is None else self._want_data_port
                how = {None: "", True: ", multicast", False: ", unicast"}[self._want_multicast]
                raise NatNetTimeout(
                    f"no NatNet server answered at {self.server}:{self.command_port} "
                    f"(command port; data port {data}{how}) within {self.timeout:g} s: "
                    "is Motive streaming there, and are the host and ports right?"
                )
            if now >= resend:
                try:
                    self._cmd.sendto(hello, dest)
                except OSError as e:
                    if e.errno not in (111,):  # ECONNREFUSED from an earlier send: retry
                        raise
                resend = now + 0.25
            ready, _, _ = select.select([self._cmd], [], [], min(0.05, deadline - now))
            if not ready:
                continue
            try:
                n, addr = self._cmd.recvfrom_into(buf)
            except (BlockingIOError, ConnectionRefusedError):
                continue
            if addr != (self._server_ip, self.command_port):
                self._rejected += 1
                continue
            try:
                msg, payload = split_header(memoryview(buf)[:n])
                if msg == Message.SERVERINFO:
                    info = decode_server_info(payload)
                    if info.application == OUTPUT_APPLICATION:
                        raise OSError(
                            f"the NatNet server at {self.server}:{self.command_port} is a Duet "
                            "output (a virtual dancer), not Motive: point the input at Motive"
                        )
                    if not SUPPORTED[0] <= info.natnet_version <= SUPPORTED[1]:
                        raise OSError(
                            f"server {info.application} {info.version} streams NatNet "
                            f"{info.natnet_version}; this client reads "
                            f"{SUPPORTED[0]} to {SUPPORTED[1]}"
                        )
                    return info
            except DecodeError:
                continue

    def _join(self, group: str, port: int) -> socket.socket:
        # Bound and joined as each OS needs it, on the interface named (`pyengine.system`).
        return multicast_receiver(group, port, self.interface)

    def _switch_bitstream(self, v: Version) -> None:
        assert self.version is not None
        if self.multicast or self.version < Version(4, 0):
            warnings.warn(
                f"NatNet {v} was asked for, but the server streams {self.version} "
                f"{'by multicast' if self.multicast else ''}: bitstream changes need a NatNet 4 "
                "server in unicast; keeping its version",
                stacklevel=3,
            )
            return
        reply = self.request(f"Bitstream,{v.major}.{v.minor}", timeout=1.0)
        if reply == 0:
            self.version = v
            self._want_models = True

    def request(self, command: str, timeout: float = 1.0) -> int | str | None:
        """Send a NAT_REQUEST and wait for its NAT_RESPONSE (None: unrecognised or no answer
        in time)."""
        fut: Future[int | str | None] = Future()
        with self._lock:
            self._pending.append((command, fut))
        self._send(encode_request(command))
        try:
            return fut.result(timeout)
        except TimeoutError:
            with self._lock:
                if (command, fut) in self._pending:
                    self._pending.remove((command, fut))
            return None

    def _send(self, data: bytes) -> None:
        if self._cmd is None:
            return
        # A server that is away: the silence handling reconnects.
        with contextlib.suppress(OSError):
            self._cmd.sendto(data, (self.server, self.command_port))

    def close(self) -> None:
        """Stop receiving and close the sockets (the last pose stays readable)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        for s in (self._cmd, self._data):
            if s is not None:
                s.close()
        self._cmd = self._data = None

    def __enter__(self) -> NatNetClient:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading --------------------------------------------------------------------------

    def pose(self) -> PerformerPose | None:
        """The newest performer pose (None before the first skeleton frame)."""
        with self._lock:
            return self._pose

    def wait_for_pose(self, timeout: float = 3.0, after: int | None = None) -> PerformerPose:
        """The next pose (newer than frame ``after`` when given); `NatNetTimeout` if none."""
        deadline = time.monotonic() + timeout
        with self._new_pose:
            while True:
                p = self._pose
                if p is not None and (after is None or p.frame_number != after):
                    return p
                left = deadline - time.monotonic()
                if left <= 0:
                    what = "a skeleton frame" if self.skeleton else "a skeleton description"
                    raise NatNetTimeout(
                        f"no pose from {self.server}:{self.command_port} within {timeout:g} s "
                        f"(waiting for {what}; {self._frames} frames so far)"
                    )
                self._new_pose.wait(left)

    def subscribe(self, callback: Callable[[PerformerPose], object]) -> Subscription:
        """Call ``callback(pose)`` on the receive thread for every new pose. Keep it short; one
        that raises is dropped with a warning."""
        sub = Subscription(self, callback)
        with self._lock:
            self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def stats(self) -> NatNetStats:
        now = time.monotonic()
        with self._lock:
            recent = [a for a in self._arrivals if now - a[0] <= 1.0]
            lat = [x for _, x in recent if x is not None]
            return NatNetStats(
                connected=self._thread is not None and not self._silent,
                server=f"{self.info.application} {self.info.version}" if self.info else "",
                natnet_version=str(self.version) if self.version else "",
                multicast=self.multicast,
                frames=self._frames,
                fps=float(len(recent)),
                drops=self._drops,
                out_of_order=self._ooo,
                duplicates=self._dups,
                decode_errors=self._errors,
                unknown_messages=self._unknown,
                restarts=self._restarts,
                model_requests=self._model_requests,
                rejected=self._rejected,
                duet_frames=self._duet_frames,
                non_finite=self._non_finite,
                latency_ms=1000.0 * sum(lat) / len(lat) if lat else None,
                latency_max_ms=1000.0 * max(lat) if lat else None,
                age=None if self._last_frame_time is None else now - self._last_frame_time,
                last_error=self._last_error,
            )

    # -- the receive thread ---------------------------------------------------------------

    def _run(self) -> None:
        buf = bytearray(RECV_BUFFER + 1)
        view = memoryview(buf)
        next_keepalive = next_echo = next_connect = 0.0
        while not self._stop.is_set():
            socks = [s for s in (self._cmd, self._data) if s is not None]
            if not socks:
                return
            try:
                ready, _, _ = select.select(socks, [], [], 0.02)
            except (OSError, ValueError):
                return  # closed under us
            for s in ready:
                while True:
                    try:
                        n, addr = s.recvfrom_into(buf)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # e.g. ECONNREFUSED after a send to a server that went away
                    self._handle(view[:n], time.monotonic(), addr)
            now = time.monotonic()
            if self._hold_until is not None and now >= self._hold_until:
                self._release()
            if not self.multicast and now >= next_keepalive:
                self._send(packet(Message.KEEPALIVE))
                next_keepalive = now + self.keepalive
            if now >= next_echo:
                self._send(packet(Message.ECHOREQUEST, struct.pack("<Q", time.monotonic_ns())))
                next_echo = now + 1.0
            quiet = now - self._last_packet
            if quiet > self.silence and not self._silent:
                with self._lock:
                    self._silent = True
            if quiet > min(self.silence, RECONNECT_AFTER) and now >= next_connect:
                # The server may have restarted and forgotten us: say hello again.
                self._send(encode_connect(self.name, requested=self._want_version))
                self._reconnecting = True
                next_connect = now + 0.25
            if self._want_models and now >= self._next_models:
                self._send(packet(Message.REQUEST_MODELDEF))
                with self._lock:
                    self._model_requests += 1
                self._next_models = now + 0.5

    def _accepted(self, msg: int, addr: tuple[str, int]) -> bool:
        # Anyone on the network can send UDP here: only the server we connected to may
        # answer (from its command port) or stream (from any port of its address: Motive's
        # data socket, whose port a restart changes); `_handle` has checked the address.
        # NatNet has no authentication, and a sender on the mocap network can forge its
        # source address: this keeps out strays and other hosts, not a determined attacker
        # (see the README's security section).
        return msg == Message.FRAMEOFDATA or addr[1] == self.command_port

    def _restarted(self, now: float) -> None:
        """The server came back or counts frames from the start again: follow it afresh."""
        with self._lock:
            self._restarts += 1
            self._last_frame = None
        self._velocity.reset()
        # A restarted server has forgotten us: say hello before asking for its definitions
        # (it answers only clients that connected). Its answer is not another restart.
        self._send(encode_connect(self.name, requested=self._want_version))
        self._refresh(now)

    def _refresh(self, now: float) -> None:
        """Ask for the model definitions and hold frames until they come (the skeleton may
        have changed: a frame posed on the old one would be misread)."""
        self._want_models = True
        self._next_models = 0.0
        if self._hold_until is None:
            self._hold_until = now + HOLD_LIMIT

    def _reject(self, addr: tuple[str, int]) -> None:
        with self._lock:
            self._rejected += 1
            self._last_error = f"rejected a packet from {addr[0]}:{addr[1]}"

    def _handle(self, pkt: memoryview, now: float, addr: tuple[str, int]) -> None:
        if addr[0] != self._server_ip:
            self._reject(addr)  # before parsing: another host's bytes are not looked at
            return
        try:
            if len(pkt) > RECV_BUFFER:
                raise DecodeError(f"oversized packet of {len(pkt)}+ bytes")
            msg, payload = split_header(pkt)
            if not self._accepted(msg, addr):
                self._reject(addr)
                return
            self._last_packet = now
            if self._silent:
                with self._lock:
                    self._silent = False
                self._restarted(now)
            if msg == Message.FRAMEOFDATA:
                assert self.version is not None
                frame = decode_frame(payload, self.version)
                if any(name == OUTPUT_MARK for name, _ in frame.marker_sets):
                    # A Duet output on the same group and port (this engine's own, or
                    # another's): never a performer, whatever its address.
                    with self._lock:
                        self._duet_frames += 1
                        self._last_error = "dropped frames of a Duet NatNet output"
                    return
                self._on_frame(frame, now)
            elif msg == Message.MODELDEF:
                assert self.version is not None
                self._on_models(decode_model_definitions(payload, self.version))
            elif msg in (Message.RESPONSE, Message.UNRECOGNIZED_REQUEST):
                value = decode_response(payload) if msg == Message.RESPONSE else None
                with self._lock:
                    pending = self._pending.popleft() if self._pending else None
                if pending is not None:
                    pending[1].set_result(value)
            elif msg == Message.ECHORESPONSE:
                self._on_echo(payload, now)
            elif msg == Message.SERVERINFO:
                info = decode_server_info(payload)
                if not SUPPORTED[0] <= info.natnet_version <= SUPPORTED[1]:
                    raise DecodeError(
                        f"server info announces NatNet {info.natnet_version}; this client "
                        f"reads {SUPPORTED[0]} to {SUPPORTED[1]}"
                    )
                if self.info is not None and info.natnet_version != self.info.natnet_version:
                    self.version = info.natnet_version
                self.info = info
                if self._reconnecting:
                    # The answer to a hello after a quiet spell: the server may have restarted
                    # (its frame count too, and its skeleton).
                    self._reconnecting = False
                    self._restarted(now)
            elif msg == Message.DISCONNECTBYTIMEOUT:
                self._send(encode_connect(self.name, requested=self._want_version))
                self._reconnecting = True
            elif msg == Message.MESSAGESTRING:
                pass
            else:
                with self._lock:
                    self._unknown += 1
        except DecodeError as e:
            with self._lock:
                self._errors += 1
                self._last_error = str(e)
        except Exception as e:
            with self._lock:
                self._errors += 1
                self._last_error = f"{type(e).__name__}: {e}"

    def _on_models(self, defs: ModelDefinitions) -> None:
        desc = defs.skeleton(self.skeleton_name)
        # Checked before anything is installed: a bad description changes nothing.
        sk = None if desc is None else PerformerSkeleton.from_description(desc)
        self.models = defs
        self._first_models.set()
        self._want_models = False
        if sk is None:
            with self._lock:
                names = ", ".join(s.name for s in defs.skeletons) or "none"
                self._last_error = (
                    f"no skeleton {self.skeleton_name!r} in the model definitions ({names})"
                    if self.skeleton_name
                    else "the model definitions have no skeleton"
                )
        elif sk != self.skeleton:
            self.skeleton, self._solver = sk, PoseSolver(sk, self.coordinates)
            self._velocity.reset()
        self._release()

    def _release(self) -> None:
        """Pose the frames held while the skeleton was being described, oldest first."""
        self._hold_until = None
        while self._held:
            f, received = self._held.popleft()
            self._pose_frame(f, received, None)

    def _on_echo(self, payload: memoryview, now: float) -> None:
        if len(payload) < 16 or self.info is None or not self.info.clock_frequency:
            return
        sent_ns, server_ticks = struct.unpack_from("<QQ", payload, 0)
        recv_ns = time.monotonic_ns()
        rtt = (recv_ns - sent_ns) / 1e9
        if not 0 <= rtt < 1.0:
            return
        offset = (sent_ns + recv_ns) / 2e9 - server_ticks / self.info.clock_frequency
        self._echoes.append((rtt, offset))
        # The exchange with the shortest round trip bounds the offset best.
        self._offset = min(self._echoes)[1]

    def _on_frame(self, f: FrameOfData, now: float) -> None:
        n = f.frame_number
        last = self._last_frame
        if last is not None and (n - last > RESTART_GAP or last - n > REORDER_WINDOW):
            self._restarted(now)
            last = None
        if last is not None and n < last:
            behind = self._behind
            if behind and n == behind[-1][0].frame_number + 1:
                # Two frames in a row behind the count: not a late packet, a server counting
                # from the start again (after a short run). Follow it from its first frame.
                self._behind = []
                with self._lock:
                    self._ooo -= len(behind)
                self._restarted(now)
                for late, at in [*behind, (f, now)]:
                    self._on_frame(late, at)
                return
            self._behind = [(_kept(f), now)]
            with self._lock:
                self._ooo += 1
            return
        self._behind = []
        with self._lock:
            if last is not None:
                if n == last:
                    self._dups += 1
                    return
                if n > last + 1:
                    self._drops += n - last - 1
            self._last_frame = n
            self._frames += 1
            latency = transit = None
            freq = self.info.clock_frequency if self.info else 0
            if freq and f.stamp_transmit:
                latency = (f.stamp_transmit - f.stamp_camera_mid_exposure) / freq
                if self._offset is not None:
                    arrival = now - self._offset
                    latency = arrival - f.stamp_camera_mid_exposure / freq
                    transit = arrival - f.stamp_transmit / freq
            self._arrivals.append((now, latency))
            while self._arrivals and now - self._arrivals[0][0] > 1.0:
                self._arrivals.popleft()
            self._last_frame_time = now
        if f.models_changed:
            self._want_models = True
        if self._hold_until is not None:
            self._held.append((_kept(f), now))
            return
        self._pose_frame(f, now, transit)

    def _pose_frame(self, f: FrameOfData, now: float, transit: float | None) -> None:
        solver = self._solver
        if solver is None:
            if f.skeletons:
                self._want_models = True
            return
        bones = next((s.bones for s in f.skeletons if s.id == solver.skeleton.id), None)
        if bones is None:
            if f.skeletons:
                self._want_models = True  # a skeleton we have no description for
            return
        pose = make_pose(
            solver,
            bones,
            f.frame_number,
            f.timestamp,
            now,
            self._velocity,
            transit,
            (f.timecode, f.timecode_subframe),
        )
        if pose is None:
            with self._lock:
                self._non_finite += 1
                self._last_error = f"frame {f.frame_number}: non-finite bone data, skipped"
            return
        with self._new_pose:
            self._pose = pose
            self._new_pose.notify_all()
            subs = list(self._subs)
        for sub in subs:
            try:
                sub.callback(pose)
            except Exception as e:
                self._unsubscribe(sub)
                warnings.warn(
                    f"NatNet subscriber {sub.callback!r} raised {type(e).__name__}: {e}; "
                    "it no longer receives poses",
                    RuntimeWarning,
                    stacklevel=1,
                )


def _kept(f: FrameOfData) -> FrameOfData:
    """``f`` with its own copy of the skeleton bones (decoded frames view the receive
    buffer, which the next packet overwrites)."""
    return f._replace(skeletons=tuple(SkeletonData(s.id, s.bones.copy()) for s in f.skeletons))


def skipped_note(frame_number: int, error: Exception) -> str:
    """The note of a performer frame the engine refused (a replay gives the same)."""
    return f"performer frame {frame_number} skipped: {error}"


class FollowObserver(Protocol):
    """Told each input `follow` gives the engine, just before it does (a show log)."""

    def body(self, skeleton: PerformerSkeleton, rest: npt.NDArray[np.float32]) -> None: ...

    def frame(
        self, pose: PerformerPose, position: tuple[float, float], velocity: tuple[float, float]
    ) -> None: ...


def follow(
    engine: Engine | Ensemble, client: NatNetClient, observer: FollowObserver | None = None
) -> EngineSubscription:
    """Make ``client``'s performer the ``engine``'s: after each engine tick a newer pose, if
    one came, becomes the performer (position, velocity from the stream's timestamps, whole
    pose). No new frame means no update, so the engine's stale-performer rule sees a stream
    that stopped. While the engine is paused its poses still come (so a gesture can resume
    it). A frame the engine refuses is skipped with a note, never unsubscribing.
    ``observer`` is told each input first. Returns the engine subscription (unsubscribe to
    stop following)."""
    last: list[int | None] = [None]
    body: list[object] = [None]

    def feed(_: object) -> None:
        pose = client.pose()
        if pose is None or pose.frame_number == last[0]:
            return
        last[0] = pose.frame_number
        sk = client.skeleton
        if sk is not None and sk is not body[0] and sk.names == pose.names:
            # A new skeleton (the first, or after a Motive restart): its qualities' body.
            body[0] = sk
            rest = sk.rest_positions()
            if observer is not None:
                observer.body(sk, rest)
            engine.set_performer_body(sk.names, rest)
        position = (pose.root[0], pose.root[2])
        if observer is not None:
            observer.frame(pose, position, pose.velocity)
        try:
            engine.set_performer(position=position, velocity=pose.velocity, pose=pose.positions)
        except ValueError as e:
            # The client refuses non-finite frames; whatever else the engine refuses skips
            # this frame only: following must outlive any one frame.
            engine.warn(skipped_note(pose.frame_number, e))

    return engine.subscribe(feed).link(engine.while_paused(lambda: feed(None)))
