"""A NatNet-compatible server that replays a BVH take as a Motive skeleton stream.

One skeleton named after the take, one bone per BVH joint in file order (bone id = index + 1,
parent id = the parent's bone id, 0 for the root), positions in meters and rotations as each
joint's local rotation (qx, qy, qz, qw) in local skeleton coordinates: a client that runs FK
on the bones reproduces the take's global joint positions.

One thread serves both the command port (CONNECT, model definitions, echo, keep-alive, the
common NAT_REQUEST commands) and the stream, paced by an absolute clock (frame n leaves at
``t0 + n / rate``) so it does not drift. Multicast sends each frame once to the group;
unicast sends it to every client at the address its CONNECT came from.

Like Motive, the protocol has no authentication, so the server binds loopback by default.
Only a client that completed the handshake (CONNECT) is streamed to or answered (a forged
source address gets the small server info at most), at most `MAX_CLIENTS` at once, and a
client silent for ``client_timeout`` seconds is dropped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pyengine._core import Motion, load_bvh, unit_to_meters
from pyengine.natnet.protocol import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    OUTPUT_APPLICATION,
    OUTPUT_MARK,
    RIGID_BODY,
    DecodeError,
    FrameOfData,
    MarkerSetDescription,
    Message,
    ModelDefinitions,
    RigidBodyDescription,
    ServerInfo,
    SkeletonData,
    SkeletonDescription,
    Version,
    check_version,
    encode_frame,
    encode_model_definitions,
    encode_response,
    encode_server_info,
    packet,
    requested_version,
    split_header,
)
from pyengine.net import LOOPBACK
from pyengine.system import send_multicast_from

if TYPE_CHECKING:
    from collections.abc import Sequence

_OUTPUT_MARKS = ((OUTPUT_MARK, np.zeros((0, 3), dtype=np.float32)),)
"""The marker set of every frame a live server (Duet's output) sends."""

DEFAULT_VERSION = Version(4, 1)
CLOCK_FREQUENCY = 1_000_000_000
"""Server ticks per second: nanoseconds since the server started."""
MAX_LATE = 0.25
"""Seconds behind schedule after which the clock restarts instead of bursting to catch up."""
MAX_CLIENTS = 32
"""Unicast clients streamed to at once: a flood of forged CONNECTs cannot multiply the
stream beyond it."""


def _bone_records(frames: int, joints: int, skeletons: int = 1) -> np.ndarray:
    """Bone records (frames, skeletons, joints) of skeletons 1 to ``skeletons`` (ids
    ``skeleton << 16 | bone``, valid)."""
    bones = np.zeros((frames, skeletons, joints), RIGID_BODY)
    ids = np.arange(1, skeletons + 1)[:, None] << 16
    bones["id"] = ids | np.arange(1, joints + 1)[None, :]
    bones["params"] = 1
    return bones


@dataclass
class _Client:
    version: Version
    last_seen: float


class ReplayServer:
    """Stream ``take`` (a BVH path or a `Motion`) as NatNet.

    ``rate`` resamples the take to another frame rate (its speed stays real time);
    ``unit`` is the take's length unit (``m``, ``cm``, ``mm``, ``in``; detected when None).
    Ports of 0 pick free ones (see `command_port`, `data_port` after `start`).
    """

    def __init__(
        self,
        take: str | Path | Motion,
        *,
        rate: float | None = None,
        loop: bool = False,
        version: Version = DEFAULT_VERSION,
        multicast: bool = True,
        group: str = DEFAULT_MULTICAST_GROUP,
        bind: str = LOOPBACK,
        command_port: int = DEFAULT_COMMAND_PORT,
        data_port: int = DEFAULT_DATA_PORT,
        unit: str | None = None,
        name: str | None = None,
        client_timeout: float = 5.0,
        ttl: int = 1,
    ) -> None:
        motion = take if isinstance(take, Motion) else load_bvh(take)
        if name is None:
            source = take if isinstance(take, (str, Path)) else motion.source
            name = Path(source).stem or "take"
        if motion.num_frames == 0:
            raise ValueError(f"{motion.source}: the take has no frames to stream")
        unit_name, factor = unit_to_meters(unit or motion.detect_units() or "m")
        if factor != 1.0:
            motion = motion.scaled(factor)
        if rate is not None:
            if not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"--rate must be a positive number of frames per second: {rate}")
            if abs(rate - motion.fps) > 1e-9 * rate:
                motion = motion.resampled(1.0 / rate)
        self.motion, self.unit = motion, unit_name
        self._setup(
            name,
            motion.joint_names,
            [int(p) for p in motion.parents],
            np.asarray(motion.offsets, dtype=np.float64),
            1.0 / motion.frame_time,
            loop=loop,
            version=version,
            multicast=multicast,
            group=group,
            bind=bind,
            ports=(command_port, data_port),
            client_timeout=client_timeout,
            ttl=ttl,
        )
        # Every frame's bone records, built once: streaming is then a slice and a copy.
        self._bones = _bone_records(motion.num_frames, motion.num_joints)
        self._bones["pos"][:, 0] = motion.local_translations().astype(np.float32)
        self._bones["rot"][:, 0] = motion.local_rotations()

    def _setup(
        self,
        name: str | Sequence[str],
        joint_names: list[str],
        parents: list[int],
        offsets: np.ndarray,
        rate: float,
        *,
        loop: bool,
        version: Version,
        multicast: bool,
        group: str,
        bind: str,
        ports: tuple[int, int],
        client_timeout: float,
        ttl: int,
    ) -> None:
        """What a server of its skeletons (one per name, all of one layout) holds,
        whatever feeds its frames."""
        names = [name] if isinstance(name, str) else list(name)
        self.name = names[0]
        self.names = names
        self.rate = rate
        self.loop, self.version = loop, check_version(version)
        self.multicast, self.group, self.bind, self.ttl = multicast, group, bind, ttl
        self._want_ports = ports
        self.command_port, self.data_port = ports
        self.client_timeout = client_timeout
        bones = tuple(
            RigidBodyDescription(
                name=jn,
                id=j + 1,
                parent_id=parents[j] + 1,
                offset=(float(offsets[j, 0]), float(offsets[j, 1]), float(offsets[j, 2])),
            )
            for j, jn in enumerate(joint_names)
        )
        self.models = ModelDefinitions(
            skeletons=tuple(SkeletonDescription(n, i + 1, bones) for i, n in enumerate(names))
        )
        self._live = False
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.finished = threading.Event()
        """Set when a take that does not loop has been streamed to the end."""
        self._clients: dict[tuple[str, int], _Client] = {}
        self._lock = threading.Lock()
        self.frames_sent = 0
        self.take_name: str | None = None
        """The take Motive was asked to record under (``SetRecordTakeName``)."""
        now = time.localtime()
        self._day_start = now.tm_hour * 3600.0 + now.tm_min * 60.0 + now.tm_sec
        self.recording = False
        """``StartRecording`` came, and no ``StopRecording`` after it."""
        self.refused = 0
        """Commands ignored: from an address that never connected, or over `MAX_CLIENTS`."""
        self.send_errors = 0
        self._playing = True
        self._cursor = 0
        self._started = time.perf_counter_ns()

    # -- lifetime -------------------------------------------------------------------------

    def start(self) -> ReplayServer:
        """Bind the ports and start streaming. `OSError` naming the port when it is taken."""
        if self._thread is not None:
            return self
        cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            cmd.bind((self.bind, self._want_ports[0]))
        except OSError as e:
            cmd.close()
            raise OSError(
                f"cannot bind the NatNet command port {self.bind}:{self._want_ports[0]}: "
                f"{e.strerror} (is another server running there?)"
            ) from e
        cmd.setblocking(False)
        self._cmd = cmd
        self.command_port = cmd.getsockname()[1]
        if self.multicast:
            data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, self.ttl)
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            send_multicast_from(data, self.bind)  # the card it serves on
            data.bind((self.bind, 0))
            self._data = data
            if self._want_ports[1] == 0:
                probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                probe.bind(("", 0))
                self.data_port = probe.getsockname()[1]
                probe.close()
        self._stop.clear()
        self.finished.clear()
        self._started = time.perf_counter_ns()
        self._thread = threading.Thread(target=self._run, name="natnet-serve", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for s in (self._cmd, self._data):
            if s is not None:
                s.close()
        self._cmd = self._data = None

    def __enter__(self) -> ReplayServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def clients(self) -> list[tuple[str, int]]:
        with self._lock:
            return list(self._clients)

    def ticks(self) -> int:
        return time.perf_counter_ns() - self._started

    def server_info(self, version: Version | None = None) -> ServerInfo:
        from pyengine._core import __version__

        parts = [int(p) for p in __version__.split(".")[:4] if p.isdigit()]
        app = Version(*([*parts, 0, 0, 0, 0])[:4])
        return ServerInfo(
            OUTPUT_APPLICATION if self._live else "Duet replay",
            app,
            version or self.version,
            CLOCK_FREQUENCY,
            self.data_port,
            self.multicast,
            self.group,
        )

    # -- the server thread ----------------------------------------------------------------

    def _run(self) -> None:
        assert self._cmd is not None
        buf = bytearray(1 << 16)
        period = 1e9 / self.rate
        t0 = time.perf_counter_ns()
        n = 0  # frames since t0
        while not self._stop.is_set():
            if self._live:
                # Frames leave as they are published; this thread only answers commands.
                try:
                    ready, _, _ = select.select([self._cmd], [], [], 0.05)
                except (OSError, ValueError):
                    return
                if ready:
                    self._drain(buf)
                continue
            due = t0 + round(n * period)
            wait = (due - time.perf_counter_ns()) / 1e9 if self._playing else 0.05
            try:
                ready, _, _ = select.select([self._cmd], [], [], max(0.0, min(wait, 0.05)))
            except (OSError, ValueError):
                return
            if ready:
                self._drain(buf)
            if not self._playing:
                t0, n = time.perf_counter_ns(), 0
                continue
            now = time.perf_counter_ns()
            if now < due:
                continue
            if (now - due) / 1e9 > MAX_LATE:
                # Stalled (a suspended laptop, a debugger): restart the clock, no burst.
                t0, n = now, 0
                due = now
            self._send_frame(due)
            n += 1
            if self.finished.is_set():
                self._playing = False

    def _drain(self, buf: bytearray) -> None:
        assert self._cmd is not None
        while True:
            try:
                k, addr = self._cmd.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            # Garbage on the command port is ignored, as Motive does.
            with contextlib.suppress(DecodeError):
                self._on_command(memoryview(buf)[:k], addr)

    def _reply(self, data: bytes, addr: tuple[str, int]) -> None:
        assert self._cmd is not None
        try:
            self._cmd.sendto(data, addr)
        except OSError:
            self.send_errors += 1

    def _touch(
        self, addr: tuple[str, int], version: Version | None = None, connect: bool = False
    ) -> _Client | None:
        """The client at ``addr``, seen now; a CONNECT makes one (None: not connected)."""
        now = time.monotonic()
        with self._lock:
            c = self._clients.get(addr)
            if c is None:
                if not connect or len(self._clients) >= MAX_CLIENTS:
                    self.refused += 1
                    return None
                c = self._clients[addr] = _Client(version or self.version, now)
            c.last_seen = now
            if version is not None:
                c.version = version
            return c

    def _on_command(self, pkt: memoryview, addr: tuple[str, int]) -> None:
        msg, payload = split_header(pkt)
        if msg == Message.CONNECT:
            want = requested_version(payload)
            v = None
            if want is not None and self.version >= Version(4, 0) and not self.multicast:
                try:
                    v = check_version(want)
                except ValueError:
                    v = None
            c = self._touch(addr, v, connect=True)
            # The info's NatNet version is the bitstream this client will get.
            self._reply(encode_server_info(self.server_info(c.version if c else None)), addr)
            return
        if msg == Message.DISCOVERY:
            self._reply(encode_server_info(self.server_info()), addr)
            return
        if msg == Message.DISCONNECT:
            with self._lock:
                self._clients.pop(addr, None)
            return
        c = self._touch(addr)
        if c is None:
            return  # not connected: no stream, no answers
        if msg == Message.KEEPALIVE:
            pass
        elif msg == Message.REQUEST_MODELDEF:
            self._reply(encode_model_definitions(self.models, c.version), addr)
        elif msg == Message.ECHOREQUEST:
            stamp = bytes(payload[:8]).ljust(8, b"\0")
            self._reply(packet(Message.ECHORESPONSE, stamp + struct.pack("<Q", self.ticks())), addr)
        elif msg == Message.REQUEST_FRAMEOFDATA:
            self._reply(self._frame_packet(self._cursor, self.ticks(), c.version), addr)
        elif msg == Message.REQUEST:
            text = bytes(payload).split(b"\0", 1)[0].decode("utf-8", errors="replace").strip()
            self._reply(self._answer(text, c), addr)
        else:
            self._reply(packet(Message.UNRECOGNIZED_REQUEST), addr)

    def _answer(self, text: str, client: _Client) -> bytes:
        head, _, arg = text.partition(",")
        key = head.strip().lower()
        if key == "framerate":
            return encode_response(float(self.rate))
        if key == "analogsamplespermocapframe":
            return encode_response(0)
        if key == "unitstomillimeters":
            return encode_response(1000.0)
        if key == "setproperty":
            return encode_response(0)
        if key == "bitstream":
            try:
                v = check_version(Version.parse(arg))
            except ValueError:
                return encode_response(-1)
            if self.multicast or self.version < Version(4, 0):
                return encode_response(-1)  # as Motive: bitstream changes in unicast, NatNet 4
            client.version = v
            return encode_response(0)
        if key == "timelineplay":
            if self.finished.is_set():
                self.finished.clear()
                self._cursor = 0
            self._playing = True
            return encode_response(0)
        if key == "timelinestop":
            self._playing = False
            return encode_response(0)
        if key == "setrecordtakename":
            self.take_name = arg.strip() or None
            return encode_response(0)
        if key == "startrecording":
            self.recording = True
            return encode_response(0)
        if key == "stoprecording":
            self.recording = False
            return encode_response(0)
        if key == "setplaybackcurrentframe":
            try:
                self._cursor = max(0, min(int(arg), len(self._bones) - 1))
            except ValueError:
                return encode_response(-1)
            return encode_response(0)
        return packet(Message.UNRECOGNIZED_REQUEST)

    def _frame_packet(self, index: int, due_ticks: int, version: Version) -> bytes:
        frame = FrameOfData(
            frame_number=self.frames_sent,
            # A live server is Duet's output: its frames say so (`OUTPUT_MARK`).
            marker_sets=_OUTPUT_MARKS if self._live else (),
            skeletons=tuple(
                SkeletonData(k + 1, self._bones[index, k]) for k in range(self._bones.shape[1])
            ),
            timestamp=self.frames_sent / self.rate,
            # A house clock's SMPTE timecode, as Motive stamps it with a timecode source: here
            # the time of day the stream began, and its own time since, at 30 frames a second.
            timecode=_timecode(self._day_start + self.frames_sent / self.rate),
            stamp_camera_mid_exposure=due_ticks,
            stamp_data_received=due_ticks,
            stamp_transmit=self.ticks(),
        )
        return encode_frame(frame, version)

    def _send_frame(self, due_ns: int) -> None:
        due_ticks = due_ns - self._started
        frames = len(self._bones)
        now = time.monotonic()
        with self._lock:
            gone = [a for a, c in self._clients.items() if now - c.last_seen > self.client_timeout]
            for a in gone:
                del self._clients[a]
            targets = list(self._clients.items())
        if self.multicast:
            assert self._data is not None
            try:
                self._data.sendto(
                    self._frame_packet(self._cursor, due_ticks, self.version),
                    (self.group, self.data_port),
                )
            except OSError:
                self.send_errors += 1
        else:
            by_version: dict[Version, bytes] = {}
            for addr, c in targets:
                data = by_version.get(c.version)
                if data is None:
                    data = by_version[c.version] = self._frame_packet(
                        self._cursor, due_ticks, c.version
                    )
                self._reply(data, addr)
        self.frames_sent += 1
        if self._live:
            return  # the next frame is the next one published
        self._cursor += 1
        if self._cursor >= frames:
            if self.loop:
                self._cursor = 0
            else:
                self._cursor = frames - 1
                self.finished.set()


class LiveServer(ReplayServer):
    """Stream poses as they are made (the virtual dancers, `publish` once a tick) as Motive
    skeletons, one per name in ``name`` (skeleton ids 1, 2, ... in that order), all of one
    layout: bone ids, parents and the wire are the replay server's, so OptiTrack's plugins
    and any NatNet client receive them as if from Motive."""

    def __init__(
        self,
        joint_names: list[str],
        parents: list[int],
        offsets: np.ndarray,
        rate: float,
        *,
        name: str | Sequence[str] = "Duet",
        version: Version = DEFAULT_VERSION,
        multicast: bool = True,
        group: str = DEFAULT_MULTICAST_GROUP,
        bind: str = LOOPBACK,
        command_port: int = DEFAULT_COMMAND_PORT,
        data_port: int = DEFAULT_DATA_PORT,
        client_timeout: float = 5.0,
        ttl: int = 1,
    ) -> None:
        self._setup(
            name,
            list(joint_names),
            [int(p) for p in parents],
            np.asarray(offsets, dtype=np.float64),
            rate,
            loop=False,
            version=version,
            multicast=multicast,
            group=group,
            bind=bind,
            ports=(command_port, data_port),
            client_timeout=client_timeout,
            ttl=ttl,
        )
        self._live = True
        self.models = dataclasses.replace(
            self.models, marker_sets=(MarkerSetDescription(OUTPUT_MARK, ()),)
        )
        self._parents = [int(p) for p in parents]
        self._bones = _bone_records(1, len(joint_names), len(self.names))
        try:
            self._frame_packet(0, 0, self.version)
        except ValueError as e:
            # The protocol's limit: say so now, not with every frame of the show.
            raise ValueError(
                f"{len(self.names)} skeletons of {len(joint_names)} bones do not fit one NatNet "
                f"frame ({e}): serve fewer dancers"
            ) from None

    def publish(self, *poses: tuple[np.ndarray, np.ndarray]) -> None:
        """Send one frame to every client now: a pose per skeleton, in order (global
        positions (J, 3), rotations (J, 4) xyzw), as local bone transforms; the frame number
        counts the frames published."""
        from pyengine._core import global_to_local

        if len(poses) != len(self.names):
            raise ValueError(f"{len(poses)} poses for {len(self.names)} skeletons")
        local = [
            global_to_local(
                self._parents,
                np.asarray(positions, dtype=np.float64),
                np.asarray(rotations, dtype=np.float64),
            )
            for positions, rotations in poses
        ]
        with self._lock:
            for k, (rot, trans) in enumerate(local):
                self._bones["pos"][0, k] = trans
                self._bones["rot"][0, k] = rot
        self._send_frame(time.perf_counter_ns())


TIMECODE_RATE = 30
"""Frames a second of the replay server's timecode."""


def _timecode(seconds: float) -> int:
    from pyengine.natnet.protocol import pack_timecode

    whole = int(seconds)
    frames = int((seconds - whole) * TIMECODE_RATE)
    return pack_timecode(whole // 3600 % 24, whole // 60 % 60, whole % 60, frames)
