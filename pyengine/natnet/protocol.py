"""The NatNet wire format (OptiTrack Motive), NatNet 3.0 to 4.2: decoding and encoding.

Every message is ``u16 id, u16 nDataBytes, payload``, little-endian. Frames and model
definitions change layout with the bitstream version (see ``../shared/reference`` notes and
ARCHITECTURE.md): 4.1 adds a byte count after every section count of a frame, a size after
every description type, an asset section and a precision timestamp; 4.2 adds a rest rotation to
rigid body and bone descriptions. Bulk records (bones, rigid bodies, markers) are read and
written as packed numpy structured arrays: one call per section, not one per value.

Decoding never trusts a count or a length: anything that does not fit raises `DecodeError`
naming the message, the field and the byte offset.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

MAX_PAYLOAD = 65503
"""Largest ``nDataBytes`` (65535 less the IP, UDP and NatNet headers)."""
DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
"""Motive's defaults: what its clients (and Duet's NatNet input) expect."""

OUTPUT_MULTICAST_GROUP = "239.255.42.100"
OUTPUT_DATA_PORT = 1512
"""Duet's NatNet output's defaults: beside Motive's, never on them, so neither Duet's own
input nor any other client listening to Motive hears the virtual dancer as a performer."""

OUTPUT_MARK = "duet:output"
"""The marker set (with no markers) every frame of a Duet NatNet output carries and its
models describe: a NatNet client of Duet's drops such frames whatever the addresses, so an
engine never takes a Duet output, its own or another's, for its performer."""

OUTPUT_APPLICATION = "Duet output"
"""The application name a Duet NatNet output announces (the replay server says another)."""


class Message(enum.IntEnum):
    CONNECT = 0
    SERVERINFO = 1
    REQUEST = 2
    RESPONSE = 3
    REQUEST_MODELDEF = 4
    MODELDEF = 5
    REQUEST_FRAMEOFDATA = 6
    FRAMEOFDATA = 7
    MESSAGESTRING = 8
    DISCONNECT = 9
    KEEPALIVE = 10
    DISCONNECTBYTIMEOUT = 11
    ECHOREQUEST = 12
    ECHORESPONSE = 13
    DISCOVERY = 14
    UNRECOGNIZED_REQUEST = 100


class Version(NamedTuple):
    """A four-part NatNet version; compares as a tuple (``Version(4, 1) > Version(4, 0, 9)``)."""

    major: int
    minor: int
    build: int = 0
    revision: int = 0

    @classmethod
    def parse(cls, text: str) -> Version:
        """``"4.1"`` or ``"4.1.0.0"``."""
        parts = text.strip().split(".")
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            raise ValueError(f"not a NatNet version: {text!r} (expected like 4.1)") from None
        if not 1 <= len(nums) <= 4 or any(not 0 <= n <= 255 for n in nums):
            raise ValueError(f"not a NatNet version: {text!r} (expected like 4.1)")
        nums += [0] * (4 - len(nums))
        return cls(*nums)

    def __str__(self) -> str:
        return ".".join(str(p) for p in self)

    def to_bytes(self) -> bytes:
        return bytes(self)


SUPPORTED_VERSIONS = (
    Version(3, 0),
    Version(3, 1),
    Version(4, 0),
    Version(4, 1),
    Version(4, 2),
)
"""The bitstream versions this module reads and writes."""


def check_version(v: Version) -> Version:
    """``v`` itself if it is a supported bitstream (3.0 to 4.2), else a ValueError."""
    if not (Version(3, 0) <= v < Version(4, 3)):
        raise ValueError(
            f"NatNet {v} is not supported: supported bitstreams are "
            + ", ".join(f"{x.major}.{x.minor}" for x in SUPPORTED_VERSIONS)
        )
    return v


class DecodeError(ValueError):
    """A packet that does not parse: the message, the field and the byte offset."""


# Packed records, exactly as on the wire.
RIGID_BODY = np.dtype(
    [("id", "<i4"), ("pos", "<f4", 3), ("rot", "<f4", 4), ("error", "<f4"), ("params", "<i2")]
)
"""A rigid body or bone in a frame: 38 bytes; ``rot`` is (qx, qy, qz, qw)."""
MARKER = np.dtype(
    [("id", "<i4"), ("pos", "<f4", 3), ("size", "<f4"), ("params", "<i2"), ("residual", "<f4")]
)
"""A labeled (or asset) marker: 26 bytes; ``id`` is ``(model << 16) | marker``."""
assert RIGID_BODY.itemsize == 38
assert MARKER.itemsize == 26

_I32 = struct.Struct("<i")
_U16 = struct.Struct("<H")
_HEADER = struct.Struct("<HH")
_SUFFIX_V3 = struct.Struct("<IIdQQQ")
_SUFFIX_PRECISION = struct.Struct("<II")
_PARAMS_EOD = struct.Struct("<Hi")


# -- model definitions ---------------------------------------------------------------------


@dataclass(frozen=True)
class MarkerSetDescription:
    name: str
    markers: tuple[str, ...]


@dataclass(frozen=True)
class RigidBodyDescription:
    """A rigid body, or a bone of a skeleton: ``offset`` is the rest position relative to the
    parent (meters), ``rest_rotation`` (qx, qy, qz, qw) is sent from 4.2 on."""

    name: str
    id: int
    parent_id: int
    offset: tuple[float, float, float]
    rest_rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    marker_offsets: tuple[tuple[float, float, float], ...] = ()
    marker_labels: tuple[int, ...] = ()
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class SkeletonDescription:
    name: str
    id: int
    bones: tuple[RigidBodyDescription, ...]


@dataclass(frozen=True)
class ModelDefinitions:
    """A NAT_MODELDEF: the kinds this project uses in full, the others by name and count."""

    marker_sets: tuple[MarkerSetDescription, ...] = ()
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()
    skeletons: tuple[SkeletonDescription, ...] = ()
    others: tuple[tuple[str, str], ...] = ()
    """``(kind, name)`` of force plates, devices, cameras and assets (read, not modelled)."""

    def skeleton(self, name: str | None = None) -> SkeletonDescription | None:
        """The skeleton called ``name`` (the first one when None)."""
        for s in self.skeletons:
            if name is None or s.name == name:
                return s
        return None


# -- frames --------------------------------------------------------------------------------


# Per-frame records are NamedTuples: immutable like the dataclasses above, and several times
# cheaper to build, which matters at hundreds of frames a second.
class SkeletonData(NamedTuple):
    id: int
    bones: npt.NDArray[np.void]
    """`RIGID_BODY` records; bone ids are composite ``(skeleton << 16) | bone``."""


class AssetData(NamedTuple):
    id: int
    rigid_bodies: npt.NDArray[np.void]
    markers: npt.NDArray[np.void]


def _empty(dtype: np.dtype[Any] | str, shape: tuple[int, ...] = (0,)) -> npt.NDArray[Any]:
    a = np.zeros(shape, dtype=dtype)
    a.flags.writeable = False
    return a


_NO_POINTS: npt.NDArray[np.float32] = _empty("<f4", (0, 3))
_NO_BODIES: npt.NDArray[np.void] = _empty(RIGID_BODY)
_NO_MARKERS: npt.NDArray[np.void] = _empty(MARKER)


class FrameOfData(NamedTuple):
    """One NAT_FRAMEOFDATA."""

    frame_number: int
    marker_sets: tuple[tuple[str, npt.NDArray[np.float32]], ...] = ()
    other_markers: npt.NDArray[np.float32] = _NO_POINTS
    rigid_bodies: npt.NDArray[np.void] = _NO_BODIES
    skeletons: tuple[SkeletonData, ...] = ()
    assets: tuple[AssetData, ...] = ()
    labeled_markers: npt.NDArray[np.void] = _NO_MARKERS
    force_plates: tuple[tuple[int, tuple[npt.NDArray[np.float32], ...]], ...] = ()
    devices: tuple[tuple[int, tuple[npt.NDArray[np.float32], ...]], ...] = ()
    timecode: int = 0
    """SMPTE timecode, packed as Motive packs it (`timecode_text`, `pack_timecode`)."""
    timecode_subframe: int = 0
    timestamp: float = 0.0
    """Seconds since the server started."""
    stamp_camera_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    """Host clock ticks (`ServerInfo.clock_frequency` per second)."""
    precision_seconds: int = 0
    precision_fraction: int = 0
    params: int = 0

    @property
    def recording(self) -> bool:
        return bool(self.params & 1)

    @property
    def models_changed(self) -> bool:
        """The server's model definitions changed: request them again."""
        return bool(self.params & 2)

    @property
    def bitstream_changed(self) -> bool:
        return bool(self.params & 8)


@dataclass(frozen=True)
class ServerInfo:
    """A NAT_SERVERINFO."""

    application: str
    version: Version
    natnet_version: Version
    """The bitstream to decode this server's frames with."""
    clock_frequency: int
    data_port: int
    multicast: bool
    multicast_group: str


# -- reading -------------------------------------------------------------------------------


class _Reader:
    __slots__ = ("buf", "end", "pos", "what")

    def __init__(self, buf: memoryview, pos: int, end: int, what: str) -> None:
        self.buf, self.pos, self.end, self.what = buf, pos, end, what

    def fail(self, msg: str) -> DecodeError:
        return DecodeError(f"{self.what}: {msg} at byte {self.pos}")

    def need(self, n: int, name: str) -> int:
        p = self.pos
        if n < 0 or p + n > self.end:
            raise self.fail(f"truncated {name} (needs {n} bytes, {self.end - p} left)")
        self.pos = p + n
        return p

    def i32(self, name: str) -> int:
        return int(_I32.unpack_from(self.buf, self.need(4, name))[0])

    def count(self, name: str, item: int) -> int:
        n = self.i32(name)
        # A count must fit in what is left: garbage never allocates.
        if n < 0 or n * item > self.end - self.pos:
            self.pos -= 4
            raise self.fail(f"bad {name} {n}")
        return n

    def unpack(self, s: struct.Struct, name: str) -> tuple[int | float, ...]:
        return s.unpack_from(self.buf, self.need(s.size, name))

    def cstr(self, name: str) -> str:
        p = self.pos
        # bytes.find on a memoryview slice copies once; the strings are short.
        raw = bytes(self.buf[p : self.end])
        k = raw.find(b"\0")
        if k < 0:
            raise self.fail(f"unterminated {name}")
        self.pos = p + k + 1
        return raw[:k].decode("utf-8", errors="replace")

    def array(self, dtype: np.dtype[np.void], n: int, name: str) -> npt.NDArray[np.void]:
        p = self.need(n * dtype.itemsize, name)
        return np.frombuffer(self.buf, dtype=dtype, count=n, offset=p)

    def points(self, n: int, name: str) -> npt.NDArray[np.float32]:
        p = self.need(12 * n, name)
        return np.frombuffer(self.buf, "<f4", 3 * n, p).reshape(n, 3)

    def floats(self, n: int, name: str) -> tuple[float, ...]:
        return struct.unpack_from(f"<{n}f", self.buf, self.need(4 * n, name))


def split_header(packet: bytes | bytearray | memoryview) -> tuple[int, memoryview]:
    """``(message id, payload)`` of a packet, checking the length in the header."""
    buf = memoryview(packet)
    if len(buf) < 4:
        raise DecodeError(f"packet of {len(buf)} bytes: shorter than the 4-byte header")
    msg, size = _HEADER.unpack_from(buf, 0)
    if size != len(buf) - 4:
        raise DecodeError(
            f"message {msg}: header says {size} payload bytes, the packet has {len(buf) - 4}"
        )
    return msg, buf[4:]


def decode_server_info(payload: bytes | bytearray | memoryview) -> ServerInfo:
    buf = memoryview(payload)
    if len(buf) < 264:
        raise DecodeError(f"SERVERINFO: {len(buf)} bytes, expected at least 264")
    raw = bytes(buf[:256])
    name = raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")
    version = Version(*buf[256:260])
    natnet = Version(*buf[260:264])
    freq, port, multicast, group = 0, DEFAULT_DATA_PORT, False, DEFAULT_MULTICAST_GROUP
    if len(buf) >= 279:
        freq, port, mc = struct.unpack_from("<QHB", buf, 264)
        multicast = bool(mc)
        group = ".".join(str(b) for b in buf[275:279])
    return ServerInfo(name, version, natnet, freq, port, multicast, group)


def _rigid_body_description(r: _Reader, v: Version) -> RigidBodyDescription:
    name = r.cstr("rigid body name")
    rid, parent = r.unpack(struct.Struct("<ii"), "rigid body ids")
    offset = r.floats(3, "rigid body offset")
    rest: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
    if v >= Version(4, 2):
        rest = r.floats(4, "rigid body rest rotation")
    n = r.count("rigid body marker count", 16)
    pts = r.floats(3 * n, "rigid body marker offsets")
    labels = struct.unpack_from(f"<{n}i", r.buf, r.need(4 * n, "rigid body marker labels"))
    names: tuple[str, ...] = ()
    if v >= Version(4, 0):
        names = tuple(r.cstr("rigid body marker name") for _ in range(n))
    return RigidBodyDescription(
        name,
        int(rid),
        int(parent),
        (offset[0], offset[1], offset[2]),
        (rest[0], rest[1], rest[2], rest[3]),
        tuple((pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]) for i in range(n)),
        tuple(int(x) for x in labels),
        names,
    )


def _skip_channels(r: _Reader, what: str) -> None:
    n = r.count(f"{what} channel count", 1)
    for _ in range(n):
        r.cstr(f"{what} channel name")


def decode_model_definitions(
    payload: bytes | bytearray | memoryview, version: Version
) -> ModelDefinitions:
    """A NAT_MODELDEF payload in bitstream ``version``."""
    v = check_version(version)
    buf = memoryview(payload)
    r = _Reader(buf, 0, len(buf), "MODELDEF")
    marker_sets: list[MarkerSetDescription] = []
    rigid_bodies: list[RigidBodyDescription] = []
    skeletons: list[SkeletonDescription] = []
    others: list[tuple[str, str]] = []
    for _ in range(r.count("description count", 4)):
        kind = r.i32("description type")
        end = r.end
        if v >= Version(4, 1):
            size = r.count("description size", 1)
            end = r.pos + size
        sub = _Reader(buf, r.pos, end, f"MODELDEF type {kind}")
        if kind == 0:
            name = sub.cstr("marker set name")
            names = tuple(sub.cstr("marker name") for _ in range(sub.count("marker count", 1)))
            marker_sets.append(MarkerSetDescription(name, names))
        elif kind == 1:
            rigid_bodies.append(_rigid_body_description(sub, v))
        elif kind == 2:
            name = sub.cstr("skeleton name")
            sid = sub.i32("skeleton id")
            n = sub.count("bone count", 21)
            bones = tuple(_rigid_body_description(sub, v) for _ in range(n))
            skeletons.append(SkeletonDescription(name, sid, bones))
        elif kind == 3:
            pid = sub.i32("force plate id")
            sub.cstr("force plate serial")
            sub.need(4 * (2 + 3 + 144 + 12), "force plate geometry")
            sub.need(8, "force plate types")
            _skip_channels(sub, "force plate")
            others.append(("force plate", str(pid)))
        elif kind == 4:
            sub.i32("device id")
            name = sub.cstr("device name")
            sub.cstr("device serial")
            sub.need(8, "device types")
            _skip_channels(sub, "device")
            others.append(("device", name))
        elif kind == 5:
            name = sub.cstr("camera name")
            sub.need(28, "camera pose")
            others.append(("camera", name))
        elif kind == 6:
            name = sub.cstr("asset name")
            sub.need(8, "asset type and id")
            for _ in range(sub.count("asset rigid body count", 21)):
                _rigid_body_description(sub, v)
            for _ in range(sub.count("asset marker count", 27)):
                sub.cstr("asset marker name")
                sub.need(4 + 12 + 4 + 2, "asset marker")
            others.append(("asset", name))
        elif v >= Version(4, 1):
            others.append((f"type {kind}", ""))  # unknown: its size lets us skip it
        else:
            raise sub.fail(f"unknown description type {kind}")
        if v >= Version(4, 1) and sub.pos != end:
            raise sub.fail(f"description of {end - r.pos} bytes, read {sub.pos - r.pos}")
        r.pos = sub.pos
    if r.pos != r.end:
        raise r.fail(f"{r.end - r.pos} bytes left over")
    return ModelDefinitions(
        tuple(marker_sets), tuple(rigid_bodies), tuple(skeletons), tuple(others)
    )


_II = struct.Struct("<ii")
_V30, _V41, _V43 = Version(3, 0), Version(4, 1), Version(4, 3)


def _section(
    buf: memoryview, pos: int, end: int, sized: bool, item: int, what: str
) -> tuple[int, int, int]:
    """A frame section's ``(count, start, stop)``: the count (and from 4.1 the byte count)
    checked against the bytes left; ``stop`` is where the section must end (-1 before 4.1)."""
    if sized:
        n, size = _II.unpack_from(buf, pos)
        if size < 0 or size > end - pos - 8:
            raise DecodeError(f"FRAMEOFDATA: bad {what} byte count {size} at byte {pos}")
        start, stop = pos + 8, pos + 8 + size
    else:
        n = _I32.unpack_from(buf, pos)[0]
        start, stop = pos + 4, -1
    if n < 0 or n * item > end - start:
        raise DecodeError(f"FRAMEOFDATA: bad {what} count {n} at byte {pos}")
    return n, start, stop


def _closed(pos: int, stop: int, what: str) -> None:
    if stop >= 0 and pos != stop:
        raise DecodeError(f"FRAMEOFDATA: {what} section ends at byte {pos}, not {stop}")


def decode_frame(payload: bytes | bytearray | memoryview, version: Version) -> FrameOfData:
    """A NAT_FRAMEOFDATA payload in bitstream ``version``. Arrays are read-only views of
    ``payload``.

    Flat on purpose: it runs for every frame at 360 Hz or more, and Python's call overhead,
    not the parsing, is its cost. `struct` raises on reads past the end; counts are checked
    against the bytes left before any array is taken."""
    if not (_V30 <= version < _V43):
        check_version(version)
    buf = payload if isinstance(payload, memoryview) else memoryview(payload)
    end = len(buf)
    sized = version >= _V41
    i32 = _I32.unpack_from
    ii = _II.unpack_from
    frombuffer = np.frombuffer
    pos = 0
    what = "frame number"
    try:
        frame_number = i32(buf, 0)[0]
        what = "marker set"
        n, pos, stop = _section(buf, 4, end, sized, 5, what)
        msets = []
        for _ in range(n):
            k = bytes(buf[pos : pos + 256]).find(b"\0")
            if k < 0:  # names are short; look further only when one is not
                k = bytes(buf[pos:end]).find(b"\0")
            if k < 0:
                raise DecodeError(f"FRAMEOFDATA: unterminated marker set name at byte {pos}")
            name = bytes(buf[pos : pos + k]).decode("utf-8", errors="replace")
            pos += k + 1
            m = i32(buf, pos)[0]
            if m < 0 or 12 * m > end - pos - 4:
                raise DecodeError(f"FRAMEOFDATA: bad marker count {m} at byte {pos}")
            msets.append((name, frombuffer(buf, "<f4", 3 * m, pos + 4).reshape(m, 3)))
            pos += 4 + 12 * m
        _closed(pos, stop, what)
        what = "other marker"
        n, pos, stop = _section(buf, pos, end, sized, 12, what)
        other = frombuffer(buf, "<f4", 3 * n, pos).reshape(n, 3)
        pos += 12 * n
        _closed(pos, stop, what)
        what = "rigid body"
        n, pos, stop = _section(buf, pos, end, sized, 38, what)
        rbs = frombuffer(buf, RIGID_BODY, n, pos)
        pos += 38 * n
        _closed(pos, stop, what)
        what = "skeleton"
        n, pos, stop = _section(buf, pos, end, sized, 8, what)
        skels = []
        for _ in range(n):
            sid, k = ii(buf, pos)
            if k < 0 or 38 * k > end - pos - 8:
                raise DecodeError(f"FRAMEOFDATA: bad bone count {k} at byte {pos}")
            skels.append(SkeletonData(sid, frombuffer(buf, RIGID_BODY, k, pos + 8)))
            pos += 8 + 38 * k
        _closed(pos, stop, what)
        assets = []
        if sized:
            what = "asset"
            n, pos, stop = _section(buf, pos, end, sized, 12, what)
            for _ in range(n):
                aid, k = ii(buf, pos)
                if k < 0 or 38 * k > end - pos - 8:
                    raise DecodeError(f"FRAMEOFDATA: bad asset body count {k} at byte {pos}")
                a_rb = frombuffer(buf, RIGID_BODY, k, pos + 8)
                pos += 8 + 38 * k
                k = i32(buf, pos)[0]
                if k < 0 or 26 * k > end - pos - 4:
                    raise DecodeError(f"FRAMEOFDATA: bad asset marker count {k} at byte {pos}")
                assets.append(AssetData(aid, a_rb, frombuffer(buf, MARKER, k, pos + 4)))
                pos += 4 + 26 * k
            _closed(pos, stop, what)
        what = "labeled marker"
        n, pos, stop = _section(buf, pos, end, sized, 26, what)
        labeled = frombuffer(buf, MARKER, n, pos)
        pos += 26 * n
        _closed(pos, stop, what)
        analog = []
        for what in ("force plate", "device"):
            n, pos, stop = _section(buf, pos, end, sized, 8, what)
            items = []
            for _ in range(n):
                did, nch = ii(buf, pos)
                pos += 8
                if nch < 0 or 4 * nch > end - pos:
                    raise DecodeError(f"FRAMEOFDATA: bad {what} channel count {nch}")
                chans = []
                for _ in range(nch):
                    k = i32(buf, pos)[0]
                    if k < 0 or 4 * k > end - pos - 4:
                        raise DecodeError(f"FRAMEOFDATA: bad {what} sample count {k}")
                    chans.append(frombuffer(buf, "<f4", k, pos + 4))
                    pos += 4 + 4 * k
                items.append((did, tuple(chans)))
            _closed(pos, stop, what)
            analog.append(tuple(items))
        what = "timecode and stamps"
        tc, tcs, ts, mid, rec, tx = _SUFFIX_V3.unpack_from(buf, pos)
        pos += _SUFFIX_V3.size
        ps = pf = 0
        if sized:
            what = "precision timestamp"
            ps, pf = _SUFFIX_PRECISION.unpack_from(buf, pos)
            pos += 8
        what = "frame params"
        params, eod = _PARAMS_EOD.unpack_from(buf, pos)
    except struct.error:
        raise DecodeError(f"FRAMEOFDATA: truncated {what} at byte {pos}") from None
    if eod != 0:
        raise DecodeError(f"FRAMEOFDATA: end-of-data marker is {eod}, not 0, at byte {pos + 2}")
    pos += _PARAMS_EOD.size
    if pos != end:
        raise DecodeError(f"FRAMEOFDATA: {end - pos} bytes after the end-of-data marker")
    return FrameOfData(
        frame_number,
        tuple(msets),
        other,
        rbs,
        tuple(skels),
        tuple(assets),
        labeled,
        analog[0],
        analog[1],
        tc,
        tcs,
        ts,
        mid,
        rec,
        tx,
        ps,
        pf,
        params,
    )


def decode_response(payload: bytes | bytearray | memoryview) -> int | str:
    """A NAT_RESPONSE: a 4-byte value (as i32; see `response_float`) or a string."""
    buf = memoryview(payload)
    if len(buf) == 4:
        return int(_I32.unpack_from(buf, 0)[0])
    return bytes(buf).split(b"\0", 1)[0].decode("utf-8", errors="replace")


def response_float(value: int) -> float:
    """A 4-byte NAT_RESPONSE value read as the f32 it is for ``FrameRate``."""
    return float(struct.unpack("<f", _I32.pack(value))[0])


# -- writing -------------------------------------------------------------------------------


def packet(msg: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"message {msg}: {len(payload)} payload bytes, at most {MAX_PAYLOAD}")
    return _HEADER.pack(msg, len(payload)) + payload


def _fixed_name(name: str) -> bytes:
    raw = name.encode("utf-8")[:255]
    return raw + b"\0" * (256 - len(raw))


def encode_connect(name: str = "duet", requested: Version | None = None) -> bytes:
    """A NAT_CONNECT as SDK 4.x sends it (this client speaks 4.2); ``requested`` asks a 4.x
    server for a bitstream."""
    body = _fixed_name(name) + bytes(4) + Version(4, 2).to_bytes()
    body += b"\0" + (requested or Version(0, 0)).to_bytes()
    return packet(Message.CONNECT, body)


def requested_version(connect_payload: bytes | bytearray | memoryview) -> Version | None:
    """The bitstream a NAT_CONNECT asks for (SDK 4.x, 269 bytes or more), if any."""
    buf = memoryview(connect_payload)
    if len(buf) < 269:
        return None
    v = Version(*buf[265:269])
    return None if v == Version(0, 0) else v


def encode_server_info(info: ServerInfo) -> bytes:
    group = bytes(int(x) for x in info.multicast_group.split("."))
    body = (
        _fixed_name(info.application)
        + info.version.to_bytes()
        + info.natnet_version.to_bytes()
        + struct.pack("<QHB", info.clock_frequency, info.data_port, int(info.multicast))
        + group
    )
    return packet(Message.SERVERINFO, body)


def _cstr(s: str) -> bytes:
    return s.encode("utf-8") + b"\0"


def _rigid_body_description_bytes(d: RigidBodyDescription, v: Version) -> bytes:
    out = [_cstr(d.name), struct.pack("<ii3f", d.id, d.parent_id, *d.offset)]
    if v >= Version(4, 2):
        out.append(struct.pack("<4f", *d.rest_rotation))
    n = len(d.marker_offsets)
    out.append(_I32.pack(n))
    out.append(struct.pack(f"<{3 * n}f", *(c for p in d.marker_offsets for c in p)))
    labels = d.marker_labels or (0,) * n
    out.append(struct.pack(f"<{n}i", *labels))
    if v >= Version(4, 0):
        names = d.marker_names or ("",) * n
        out.extend(_cstr(s) for s in names)
    return b"".join(out)


def encode_model_definitions(defs: ModelDefinitions, version: Version) -> bytes:
    """A NAT_MODELDEF packet (marker sets, rigid bodies and skeletons) in ``version``."""
    v = check_version(version)
    items: list[tuple[int, bytes]] = []
    for m in defs.marker_sets:
        items.append(
            (0, _cstr(m.name) + _I32.pack(len(m.markers)) + b"".join(_cstr(s) for s in m.markers))
        )
    for rb in defs.rigid_bodies:
        items.append((1, _rigid_body_description_bytes(rb, v)))
    for s in defs.skeletons:
        body = _cstr(s.name) + struct.pack("<ii", s.id, len(s.bones))
        body += b"".join(_rigid_body_description_bytes(b, v) for b in s.bones)
        items.append((2, body))
    out = [_I32.pack(len(items))]
    for kind, body in items:
        out.append(_I32.pack(kind))
        if v >= Version(4, 1):
            out.append(_I32.pack(len(body)))
        out.append(body)
    return packet(Message.MODELDEF, b"".join(out))


def _records(a: npt.NDArray[np.void], dtype: np.dtype[np.void]) -> bytes:
    if a.dtype != dtype:
        raise ValueError(f"expected records of {dtype}, got {a.dtype}")
    return np.ascontiguousarray(a).tobytes()


def _channel_bytes(items: tuple[tuple[int, tuple[npt.NDArray[np.float32], ...]], ...]) -> bytes:
    out = []
    for did, chans in items:
        out.append(struct.pack("<ii", did, len(chans)))
        for c in chans:
            arr = np.ascontiguousarray(c, dtype="<f4")
            out.append(_I32.pack(len(arr)) + arr.tobytes())
    return b"".join(out)


def encode_frame(f: FrameOfData, version: Version) -> bytes:
    """A NAT_FRAMEOFDATA packet in ``version``."""
    v = check_version(version)
    sized = v >= Version(4, 1)
    out = [_I32.pack(f.frame_number)]

    def section(n: int, body: bytes) -> None:
        out.append(_I32.pack(n))
        if sized:
            out.append(_I32.pack(len(body)))
        out.append(body)

    section(
        len(f.marker_sets),
        b"".join(
            _cstr(name) + _I32.pack(len(p)) + np.ascontiguousarray(p, "<f4").tobytes()
            for name, p in f.marker_sets
        ),
    )
    section(len(f.other_markers), np.ascontiguousarray(f.other_markers, "<f4").tobytes())
    section(len(f.rigid_bodies), _records(f.rigid_bodies, RIGID_BODY))
    section(
        len(f.skeletons),
        b"".join(
            struct.pack("<ii", s.id, len(s.bones)) + _records(s.bones, RIGID_BODY)
            for s in f.skeletons
        ),
    )
    if sized:
        section(
            len(f.assets),
            b"".join(
                struct.pack("<ii", a.id, len(a.rigid_bodies))
                + _records(a.rigid_bodies, RIGID_BODY)
                + _I32.pack(len(a.markers))
                + _records(a.markers, MARKER)
                for a in f.assets
            ),
        )
    section(len(f.labeled_markers), _records(f.labeled_markers, MARKER))
    section(len(f.force_plates), _channel_bytes(f.force_plates))
    section(len(f.devices), _channel_bytes(f.devices))
    out.append(
        _SUFFIX_V3.pack(
            f.timecode,
            f.timecode_subframe,
            f.timestamp,
            f.stamp_camera_mid_exposure,
            f.stamp_data_received,
            f.stamp_transmit,
        )
    )
    if sized:
        out.append(_SUFFIX_PRECISION.pack(f.precision_seconds, f.precision_fraction))
    out.append(struct.pack("<Hi", f.params & 0xFFFF, 0))
    return packet(Message.FRAMEOFDATA, b"".join(out))


def encode_response(value: int | float | str) -> bytes:
    if isinstance(value, str):
        return packet(Message.RESPONSE, _cstr(value))
    if isinstance(value, float):
        return packet(Message.RESPONSE, struct.pack("<f", value))
    return packet(Message.RESPONSE, _I32.pack(value))


def encode_request(command: str) -> bytes:
    return packet(Message.REQUEST, _cstr(command))


def skeleton_frame_bones(
    skeleton_id: int,
    positions: npt.NDArray[np.floating],
    rotations: npt.NDArray[np.floating],
) -> npt.NDArray[np.void]:
    """`RIGID_BODY` records for one skeleton pose: bone ``j`` gets the composite id
    ``(skeleton_id << 16) | (j + 1)``, tracking valid."""
    n = len(positions)
    bones = np.zeros(n, RIGID_BODY)
    bones["id"] = (skeleton_id << 16) | np.arange(1, n + 1)
    bones["pos"] = positions
    bones["rot"] = rotations
    bones["params"] = 1
    return bones


def pack_timecode(hours: int, minutes: int, seconds: int, frames: int) -> int:
    """SMPTE timecode as NatNet packs it: a byte each, hours highest."""
    return (hours & 255) << 24 | (minutes & 255) << 16 | (seconds & 255) << 8 | (frames & 255)


def timecode_text(timecode: int, subframe: int = 0) -> str:
    """A packed timecode as ``HH:MM:SS:FF`` (``.S`` with a subframe); empty for none."""
    if timecode == 0 and subframe == 0:
        return ""
    h, m, s, f = (
        (timecode >> 24) & 255,
        (timecode >> 16) & 255,
        (timecode >> 8) & 255,
        timecode & 255,
    )
    return f"{h:02d}:{m:02d}:{s:02d}:{f:02d}" + (f".{subframe}" if subframe else "")
