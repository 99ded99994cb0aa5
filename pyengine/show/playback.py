"""A show log played back as a show (`duet replay LOG --frontend stage|view3d|monitor`,
``--web``): every frontend reads it and steers its timeline as it would a live show's.

`Playback` has a show's face for frontends in its process (`latest`, `submit`, `run`,
`stop`): the replay's ticks (`pyengine.show.replay`, the show's own, bit for bit) paced at
``speed`` times real time, with the timeline in the telemetry (`PlaybackState`). Pause and
resume, `Seek` (a time: backwards the replay starts again from the log's start and runs
ahead, unshown, at its own speed; forwards it runs ahead), `Speed` (0.25 to 4) and `Step` (a
tick at a time, either way) are its commands; the show's own commands are in the log and
are not taken again (ask "what if" for another mode).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import TYPE_CHECKING

from pyengine.records import DancerInfo, PlaybackState, Telemetry
from pyengine.show.control import (
    PLAYBACK_SPEEDS,
    Modes,
    Pause,
    Reply,
    Resume,
    Seek,
    Speed,
    Status,
    Step,
)
from pyengine.show.log import PerformerBody
from pyengine.show.replay import Replayer
from pyengine.show.server import state_reply

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from pyengine.records import TickSnapshot
    from pyengine.show.control import Request
    from pyengine.show.log import Record, ShowLog, Tick
    from pyengine.show.settings import ShowSettings


class Playback:
    """``log`` played back at ``speed`` (with ``settings`` changed: a what-if)."""

    def __init__(
        self,
        log: ShowLog,
        settings: ShowSettings | None = None,
        speed: float = 1.0,
        beside: bool = False,
    ) -> None:
        """``beside``, in a what-if: the show's own dancers danced too, beside the new ones
        (named ``NAME (show)``, in a paler colour)."""
        self.log, self.settings = log, settings
        self.beside = beside and settings is not None
        self.ticks = sum(1 for _ in log.ticks())
        """The log's ticks."""
        if self.ticks == 0:
            raise ValueError(f"{log.path}: the log holds no tick to play")
        self.speed = _speed(speed)
        self.paused = False
        self._requests: collections.deque[tuple[Request, Callable[[Reply], object] | None]] = (
            collections.deque()
        )
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._latest: tuple[TickSnapshot, Telemetry] | None = None
        self._performer_parents: tuple[int, ...] | None = None
        self._restart()
        self._ahead(1)
        self._origin = (time.monotonic(), self.tick)
        self._show()

    # -- the replay ---------------------------------------------------------------------------

    def _restart(self) -> None:
        self.replayer = Replayer(self.log, self.settings)
        self.ensemble = self.replayer.ensemble
        self.dt = self.replayer.graph.frame_time
        self._it: Iterator[tuple[TickSnapshot, Tick]] = self.replayer.ticks(self._input)
        self._shown: Iterator[tuple[TickSnapshot, Tick]] | None = None
        if self.beside:
            self.original = Replayer(self.log)
            self._shown = self.original.ticks()
        self.tick = 0
        self._snap: TickSnapshot | None = None

    def _input(self, record: Record) -> None:
        if isinstance(record, PerformerBody) and record.parents:
            self._performer_parents = tuple(record.parents)

    def _ahead(self, n: int) -> None:
        for _ in range(n):
            got = next(self._it, None)
            if got is None:
                return
            self._snap, _ = got
            if self._shown is not None:
                theirs = next(self._shown, None)
                if theirs is not None:
                    self._snap = self._snap.with_others(
                        (*self._snap.others, *(_shown(d) for d in theirs[0].dancers))
                    )
            self.tick = self._snap.tick

    def seek(self, tick: int) -> None:
        """Show ``tick`` (within the log): backwards, from the start again."""
        tick = max(1, min(self.ticks, int(tick)))
        if tick < self.tick:
            self._restart()
        self._ahead(tick - self.tick)
        self._origin = (time.monotonic(), self.tick)

    @property
    def ended(self) -> bool:
        return self.tick >= self.ticks

    # -- a show's face ----------------------------------------------------------------------

    def telemetry(self) -> Telemetry:
        from pyengine._core import DOWNSTAGE

        graph = self.replayer.graph
        parents = tuple(int(p) for p in graph.clip_motion(0).parents)
        what_if = self.replayer.what_if
        dancers = self.ensemble.dancers
        if self.beside:
            dancers = (
                *dancers,
                *(
                    DancerInfo(_SHOWN.format(d.name), _pale(d.colour))
                    for d in self.original.ensemble.dancers
                ),
            )
        return Telemetry(
            target_rate=1.0 / self.dt,
            actual_rate=0.0 if self.paused or self.ended else self.speed / self.dt,
            paused=self.paused or self.ended,
            stage=self.ensemble.stage,
            beats_per_measure=graph.measure_beats,
            parents=parents,
            performer_parents=self._performer_parents,
            natnet=None,
            source=f"replay of {self.log.path.name}" + (" (what if)" if what_if else ""),
            downstage=(DOWNSTAGE[0], DOWNSTAGE[1]),
            dancers=dancers,
            carrier=list(graph.joint_names).index(graph.carrier),
            playback=PlaybackState(
                self.tick, self.ticks, self.speed, self.paused or self.ended, what_if
            ),
        )

    def _show(self) -> None:
        assert self._snap is not None
        with self._lock:
            self._latest = (self._snap, self.telemetry())

    def latest(self) -> tuple[TickSnapshot, Telemetry] | None:
        with self._lock:
            return self._latest

    def submit(self, request: Request, answer: Callable[[Reply], object] | None = None) -> None:
        """Queue a request (from a frontend's thread); `run` applies it between ticks."""
        self._requests.append((request, answer))

    def handle(self, request: Request) -> Reply:
        """Apply one timeline request; the show's own are refused (they are in the log)."""
        match request:
            case Pause():
                self.paused = True
            case Resume():
                if self.ended:
                    self.seek(1)  # from the start again
                self.paused = False
                self._origin = (time.monotonic(), self.tick)
            case Seek(seconds):
                self.seek(round(seconds / self.dt))
            case Speed(factor):
                try:
                    self.speed = _speed(factor)
                except ValueError as e:
                    return Reply(ok=False, error=str(e))
                self._origin = (time.monotonic(), self.tick)
            case Step(n):
                self.paused = True
                self.seek(self.tick + n)
            case Status() | Modes():
                pass
            case _:
                return Reply(
                    ok=False,
                    error="a replay plays the show's own commands (they are in its log); for "
                    "another mode, a parameter or a seed ask what if: duet replay LOG --mode M",
                )
        self._show()
        return state_reply(self.ensemble, self.ensemble.lead, self.paused)

    def run(self, seconds: float | None = None) -> None:
        """Play until `stop` (or ``seconds`` of wall time), applying requests between ticks;
        at the log's end it stands on its last tick."""
        end = None if seconds is None else time.monotonic() + seconds
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            while self._requests:
                request, answer = self._requests.popleft()
                reply = self.handle(request)
                if answer is not None:
                    answer(reply)
            if not self.paused and not self.ended:
                t0, k0 = self._origin
                due = k0 + int((time.monotonic() - t0) * self.speed / self.dt)
                if due > self.tick:
                    self._ahead(min(due, self.ticks) - self.tick)
                    self._show()
            time.sleep(min(0.005, self.dt / self.speed / 2))

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()

    def __enter__(self) -> Playback:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_SHOWN = "{} (show)"
"""The show's own dancer's name beside a what-if's."""


def _shown(snap: TickSnapshot) -> TickSnapshot:
    import dataclasses

    return dataclasses.replace(snap, dancer=_SHOWN.format(snap.dancer), others=())


def _pale(colour: tuple[int, int, int]) -> tuple[int, int, int]:
    """``colour`` halfway to grey: the show's own dancer beside the what-if's."""
    r, g, b = colour
    return ((r + 150) // 2, (g + 150) // 2, (b + 150) // 2)


def _speed(factor: float) -> float:
    lo, hi = PLAYBACK_SPEEDS
    f = float(factor)
    if not lo <= f <= hi:
        raise ValueError(f"a replay plays at {lo:g} to {hi:g} times real time, not {factor:g}")
    return f
