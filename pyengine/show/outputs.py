"""Stage outputs: the virtual dancer streamed to the tools that render and light it.

`OscOutput` sends every tick as OSC over UDP (with the well-kept ``python-osc``), one bundle a
tick, split into several when it would pass `MAX_DATAGRAM` bytes, in one of two schemes.

The ``vmc`` scheme is the VMC protocol (protocol.vmc.info), which avatar receivers in Unity
(EVMC4U), Unreal (VMC4UE), Blender (VMC4B) and Godot understand, default port `VMC_PORT`:
``/VMC/Ext/Root/Pos "root" p q`` (the dancer's place on the floor and its heading),
``/VMC/Ext/Bone/Pos NAME p q`` for every joint mapped to a humanoid bone (`humanoid_bones`:
its position and rotation relative to the mapped bone above it, the Hips relative to the
root), ``/VMC/Ext/OK 1`` and ``/VMC/Ext/T seconds``. VMC is Unity's frame, left-handed: a
position ``(x, y, z)`` is sent as ``(-x, y, z)`` and a rotation ``(qx, qy, qz, qw)`` as
``(qx, -qy, -qz, qw)``. Rotations are relative to the database skeleton's rest pose, which
is what a normalized humanoid (VRM) takes when that rest pose is a T-pose (as the embedded
skeleton's and CMU's are).

The ``duet`` scheme is
numbers only, for TouchDesigner's OSC In CHOP, Max and Isadora (meters, Y up, right-handed,
the stage floor XZ, quaternions xyzw, radians):

- ``/duet/<dancer>/root x y z heading``: the root's position and the yaw of its +Z axis;
- ``/duet/<dancer>/<joint> px py pz qx qy qz qw``: each joint's global position and rotation;
- ``/duet/<dancer>/tick tick time``: the engine's tick and seconds (an int and a float);

and, as they happen, cue events: ``/duet/<dancer>/beat beat measure`` (each new beat of a
measure-synchronous graph, the downbeat 0), ``/duet/<dancer>/mode NAME`` (a mode change),
``/duet/<dancer>/arrived`` (at the target) and ``/duet/<dancer>/gesture NAME confidence
number`` (a gesture the performer made). Joint names keep only the characters an OSC
address allows.

Sending never blocks the engine: the socket is non-blocking and a datagram the system will
not take now is counted as dropped, as is any error; `OscOutput.state` reports the rate,
the counts and the last error for the telemetry and the monitor.

The per-tick messages, whose addresses and type tags never change, are encoded from
templates made once, their numbers packed big-endian by numpy: python-osc's builders took
2.1 ms a tick for 20 joints, against 0.3 ms allowed (`benches/outputs.py`). The events use
python-osc's builder, and the tests decode everything with python-osc's own server.
"""

from __future__ import annotations

import collections
import math
import re
import socket
import struct
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY
from pythonosc.osc_message_builder import OscMessageBuilder

from pyengine._core import global_to_local, joint_side
from pyengine.records import OutputState
from pyengine.system import send_multicast_from

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from pythonosc.osc_message import OscMessage

    from pyengine.records import TickSnapshot

MAX_DATAGRAM = 9216
"""Bytes a datagram may hold: the common UDP limit (macOS's default)."""
SCHEMES = ("duet", "vmc")
"""The address schemes an OSC output can send."""
VMC_PORT = 39539
"""Where VMC receivers listen when not told otherwise."""

HUMANOID_BONES = (
    "Hips", "Spine", "Chest", "UpperChest", "Neck", "Head",
    *(
        f"{side}{part}"
        for side in ("Left", "Right")
        for part in (
            "Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "Toes",
        )
    ),
)  # fmt: skip
"""Unity's humanoid bones a VMC receiver moves (the hands' fingers are left out)."""

# Each humanoid bone's names in BVH skeletons (the embedded one, Mixamo-style, CMU's BVH and
# ASF names), without the side: the first joint that matches claims the bone.
_BONE_WORDS = {
    "Hips": ("hips", "hip", "pelvis"),
    "Spine": ("spine", "spine1", "abdomen", "lowerback"),
    "Chest": ("chest", "spine2", "upperback", "thorax"),
    "UpperChest": ("upperchest", "spine3"),
    "Neck": ("neck", "lowerneck", "neck1"),
    "Head": ("head",),
    "Shoulder": ("shoulder", "collar", "clavicle"),
    "UpperArm": ("arm", "upperarm", "shldr", "humerus"),
    "LowerArm": ("forearm", "lowerarm", "radius", "elbow"),
    "Hand": ("hand", "wrist"),
    "UpperLeg": ("upleg", "upperleg", "thigh", "femur"),
    "LowerLeg": ("leg", "lowerleg", "shin", "tibia", "knee"),
    "Foot": ("foot", "ankle"),
    "Toes": ("toebase", "toe", "toes"),
}


def _side(name: str) -> tuple[str, str]:
    """``("Left" | "Right" | "", the rest of the name in lower case)``, by the core's one
    side rule (the qualities' left/right twins read the same)."""
    sided = joint_side(name)
    if sided is None:
        return "", name.lower()
    left, rest = sided
    return ("Left" if left else "Right"), rest


def humanoid_bones(
    joint_names: Sequence[str], overrides: Mapping[str, str] | None = None
) -> dict[int, str]:
    """The humanoid bone each joint moves, by joint index: from the names (`_BONE_WORDS`),
    then ``overrides`` (joint name to humanoid bone, or to "" to leave a joint out)."""
    out: dict[int, str] = {}
    taken: set[str] = set()
    for i, name in enumerate(joint_names):
        side, rest = _side(name)
        for bone, words in _BONE_WORDS.items():
            sided = bone not in ("Hips", "Spine", "Chest", "UpperChest", "Neck", "Head")
            full = f"{side}{bone}" if sided else bone
            if rest in words and bool(side) == sided and full not in taken:
                out[i] = full
                taken.add(full)
                break
    for joint, bone in (overrides or {}).items():
        if joint not in joint_names:
            raise ValueError(f"VMC bone map: no joint {joint!r} in the skeleton")
        if bone and bone not in HUMANOID_BONES:
            raise ValueError(f"VMC bone map: {bone!r} is not a humanoid bone")
        i = list(joint_names).index(joint)
        out = {k: v for k, v in out.items() if v != bone}
        if bone:
            out[i] = bone
        else:
            out.pop(i, None)
    if "Hips" not in out.values():
        raise ValueError("VMC bone map: no joint is the Hips (name one in the bone map)")
    return dict(sorted(out.items()))


_BAD = re.compile(r"[^A-Za-z0-9_.\-]")


class Rate:
    """Events over the last second (a send rate, the engine's tick rate)."""

    def __init__(self) -> None:
        self._stamps: collections.deque[float] = collections.deque()

    def tick(self, now: float) -> None:
        self._stamps.append(now)
        self.value(now)

    def value(self, now: float) -> float:
        while self._stamps and now - self._stamps[0] > 1.0:
            self._stamps.popleft()
        return float(len(self._stamps))


class Output(Protocol):
    """What the show asks of a stage output: each tick sent, its counters, closing."""

    def send(self, snap: TickSnapshot) -> None: ...
    def state(self) -> OutputState: ...
    def close(self) -> None: ...


def osc_name(name: str) -> str:
    """``name`` as one part of an OSC address (characters outside ``A-Za-z0-9_.-`` as ``_``)."""
    return _BAD.sub("_", name) or "_"


def parse_target(text: str, default_port: int | None = None) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST`` with a default port) as ``(host, port)``, or ValueError;
    an IPv6 host is written in brackets with a port (``[::1]:9000``) or bare without
    (``::1``)."""
    t = text.strip()
    if t.startswith("["):
        host, close, rest = t[1:].partition("]")
        if not close or (rest and not rest.startswith(":")):
            raise ValueError(f"{text!r}: expected [IPv6]:PORT")
        port = rest[1:]
    elif t.count(":") > 1:
        host, port = t, ""  # a bare IPv6 address: no port in it
    else:
        host, sep, port = t.rpartition(":")
        if not sep:
            host, port = t, ""
    if not port and default_port is not None:
        port = str(default_port)
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: expected HOST:PORT") from None
    if not host or not 0 < number < 65536:
        raise ValueError(f"{text!r}: expected HOST:PORT with a port from 1 to 65535")
    return host, number


def _osc_string(text: str) -> bytes:
    """An OSC string: the bytes, a NUL, padded with NULs to a multiple of 4."""
    b = text.encode("ascii") + b"\0"
    return b + b"\0" * (-len(b) % 4)


def _float_template(address: str, count: int) -> bytes:
    """A bundle element's size and head for a message of ``count`` floats at ``address``."""
    head = _osc_string(address) + _osc_string("," + "f" * count)
    return struct.pack(">i", len(head) + 4 * count) + head


_BUNDLE_HEAD = _osc_string("#bundle") + struct.pack(">Q", IMMEDIATELY)


def _message(address: str, *args: float | int | str) -> OscMessage:
    m = OscMessageBuilder(address=address)
    for a in args:
        m.add_arg(a)
    return m.build()


class OscOutput:
    """Every tick as OSC to ``host:port`` (module docs): in the ``duet`` scheme every dancer
    of the tick (or only ``dancer``), each under its own name; in the ``vmc`` scheme one
    avatar, ``dancer`` (the first dancer by default)."""

    def __init__(
        self,
        host: str,
        port: int,
        joint_names: Sequence[str],
        dancer: str | None = None,
        scheme: str = "duet",
        parents: Sequence[int] | None = None,
        bones: Mapping[str, str] | None = None,
        share: OscOutput | None = None,
    ) -> None:
        if share is not None and (share.scheme, share.dancer, share._joint_names) != (
            scheme,
            dancer,
            list(joint_names),
        ):
            raise ValueError("an OSC output shares the encoding of one that sends the same")
        if scheme not in SCHEMES:
            raise ValueError(f"OSC scheme {scheme!r}: one of {', '.join(SCHEMES)}")
        self.host, self.port = host, int(port)
        self.scheme: str = scheme
        if scheme == "vmc":
            if parents is None:
                raise ValueError("a VMC output needs the skeleton's parents")
            self._vmc_setup(joint_names, parents, bones)
        self.dancer: str | None = dancer
        """The one dancer sent, or None for every dancer (the first, in VMC)."""
        self._joint_names: list[str] = list(joint_names)
        self._templates: dict[str, _DancerTemplates] = {}
        try:
            info = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)
        except OSError as e:
            raise ValueError(f"OSC output {host}:{port}: {e}") from None
        family, _, _, _, address = info[0]
        self._address: tuple[Any, ...] = tuple(address)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.bundles = 0
        """Ticks sent whole."""
        self.datagrams = 0
        self.dropped = 0
        """Datagrams the system would not take, or that failed."""
        self.last_error: str | None = None
        self.send_seconds = 0.0
        """Seconds spent building and sending, over all ticks."""
        self._rate = Rate()
        self._last: dict[str, TickSnapshot] = {}
        # Outputs that send the same to other places encode each tick once (``share``): a
        # hundred of them cost a hundred sends, not a hundred encodings.
        self._encoder: OscOutput = self if share is None else share._encoder
        self._encoded: tuple[tuple[int, int], list[bytes]] | None = None

    def _sent(self, snap: TickSnapshot) -> tuple[TickSnapshot, ...]:
        """The dancers of a tick this output sends."""
        if self.dancer is None:
            return snap.dancers if self.scheme == "duet" else (snap,)
        return tuple(d for d in snap.dancers if d.dancer == self.dancer)

    def _vmc_setup(
        self, names: Sequence[str], parents: Sequence[int], bones: Mapping[str, str] | None
    ) -> None:
        self.bones = humanoid_bones(names, bones)
        """The humanoid bone each joint moves, by joint index."""
        mapped = list(self.bones)
        # Each mapped joint's nearest mapped ancestor (index into [root, *mapped]).
        up = []
        for j in mapped:
            p = parents[j]
            while p >= 0 and p not in self.bones:
                p = parents[p]
            up.append(0 if p < 0 else 1 + mapped.index(p))
        self._mapped = np.array(mapped)
        self._up = [-1, *up]

        def element(bone: str) -> bytes:
            head = _osc_string("/VMC/Ext/Bone/Pos") + _osc_string(",sfffffff") + _osc_string(bone)
            return struct.pack(">i", len(head) + 28) + head

        root = _osc_string("/VMC/Ext/Root/Pos") + _osc_string(",sfffffff") + _osc_string("root")
        self._vmc_root = struct.pack(">i", len(root) + 28) + root
        self._vmc_bones = [element(self.bones[j]) for j in mapped]
        ok = _message("/VMC/Ext/OK", 1)
        self._vmc_ok = struct.pack(">i", ok.size) + ok.dgram
        t = _osc_string("/VMC/Ext/T") + _osc_string(",f")
        self._vmc_t = struct.pack(">i", len(t) + 4) + t

    def _vmc_elements(self, snap: TickSnapshot) -> list[bytes]:
        """The VMC messages of a tick (module docs)."""
        h = snap.heading
        root_p = np.array([[snap.root[0], 0.0, snap.root[2]]])
        root_q = np.array([[0.0, math.sin(h / 2), 0.0, math.cos(h / 2)]])
        pos = np.vstack([root_p, snap.positions[self._mapped]])
        rot = np.vstack([root_q, snap.rotations[self._mapped]])
        # Each one relative to the mapped bone above it (the core's inverse FK).
        q, p = global_to_local(self._up, pos.astype(np.float64), rot.astype(np.float64))
        p = p * np.array([-1.0, 1.0, 1.0], dtype=np.float32)  # to Unity's left-handed frame
        q = q * np.array([1.0, -1.0, -1.0, 1.0], dtype=np.float32)
        numbers = np.hstack((p, q)).astype(">f4").tobytes()
        out = [self._vmc_ok, self._vmc_t + struct.pack(">f", snap.time)]
        out.append(self._vmc_root + numbers[:28])
        out += [t + numbers[28 * (k + 1) : 28 * (k + 2)] for k, t in enumerate(self._vmc_bones)]
        return out

    def _elements(self, snap: TickSnapshot) -> list[bytes]:
        """One dancer's bundle elements (each its size and message): tick, root, joints,
        then any events."""
        t = self._templates.get(snap.dancer)
        if t is None:
            t = self._templates[snap.dancer] = _DancerTemplates(snap.dancer, self._joint_names)
        numbers = np.hstack((snap.positions, snap.rotations)).astype(">f4").tobytes()
        out = [
            t.tick + struct.pack(">if", snap.tick, snap.time),
            t.root + struct.pack(">ffff", *snap.root, snap.heading),
        ]
        out += [j + numbers[28 * k : 28 * k + 28] for k, j in enumerate(t.joints)]
        events: list[OscMessage] = []
        last = self._last.get(snap.dancer)
        if snap.beat is not None and (
            last is None or (last.beat, last.measure) != (snap.beat, snap.measure)
        ):
            events.append(_message(t.events["beat"], snap.beat, snap.measure or 0))
        if last is not None and last.mode != snap.mode:
            events.append(_message(t.events["mode"], snap.mode))
        if snap.arrived and (last is None or not last.arrived):
            events.append(_message(t.events["arrived"], 1))
        g = snap.gesture
        before = None if last is None or last.gesture is None else last.gesture.number
        if g is not None and g.number != before:
            events.append(_message(t.events["gesture"], g.name, g.confidence, g.number))
        out += [struct.pack(">i", m.size) + m.dgram for m in events]
        return out

    def send(self, snap: TickSnapshot) -> None:
        """Send one tick (never raises, never blocks: failures are counted)."""
        start = time.perf_counter()
        try:
            datagrams = self._encoder._encode(snap)
        except Exception as e:  # a snapshot it cannot encode must not stop the show
            self.dropped += 1
            self.last_error = f"{type(e).__name__}: {e}"
            return
        ok = True
        for dgram in datagrams:
            try:
                self._sock.sendto(dgram, self._address)
                self.datagrams += 1
            except BlockingIOError:
                ok = False
                self.dropped += 1
                self.last_error = "the network would block: datagram dropped"
            except OSError as e:
                ok = False
                self.dropped += 1
                self.last_error = str(e)
        if ok:
            self.bundles += 1
        now = time.perf_counter()
        self.send_seconds += now - start
        self._rate.tick(now)

    def _encode(self, snap: TickSnapshot) -> list[bytes]:
        """The datagrams of a tick, encoded once however many outputs send them."""
        key = (id(snap), snap.tick)  # the snapshot lives while the tick is sent
        if self._encoded is None or self._encoded[0] != key:
            dancers = self._sent(snap)
            elements = [
                e
                for d in dancers
                for e in (self._vmc_elements(d) if self.scheme == "vmc" else self._elements(d))
            ]
            for d in dancers:
                self._last[d.dancer] = d
            self._encoded = (key, _bundles(elements))
        return self._encoded[1]

    def state(self) -> OutputState:
        """The output's counters now."""
        return OutputState(
            kind=f"osc/{self.scheme}",
            target=f"{self.host}:{self.port}",
            rate=self._rate.value(time.perf_counter()),
            bundles=self.bundles,
            datagrams=self.datagrams,
            dropped=self.dropped,
            last_error=self.last_error,
        )

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> OscOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _DancerTemplates:
    """One dancer's per-tick OSC messages, made once: each its size and address and type
    tag, the numbers to follow."""

    def __init__(self, dancer: str, joint_names: Sequence[str]) -> None:
        base = f"/duet/{osc_name(dancer)}"
        self.joints = [_float_template(f"{base}/{osc_name(n)}", 7) for n in joint_names]
        self.root = _float_template(f"{base}/root", 4)
        tick = _osc_string(f"{base}/tick") + _osc_string(",if")
        self.tick = struct.pack(">i", len(tick) + 8) + tick
        self.events = {k: f"{base}/{k}" for k in ("beat", "mode", "arrived", "gesture")}


def _bundles(elements: list[bytes]) -> list[bytes]:
    """Bundle elements (each a size and a message) as bundles of at most `MAX_DATAGRAM` bytes
    (one if they fit)."""
    out: list[bytes] = []
    part: list[bytes] = [_BUNDLE_HEAD]
    size = len(_BUNDLE_HEAD)
    for e in elements:
        if size + len(e) > MAX_DATAGRAM and len(part) > 1:
            out.append(b"".join(part))
            part, size = [_BUNDLE_HEAD], len(_BUNDLE_HEAD)
        part.append(e)
        size += len(e)
    out.append(b"".join(part))
    return out


class NatNetOutput:
    """The dancers as Motive skeletons, one per name in ``name`` (the ensemble's dancers in
    order): a NatNet server (`pyengine.natnet.server.LiveServer`) on ``bind:command_port``
    that every tick's poses are published on, so OptiTrack's plugins for Unreal, Unity and
    MotionBuilder, or any NatNet client, receive them as from Motive. Its multicast
    ``group`` and ``data_port`` default to Duet's own (`OUTPUT_MULTICAST_GROUP`,
    `OUTPUT_DATA_PORT`), beside Motive's: point a client at this output's address and it
    follows what the output announces."""

    def __init__(
        self,
        bind: str,
        command_port: int,
        joint_names: Sequence[str],
        parents: Sequence[int],
        offsets: np.ndarray,
        rate: float,
        *,
        name: str | Sequence[str] = "Duet",
        multicast: bool = True,
        data_port: int | None = None,
        group: str | None = None,
    ) -> None:
        from pyengine.natnet.protocol import OUTPUT_DATA_PORT, OUTPUT_MULTICAST_GROUP
        from pyengine.natnet.server import LiveServer

        self.server = LiveServer(
            list(joint_names),
            list(parents),
            offsets,
            rate,
            name=name,
            multicast=multicast,
            bind=bind,
            command_port=command_port,
            data_port=OUTPUT_DATA_PORT if data_port is None else data_port,
            group=OUTPUT_MULTICAST_GROUP if group is None else group,
        )
        self.server.start()
        self.last_error: str | None = None
        self.failed = 0
        self._rate = Rate()

    def send(self, snap: TickSnapshot) -> None:
        """Publish one tick (never raises: a failure is counted)."""
        try:
            dancers = snap.dancers
            if len(dancers) != len(self.server.names):
                raise ValueError(
                    f"{len(dancers)} dancers for the {len(self.server.names)} skeletons served"
                )
            self.server.publish(*((d.positions, d.rotations) for d in dancers))
        except Exception as e:  # the show goes on without this frame
            self.failed += 1
            self.last_error = f"{type(e).__name__}: {e}"
            return
        self._rate.tick(time.perf_counter())

    def state(self) -> OutputState:
        s = self.server
        return OutputState(
            kind="natnet" + ("" if s.multicast else "/unicast"),
            target=f"{s.bind}:{s.command_port}",
            rate=self._rate.value(time.perf_counter()),
            bundles=s.frames_sent,
            datagrams=s.frames_sent,
            dropped=s.send_errors + self.failed,
            last_error=self.last_error,
        )

    def close(self) -> None:
        self.server.stop()

    def __enter__(self) -> NatNetOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


PSN_GROUP = "236.10.10.10"
"""PosiStageNet's multicast group and port."""
PSN_PORT = 56565
PSN_RATE = 60.0
"""Data packets a second at most (PosiStageNet's usual rate)."""
PSN_INFO_PERIOD = 1.0
"""Seconds between info packets (the system and tracker names)."""
PSN_MAX_PACKET = 1500
"""Bytes a PosiStageNet packet may have (the specification's bound: one Ethernet frame)."""


def _psn_chunk(ident: int, payload: bytes, children: bool = False) -> bytes:
    """A PosiStageNet chunk: its id, its length (15 bits) and whether it holds chunks, little
    endian, then the payload."""
    if len(payload) > 0x7FFF:
        raise ValueError(f"a PosiStageNet chunk of {len(payload)} bytes is over 32767")
    return struct.pack("<HH", ident, len(payload) | (0x8000 if children else 0)) + payload


class PsnOutput:
    """Each dancer's position as PosiStageNet trackers (version 2), the protocol lighting
    desks and media servers follow performers with: trackers 0 to N-1 the virtual dancers in
    their order (each named after its dancer), tracker N the performer when known, each with
    position, speed, orientation (its heading about the vertical axis) and validity (the
    performer's 0 while stale), in meters and radians on Duet's axes (Y up, the stage floor
    XZ). Data packets at most `PSN_RATE` a second, an info packet (the system and tracker
    names) every `PSN_INFO_PERIOD`; written from the public PosiStageNet specification."""

    def __init__(
        self,
        host: str = PSN_GROUP,
        port: int = PSN_PORT,
        name: str = "Duet",
        *,
        interface: str | None = None,
    ) -> None:
        try:
            info = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
        except OSError as e:
            raise ValueError(f"PosiStageNet output {host}:{port}: {e}") from None
        family, _, _, _, address = info[0]
        self.host, self.port, self.name = host, int(port), name
        self._address: tuple[Any, ...] = tuple(address)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        if family == socket.AF_INET:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            try:
                send_multicast_from(self._sock, interface)
            except OSError as e:
                self._sock.close()
                raise ValueError(f"PosiStageNet output: {e.strerror}") from None
        self._frame = 0
        self._last_data = -math.inf
        self._last_info = -math.inf
        self.packets = 0
        self.dropped = 0
        self.last_error: str | None = None
        self._rate = Rate()

    @staticmethod
    def _packets(ident: int, snap: TickSnapshot, frame: int, parts: list[bytes]) -> list[bytes]:
        """``parts`` (a frame's tracker chunks, and for info the system name first) split
        into as few packets of at most `PSN_MAX_PACKET` bytes as they fit, each with the
        frame's id and how many packets it has (so a crowd never makes a chunk PSN cannot
        say, nor a datagram a network splits)."""
        stamp = round(snap.time * 1e6)
        head, trackers = (parts[0], parts[1:]) if ident == 0x6756 else (b"", parts)
        # Header (4 + 12), the tracker list's chunk (4), the packet's chunk (4), the name.
        room = PSN_MAX_PACKET - 24 - len(head)
        groups: list[list[bytes]] = [[]]
        used = 0
        for t in trackers:
            if groups[-1] and used + len(t) > room:
                groups.append([])
                used = 0
            groups[-1].append(t)
            used += len(t)
        out = []
        for g in groups:
            header = _psn_chunk(0x0000, struct.pack("<QBBBB", stamp, 2, 3, frame, len(groups)))
            body = (
                header
                + head
                + _psn_chunk(0x0001 if ident == 0x6755 else 0x0002, b"".join(g), children=True)
            )
            out.append(_psn_chunk(ident, body, children=True))
        return out

    def data_packets(self, snap: TickSnapshot) -> list[bytes]:
        """The PosiStageNet data packets of a tick (one unless the trackers need more)."""
        dancers = snap.dancers
        trackers = [
            _psn_tracker(i, d.root, d.velocity, d.heading, 1.0) for i, d in enumerate(dancers)
        ]
        p = snap.performer
        if p is not None:
            # The pelvis, as a dancer's root is, when the pose is known; else on the floor.
            y = 0.0 if p.pose is None or len(p.pose) == 0 else float(p.pose[0, 1])
            pos = (p.position[0], y, p.position[1])
            speed = (p.velocity[0], 0.0, p.velocity[1])
            heading = 0.0 if p.heading is None else p.heading
            trackers.append(
                _psn_tracker(len(dancers), pos, speed, heading, 0.0 if p.stale else 1.0)
            )
        return self._packets(0x6755, snap, self._frame % 256, trackers)

    def info_packets(self, snap: TickSnapshot) -> list[bytes]:
        """The PosiStageNet info packets: the system's and the trackers' names."""
        dancers = snap.dancers
        names = [(i, d.dancer) for i, d in enumerate(dancers)]
        if snap.performer is not None:
            names.append((len(dancers), "performer"))
        trackers = [
            _psn_chunk(i, _psn_chunk(0x0000, n.encode("utf-8")), children=True) for i, n in names
        ]
        system = _psn_chunk(0x0001, self.name.encode("utf-8"))
        return self._packets(0x6756, snap, self._frame % 256, [system, *trackers])

    def send(self, snap: TickSnapshot) -> None:
        """Send the tick's packets when due (never raises, never blocks)."""
        packets = []
        if snap.time - self._last_data >= 1.0 / PSN_RATE - 1e-9:
            self._last_data = snap.time
            packets.extend(self.data_packets(snap))
        if snap.time - self._last_info >= PSN_INFO_PERIOD - 1e-9:
            self._last_info = snap.time
            packets.extend(self.info_packets(snap))
        if not packets:
            return
        self._frame += 1
        for data in packets:
            try:
                self._sock.sendto(data, self._address)
                self.packets += 1
            except OSError as e:
                self.dropped += 1
                self.last_error = str(e)
        self._rate.tick(time.perf_counter())

    def state(self) -> OutputState:
        return OutputState(
            kind="psn",
            target=f"{self.host}:{self.port}",
            rate=self._rate.value(time.perf_counter()),
            bundles=self.packets,
            datagrams=self.packets,
            dropped=self.dropped,
            last_error=self.last_error,
        )

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> PsnOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _psn_tracker(
    ident: int,
    pos: tuple[float, float, float],
    speed: tuple[float, float, float],
    heading: float,
    validity: float,
) -> bytes:
    fields = (
        _psn_chunk(0x0000, struct.pack("<fff", *pos))
        + _psn_chunk(0x0001, struct.pack("<fff", *speed))
        + _psn_chunk(0x0002, struct.pack("<fff", 0.0, heading, 0.0))
        + _psn_chunk(0x0003, struct.pack("<f", validity))
    )
    return _psn_chunk(ident, fields, children=True)
