"""The show log: every input the engine saw, in the order it saw them, and every snapshot it
made, in one append-only compressed file (`duet run --log FILE`); what `duet replay` runs
again and checks, and what a user's own script reads (`pyengine.log.open`).

The engine is deterministic, so its inputs are the whole show: the performer's frames as they
were handed to it (with Motive's frame number), control requests with their replies, the time
it stood paused, the readings of a clock that listens to the world (a sound card, Link), and,
after each tick, the snapshot (packed once for the wire and the log). The file is ``DUETLOG``
and a format version, then one zstd stream of msgpack records ``[kind, fields]``, each
record's fields derived from its dataclass here by `pyengine.show.codec`. The stream is
flushed to the file every quarter second on a thread of its own (the tick only packs), so a
killed show's log reads up to its last quarter second; a write that fails (a full disk)
cuts the file back to the last whole flush and stops the log, loudly, while the show goes
on. docs/log-format.md is the reference.
"""

from __future__ import annotations

import collections
import contextlib
import os
import threading
import time
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from pyengine.records import ClockState, TickSnapshot
from pyengine.show.codec import CodecError, from_plain, pack, to_plain
from pyengine.show.control import Reply

if TYPE_CHECKING:
    from collections.abc import Iterator

    from pyengine.music.clock import BeatClock

MAGIC = b"DUETLOG\x00"
LOG_VERSION = 1
"""Bumped when a record's fields change meaning (new fields with defaults need no bump)."""
FLUSH_SECONDS = 0.25
"""The most a killed show's log loses: what was packed since the last flush."""
KEYFRAME_SECONDS = 1.0
"""How often a tick's whole snapshot is logged (the others' digests only: a replay remakes
them exactly, and a keyframe says which field differs where one does not)."""
MAX_RECORD = 64 << 20
"""The largest record a reader takes (a snapshot of a hundred dancers is about 115 KB)."""


class LogError(ValueError):
    """A file that is not a show log, or one this version cannot read."""


# -- the records -------------------------------------------------------------------------------


@dataclass(frozen=True)
class LogHeader:
    """What the show was: the first record."""

    version: int
    duet: str
    """Duet's version that wrote it."""
    started: float
    """Wall-clock time at the start, seconds since the epoch (UTC)."""
    settings: Mapping[str, Any]
    """The show's `ShowSettings`, plain (`pyengine.show.codec.to_plain`)."""
    graph: int
    """The graph's identity (`MotionGraph.identity`): a replay needs the same graph."""
    frame_time: float
    dancers: tuple[str, ...]
    clock_logged: bool = False
    """The clock listens to the world: its readings are in the log (`ClockRead`)."""


@dataclass(frozen=True)
class PerformerBody:
    """The performer's skeleton, handed to the engine (at the start, after a restart)."""

    tick: int
    names: tuple[str, ...]
    rest: npt.NDArray[np.float32]
    """Global rest positions (J, 3), as the engine was given them."""
    parents: tuple[int, ...] = ()
    """Parent index per bone (-1 for the root): with `offsets`, a BVH of the performer."""
    offsets: npt.NDArray[np.float64] | None = None
    """Rest offsets from the parent (J, 3), metres."""


@dataclass(frozen=True)
class PerformerFrame:
    """One performer frame handed to the engine after ``tick``."""

    tick: int
    time: float
    """Monotonic seconds since the log began."""
    frame: int
    """Motive's frame number."""
    position: tuple[float, float]
    velocity: tuple[float, float]
    pose: npt.NDArray[np.float32]
    """Global joint positions (J, 3), metres: what the engine was given."""
    rotations: npt.NDArray[np.float32] | None = None
    """Local bone rotations (J, 4) xyzw, as Motive sent them (for the performer's take)."""
    translations: npt.NDArray[np.float32] | None = None
    """Local bone translations (J, 3), metres."""
    timecode: int = 0
    """Motive's SMPTE timecode of the frame, packed (`pyengine.natnet.protocol.timecode_text`;
    0 where the stream has none)."""
    subframe: int = 0


@dataclass(frozen=True)
class Command:
    """A control request applied after ``tick``, and the show's reply."""

    tick: int
    time: float
    request: Mapping[str, Any]
    """The request as on the wire: its fields and ``cmd``."""
    reply: Reply


@dataclass(frozen=True)
class Paused:
    """``seconds`` went by paused after ``tick``."""

    tick: int
    seconds: float


@dataclass(frozen=True)
class Note:
    """A note the show gave the engine to show after ``tick`` (a failed output, a request
    that failed): it is in the snapshots that follow."""

    tick: int
    text: str


@dataclass(frozen=True)
class Event:
    """Something that happened around the show and is not an input of the engine (a tablet
    page connected or left): kept for the rehearsal's story, passed over by a replay."""

    tick: int
    time: float
    text: str


@dataclass(frozen=True)
class ClockRead:
    """A reading of a clock that listens to the world, at engine time ``at``."""

    tick: int
    at: float
    state: ClockState | None


@dataclass(frozen=True)
class Tick:
    """The engine made ``tick``: each dancer's snapshot's digest, and every
    `KEYFRAME_SECONDS` (and at the first tick) the whole snapshot."""

    tick: int
    time: float
    """Monotonic seconds since the log began."""
    wall: float
    """Wall-clock time, seconds since the epoch."""
    digests: tuple[int, ...]
    """Each dancer's motion digest (`motion_digest`): a replay that moves otherwise differs
    here at the tick it does."""
    snapshot: bytes | None = None
    """The whole snapshot (every dancer's) packed as on the wire, at a keyframe."""

    def decoded(self) -> TickSnapshot | None:
        """The whole snapshot, at a keyframe (a replay makes every other one)."""
        from pyengine.show.codec import unpack

        if self.snapshot is None:
            return None
        out: TickSnapshot = from_plain(unpack(self.snapshot), TickSnapshot, "snapshot")
        return out


@dataclass(frozen=True)
class End:
    """The show ended (a log without it was cut short: a kill, a crash, a full disk)."""

    tick: int
    time: float


Record = (
    LogHeader
    | PerformerBody
    | PerformerFrame
    | Command
    | Paused
    | Note
    | Event
    | ClockRead
    | Tick
    | End
)
KINDS: dict[str, type[Record]] = {
    "header": LogHeader,
    "body": PerformerBody,
    "frame": PerformerFrame,
    "command": Command,
    "paused": Paused,
    "note": Note,
    "event": Event,
    "clock": ClockRead,
    "tick": Tick,
    "end": End,
}
_NAMES = {cls: name for name, cls in KINDS.items()}


def motion_digest(snap: TickSnapshot) -> int:
    """CRC-32 of what changes tick to tick, cheaply: a dancer's joints' positions and
    rotations, where it is in the graph, its mode and target, the performer it sees, the
    clock's reading, its note and latest gesture. Every field is in the keyframes."""
    crc = zlib.crc32(snap.positions.tobytes())
    crc = zlib.crc32(snap.rotations.tobytes(), crc)
    p, c, g = snap.performer, snap.clock, snap.gesture
    state = (
        snap.edge,
        snap.frame,
        snap.mode,
        snap.target,
        snap.root,
        snap.heading,
        snap.slide,
        snap.warp,
        None if p is None else (p.position, p.velocity, p.stale, p.age),
        None if c is None else (c.bpm, c.phase, c.confidence),
        snap.note,
        None if g is None else g.number,
    )
    return zlib.crc32(repr(state).encode(), crc)


def encode_record(record: Record) -> bytes:
    return pack([_NAMES[type(record)], to_plain(record)])


# -- writing -------------------------------------------------------------------------------


class LogWriter:
    """An open show log at ``path`` (never an existing file: a log is not overwritten),
    starting with ``header``."""

    def __init__(self, path: str | Path, header: LogHeader) -> None:
        import zstandard

        self.path = Path(path)
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise OSError(
                f"{self.path} exists: a show log is never overwritten (give another name)"
            ) from None
        self._size = 0
        self._compressor = zstandard.ZstdCompressor(level=3).compressobj()
        self._flush_block = zstandard.COMPRESSOBJ_FLUSH_BLOCK
        self._queue: collections.deque[bytes] = collections.deque()
        self._wake = threading.Event()
        self._lock = threading.Lock()  # one flush at a time: the compressor is not shared
        self._closing = False
        self.error: str | None = None
        """Why the log stopped early (a failed write), or None."""
        self.records = 0
        self.packed = 0
        """Bytes of records before compression."""
        self.started = time.monotonic()
        self.tick = 0
        """The latest tick logged."""
        self._write_raw(MAGIC + LOG_VERSION.to_bytes(2, "little"))
        self.write(header)
        self._flush(self._flush_block)  # the header on disk at once: any log file reads
        self._thread = threading.Thread(target=self._run, name="duet-log", daemon=True)
        self._thread.start()

    @property
    def size(self) -> int:
        """Bytes on disk so far."""
        return self._size

    def now(self) -> float:
        return time.monotonic() - self.started

    def write(self, record: Record) -> None:
        """Queue ``record`` (packed here; compressed and written on the log's thread)."""
        if self.error is not None or self._closing:
            return
        data = encode_record(record)
        self.records += 1
        self.packed += len(data)
        self._queue.append(data)

    def _run(self) -> None:
        while not self._closing:
            self._wake.wait(FLUSH_SECONDS)
            self.flush()

    def flush(self) -> None:
        """Compress and write what is queued now (the log's thread does it every
        `FLUSH_SECONDS`)."""
        self._flush(self._flush_block)

    def _flush(self, mode: int) -> None:
        with self._lock:
            self._flush_locked(mode)

    def _flush_locked(self, mode: int) -> None:
        if self.error is not None:
            return
        parts = []
        while self._queue:
            parts.append(self._queue.popleft())
        data = self._compressor.compress(b"".join(parts)) if parts else b""
        if parts or mode != self._flush_block:
            data += self._compressor.flush(mode)
        if data:
            self._write_raw(data)

    def _write_raw(self, data: bytes) -> None:
        try:
            view = memoryview(data)
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
            self._size += len(data)
        except OSError as e:
            # Cut back to the last whole flush: the log reads to there, and nothing later.
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._size)
            self.error = f"the show log {self.path} stopped at {self._size} bytes: {e}"
            self._queue.clear()

    def close(self) -> None:
        """Write the end and everything queued, and close (the log then reads whole)."""
        if self._closing:
            return
        self.write(End(self.tick, self.now()))
        self._closing = True
        self._wake.set()
        self._thread.join(10.0)
        import zstandard

        self._flush(zstandard.COMPRESSOBJ_FLUSH_FINISH)
        with contextlib.suppress(OSError):
            os.fsync(self._fd)
        os.close(self._fd)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LoggingClock:
    """A clock that listens to the world (a sound card, a Link session), its readings
    logged as the engine takes them, so a replay reads the same."""

    def __init__(self, inner: BeatClock, log: LogWriter, tick: Any) -> None:
        self.inner, self._log, self._tick = inner, log, tick
        self.name = inner.name

    def read(self, t: float) -> ClockState | None:
        state = self.inner.read(t)
        self._log.write(ClockRead(self._tick(), t, state))
        return state

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


# -- reading -------------------------------------------------------------------------------


class ShowLog:
    """A show log read from ``path``: its `header`, then its records in order (`records`).
    A log cut short (a killed show, a full disk) reads to its last whole record; `complete`
    says whether it ended properly and `cut` why not."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._cut: str | None = None
        self._complete = False
        self._scanned = False
        first = next(self._read(), None)
        if not isinstance(first, LogHeader):
            raise LogError(f"{self.path}: not a show log (no header)")
        self.header = first
        if first.version > LOG_VERSION:
            raise LogError(
                f"{self.path}: a show log of version {first.version}; this Duet reads "
                f"{LOG_VERSION} (upgrade Duet)"
            )

    @property
    def complete(self) -> bool:
        """The log ends with its show's end (read through once to know)."""
        self._scan()
        return self._complete

    @property
    def cut(self) -> str | None:
        """Why the records end before the show did (a kill, a full disk), or None."""
        self._scan()
        return self._cut

    def _scan(self) -> None:
        if not self._scanned:
            for _ in self.records():
                pass

    def records(self) -> Iterator[Record]:
        """Every record after the header, in the order they were written."""
        it = self._read()
        next(it, None)
        yield from it
        self._scanned = True

    def ticks(self) -> Iterator[Tick]:
        for r in self.records():
            if isinstance(r, Tick):
                yield r

    def keyframes(self) -> Iterator[TickSnapshot]:
        """The whole snapshots the log keeps (every `KEYFRAME_SECONDS`), decoded; a replay
        (`pyengine.show.replay`) gives every tick's."""
        for t in self.ticks():
            snap = t.decoded()
            if snap is not None:
                yield snap

    def _read(self) -> Iterator[Record]:
        import msgpack
        import zstandard

        with self.path.open("rb") as f:
            head = f.read(len(MAGIC) + 2)
            if head[: len(MAGIC)] != MAGIC:
                raise LogError(f"{self.path}: not a show log (it does not start with DUETLOG)")
            reader = zstandard.ZstdDecompressor().stream_reader(f, read_across_frames=True)
            unpacker = msgpack.Unpacker(raw=False, max_buffer_size=MAX_RECORD)
            n = 0
            while True:
                try:
                    chunk = reader.read(1 << 16)
                except zstandard.ZstdError as e:
                    self._cut = f"the log ends inside a record after {n} records ({e})"
                    chunk = b""
                if not chunk:
                    break
                try:
                    unpacker.feed(chunk)
                except msgpack.BufferFull:
                    self._cut = f"record {n + 1} is larger than {MAX_RECORD} bytes"
                    return
                for item in unpacker:
                    record = _record(item, n)
                    if record is None:
                        self._cut = f"record {n + 1} is damaged"
                        return
                    n += 1
                    if isinstance(record, End):
                        self._complete = True
                    yield record
            if self._cut is None and not self._complete:
                self._cut = f"the log ends after {n} records without its end (the show was cut)"


def _record(item: Any, n: int) -> Record | None:
    if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], str)):
        return None
    cls = KINDS.get(item[0])
    if cls is None:
        return None
    try:
        out: Record = from_plain(item[1], cls, f"record {n + 1} ({item[0]})")
    except (CodecError, TypeError):
        return None
    return out


def open_log(path: str | Path) -> ShowLog:
    """The show log at ``path`` (LogError if it is not one)."""
    return ShowLog(path)
