"""A show run again from its log (`duet replay FILE`): the same dancers on the same graph,
handed the logged inputs in the logged order, each tick's snapshot checked against the
logged one bit for bit; or, asked "what if", the same inputs with one thing changed (a mode,
a parameter, a seed, a graph), unchecked.

The engine is deterministic, so a faithful replay differs from the show nowhere; a mismatch
names the first tick, the dancer and the field that differ. What can make one: a plugin mode
that decided late (the random walk decided in its place, by the wall clock), a plugin that is
not deterministic, another Duet version, or another graph (refused: its identity is logged).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pyengine.show.codec import from_plain, unpack
from pyengine.show.log import (
    ClockRead,
    Command,
    End,
    LogError,
    Note,
    Paused,
    PerformerBody,
    PerformerFrame,
    ShowLog,
    Tick,
    motion_digest,
)
from pyengine.show.wire import pack_snapshot

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator, Mapping
    from pathlib import Path

    from pyengine.engine.ensemble import Ensemble
    from pyengine.records import ClockState, TickSnapshot
    from pyengine.show.log import Record
    from pyengine.show.settings import ShowSettings


@dataclass(frozen=True)
class Mismatch:
    """Where a replay first differs from the show."""

    tick: int
    dancer: str
    field: str
    logged: str
    replayed: str

    def __str__(self) -> str:
        return (
            f"tick {self.tick}, {self.dancer}: {self.field} differs (logged {self.logged}, "
            f"replayed {self.replayed})"
        )


@dataclass
class ReplayReport:
    """What a replay did."""

    ticks: int = 0
    frames: int = 0
    """Performer frames handed to the engine."""
    commands: int = 0
    mismatch: Mismatch | None = None
    replies_differ: int = 0
    """Commands whose reply (ok or refused, and why) differs from the logged one."""
    cut: str | None = None
    """Why the log ends before the show did (a killed show), or None."""


class ReplayClock:
    """The logged readings of a clock that listened to the world, by engine time."""

    replayable = True

    def __init__(self, name: str) -> None:
        import collections

        self.name = name
        self._readings: collections.deque[tuple[float, ClockState | None]] = collections.deque()
        self._last: ClockState | None = None

    def feed(self, at: float, state: ClockState | None) -> None:
        self._readings.append((at, state))

    def read(self, t: float) -> ClockState | None:
        while self._readings and self._readings[0][0] < t:
            self._readings.popleft()  # a reading the replay does not make (a refresh)
        if self._readings and self._readings[0][0] == t:
            self._last = self._readings.popleft()[1]
        return self._last

    def observe(self, t: float, pose: Any) -> None:
        """The performer's poses were the live clock's business; its readings are logged."""

    def tap(self, t: float) -> None:
        """As `observe`."""

    def cue(self, t: float) -> None:
        """As `observe`."""

    def close(self) -> None:
        """Nothing held."""


def settings_of(log: ShowLog) -> ShowSettings:
    from pyengine.show.settings import ShowSettings

    out: ShowSettings = from_plain(dict(log.header.settings), ShowSettings, "settings")
    return out


def what_if(
    settings: ShowSettings,
    *,
    mode: str | None = None,
    params: Mapping[str, Any] | None = None,
    seed: int | None = None,
    graph: Path | None = None,
) -> ShowSettings:
    """``settings`` with one thing changed for every dancer: its mode (with ``params``), its
    seed (each dancer's plus its place), or the graph."""
    dancers = []
    for i, d in enumerate(settings.dancers):
        if mode is not None:
            d = dataclasses.replace(d, mode=mode, params=dict(params or {}))
        elif params:
            d = dataclasses.replace(d, params={**d.params, **params})
        if seed is not None:
            d = dataclasses.replace(d, seed=seed + i)
        dancers.append(d)
    out = dataclasses.replace(settings, dancers=tuple(dancers))
    if graph is not None:
        out = dataclasses.replace(out, graph=graph)
    return out


class Replayer:
    """The show of ``log`` made again, ready to run (``settings`` changed for a what-if:
    then nothing is checked)."""

    def __init__(self, log: ShowLog, settings: ShowSettings | None = None) -> None:
        from pyengine.show.settings import apply_gestures, ensemble_of, graph_of

        self.log = log
        logged = settings_of(log)
        self.what_if = settings is not None and settings != logged
        self.settings = settings or logged
        self.graph = graph_of(self.settings)
        if self.settings.graph == logged.graph and self.graph.identity() != log.header.graph:
            raise LogError(
                f"{log.path}: the show danced on another graph (identity "
                f"{log.header.graph:08x}, this one {self.graph.identity():08x}); give the "
                "show's graph file"
            )
        self.ensemble: Ensemble = ensemble_of(self.settings, self.graph)
        if self.settings.gestures is not None:
            apply_gestures(self.ensemble, self.settings.gestures)
        self.clock: ReplayClock | None = None
        if log.header.clock_logged:
            inner = self.ensemble.clock
            self.clock = ReplayClock(inner.name if inner is not None else "logged")
            if inner is not None:
                inner.close()
            self.ensemble.clock = self.clock  # type: ignore[assignment]
        # A subscriber, as in the show: the engine then makes its snapshots the same way.
        self.ensemble.subscribe(lambda _s: None)
        self.report = ReplayReport()

    def run(
        self,
        on_tick: Callable[[TickSnapshot, Tick], object] | None = None,
        check: bool = True,
        on_input: Callable[[Record], object] | None = None,
    ) -> ReplayReport:
        """Hand the engine every input of the log in order, stepping a tick at each logged
        tick; ``on_tick(replayed, logged)`` after each (``logged`` the tick's record: its wall
        time, its whole snapshot at a keyframe), ``on_input(record)`` before each input is
        applied. Stops at the first mismatch when checking."""
        check = check and not self.what_if
        for snap, record in self.ticks(on_input):
            if check:
                self.report.mismatch = compare(snap, record)
                if self.report.mismatch is not None:
                    break
            if on_tick is not None:
                on_tick(snap, record)
        self.report.cut = self.log.cut
        return self.report

    def ticks(
        self, on_input: Callable[[Record], object] | None = None
    ) -> Iterator[tuple[TickSnapshot, Tick]]:
        """Each tick the replay makes, with its logged record, as the inputs before it are
        applied (a playback steps through these at its own pace); `report` counts."""
        from pyengine.natnet.client import skipped_note
        from pyengine.show.control import ControlError, request_from_plain
        from pyengine.show.server import apply_request

        report = self.report
        e = self.ensemble
        for record in self.log.records():
            if on_input is not None and not isinstance(record, Tick):
                on_input(record)
            match record:
                case PerformerBody(_, names, rest):
                    e.set_performer_body(names, rest)
                case PerformerFrame(_, _, frame, position, velocity, pose):
                    report.frames += 1
                    try:
                        e.set_performer(position=position, velocity=velocity, pose=pose)
                    except ValueError as err:
                        e.warn(skipped_note(frame, err))
                case Command(_, _, request, reply):
                    report.commands += 1
                    try:
                        req = request_from_plain(dict(request))
                    except ControlError:
                        continue
                    got = apply_request(e, req)
                    if (got.ok, got.error) != (reply.ok, reply.error):
                        report.replies_differ += 1
                case Paused(_, seconds):
                    e.paused_for(seconds)
                case Note(_, text):
                    e.warn(text)
                case ClockRead(_, at, state):
                    if self.clock is not None:
                        self.clock.feed(at, state)
                case Tick():
                    snap = e.step(1)
                    report.ticks += 1
                    yield snap, record
                case End():
                    return


def compare(replayed: TickSnapshot, logged: Tick) -> Mismatch | None:
    """Where ``replayed`` differs from the ``logged`` tick: each dancer's motion digest, and
    at a keyframe every field; None where they are the same."""
    if logged.snapshot is not None and pack_snapshot(replayed) != logged.snapshot:
        return first_difference(replayed, logged.snapshot, logged.tick)
    digests = tuple(motion_digest(d) for d in replayed.dancers)
    if digests == logged.digests:
        return None
    for d, ours, theirs in zip(replayed.dancers, digests, logged.digests, strict=False):
        if ours != theirs:
            return Mismatch(
                logged.tick,
                d.dancer,
                "what changes tick to tick (its motion, mode, target, performer, clock, note; "
                "the log keeps every field once a second)",
                f"digest {theirs:08x}",
                f"digest {ours:08x}",
            )
    return Mismatch(logged.tick, "?", "dancers", str(len(logged.digests)), str(len(digests)))


def first_difference(replayed: TickSnapshot, packed: bytes, tick: int) -> Mismatch:
    """The first dancer and field in which ``replayed`` differs from the ``packed`` one."""
    from pyengine.show.codec import to_plain

    theirs = unpack(packed)
    ours = to_plain(replayed)
    pairs = [("", ours, theirs)]
    others = zip(ours.get("others") or [], theirs.get("others") or [], strict=False)
    pairs += [(str(a.get("dancer")), a, b) for a, b in others]
    for _, a, b in pairs:
        for key in a:
            if key == "others":
                continue
            if a.get(key) != b.get(key):
                return Mismatch(
                    tick,
                    str(b.get("dancer", "?")),
                    key,
                    f"{b.get(key)!r:.80}",
                    f"{a.get(key)!r:.80}",
                )
    return Mismatch(tick, str(theirs.get("dancer", "?")), "others", "?", "?")
