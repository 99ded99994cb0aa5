"""An ensemble: several virtual dancers sharing the stage with the performer and each other.

Each dancer is an `Engine` of its own (its graph, seed, mode, parameters, target, start and
name); the ensemble steps them in a fixed order every tick. Before a dancer decides, the core
hands it the others' committed moves (`pyengine._core.Commitments`: the rest of the edge each
plays, known exactly), so it plans against where they will really be; every mode but the random
walk keeps its ``min_distance`` from them as from the performer. The order is the dancers', so
runs stay bit-identical.

The performer goes to every dancer; the beat clock is shared (the first dancer feeds it the
performer's poses); gestures are read once, on the first dancer, and their actions apply to
every dancer. A tick's snapshot is the first dancer's with the others in
`TickSnapshot.others`, so a frontend written for one dancer still sees the first.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any

from pyengine import _core
from pyengine.engine.engine import Engine, Paced, Subscription
from pyengine.records import DANCER_COLOURS, DancerInfo, TickSnapshot

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    import numpy as np
    import numpy.typing as npt

    from pyengine.engine.gestures import GestureAction, GestureRecording
    from pyengine.library.graph import MotionGraph
    from pyengine.music.clock import BeatClock

__all__ = ["Ensemble", "dancer_names", "starts"]

_NAME = re.compile(r"[A-Za-z0-9_-]{1,32}")
"""A dancer's name: what an OSC address, a file name and a command line take as they are."""


def dancer_names(n: int) -> tuple[str, ...]:
    """The names ``n`` dancers get unless the setup names them: ``dancer`` alone, else
    ``dancer1`` to ``dancerN``."""
    if n < 1:
        raise ValueError(f"an ensemble has at least one dancer, not {n}")
    return ("dancer",) if n == 1 else tuple(f"dancer{i + 1}" for i in range(n))


RING = 8
"""Up to this many dancers start round an ellipse; more start on a grid over the stage."""


def starts(n: int, stage: tuple[float, float]) -> tuple[tuple[float, float, float], ...]:
    """Where ``n`` dancers start unless the setup says, each facing the stage's centre: one
    at the centre; up to `RING` evenly round an ellipse at 60% of the way to the edges; more
    on the cells of a grid over the stage (as near square as the stage allows), so a crowd
    starts with its room shared out."""
    if n == 1:
        return ((0.0, 0.0, 0.0),)
    w, d = stage
    if n <= RING:
        spots = [
            (0.3 * w * math.sin(2 * math.pi * i / n), -0.3 * d * math.cos(2 * math.pi * i / n))
            for i in range(n)
        ]
    else:
        cols = max(1, round(math.sqrt(n * w / d)))
        rows = math.ceil(n / cols)
        cols = math.ceil(n / rows)
        spots = [
            ((c + 0.5) * w / cols - w / 2, (r + 0.5) * d / rows - d / 2)
            for r in range(rows)
            for c in range(cols)
        ][:n]
    return tuple((x, z, math.atan2(-x, -z)) for x, z in spots)


def check_name(name: str) -> str:
    """``name`` if a dancer may be called it, else ValueError saying what is allowed."""
    if not _NAME.fullmatch(name):
        raise ValueError(
            f"dancer name {name!r}: use 1 to 32 letters, digits, '-' or '_' (it becomes an "
            "OSC address and a file name)"
        )
    return name


class Ensemble(Paced):
    """The dancers ``engines`` on one stage, deciding in that order every tick; ``colours``
    (sRGB) in the same order, `pyengine.records.DANCER_COLOURS` in turn by default.

    Every engine must have its own name and the same frame time, stage and skeleton (the
    outputs and frontends draw one skeleton); each one's `Engine.join` is called here."""

    def __init__(
        self,
        engines: Sequence[Engine],
        colours: Sequence[tuple[int, int, int] | None] | None = None,
    ) -> None:
        if not 1 <= len(engines) <= _core.MAX_DANCERS:
            raise ValueError(
                f"an ensemble has 1 to {_core.MAX_DANCERS} dancers, not {len(engines)}"
            )
        lead = engines[0]
        names = [check_name(e.name) for e in engines]
        skeleton = [int(p) for p in lead.graph.clip_motion(0).parents]
        for e in engines:
            if names.count(e.name) > 1:
                raise ValueError(f"two dancers are called {e.name!r}: every name is its own")
            if e.graph.frame_time != lead.graph.frame_time:
                raise ValueError(
                    f"dancer {e.name!r} plays at {1 / e.graph.frame_time:g} fps and "
                    f"{lead.name!r} at {1 / lead.graph.frame_time:g}: an ensemble keeps one "
                    "rate (build the graphs from databases at one --fps)"
                )
            if e.stage != lead.stage:
                raise ValueError(f"dancer {e.name!r} is on another stage {e.stage}")
            if [int(p) for p in e.graph.clip_motion(0).parents] != skeleton:
                raise ValueError(
                    f"dancer {e.name!r} has another skeleton than {lead.name!r}: an ensemble's "
                    "dancers share one"
                )
        given = list(colours or [])
        if len(given) > len(engines):
            raise ValueError(f"{len(given)} colours for {len(engines)} dancers")
        given += [None] * (len(engines) - len(given))
        self.dancers: tuple[DancerInfo, ...] = tuple(
            DancerInfo(e.name, c or DANCER_COLOURS[i % len(DANCER_COLOURS)])
            for i, (e, c) in enumerate(zip(engines, given, strict=True))
        )
        """Each dancer's name and colour, in the order they decide."""
        self.engines: tuple[Engine, ...] = tuple(engines)
        self._commitments = _core.Commitments(len(engines))
        for i, e in enumerate(engines):
            e.join(self._commitments, i)
            e.feeds_clock = i == 0
        lead.on_gesture = self._apply_gesture
        super().__init__()
        self._last = self._compose()

    @classmethod
    def create(
        cls,
        graph: MotionGraph,
        dancers: int = 1,
        *,
        seed: int = 0,
        stage: tuple[float, float] | None = None,
        names: Sequence[str] | None = None,
        colours: Sequence[tuple[int, int, int] | None] | None = None,
        start: Sequence[tuple[float, float, float]] | None = None,
        **engine: Any,
    ) -> Ensemble:
        """``dancers`` dancers on one ``graph`` (seeds ``seed``, ``seed + 1``, ...), named
        and placed by default as `dancer_names` and `starts` say; ``engine`` goes to every
        `Engine`."""
        if not 1 <= dancers <= _core.MAX_DANCERS:
            # Before any engine is made: a million would take minutes and gigabytes to refuse.
            raise ValueError(f"an ensemble has 1 to {_core.MAX_DANCERS} dancers, not {dancers}")
        size = _core.DEFAULT_STAGE if stage is None else stage
        names = list(names or dancer_names(dancers))
        where = list(start or starts(dancers, size))
        if len(names) != dancers or len(where) != dancers:
            raise ValueError(
                f"{len(names)} names and {len(where)} starts for {dancers} dancers: one each"
            )
        engines = [
            Engine(graph, seed=seed + i, stage=size, start=where[i], name=names[i], **engine)
            for i in range(dancers)
        ]
        return cls(engines, colours)

    # -- the dancers ----------------------------------------------------------------------

    @property
    def lead(self) -> Engine:
        """The first dancer: it reads the gestures and feeds the clock."""
        return self.engines[0]

    def dancer(self, name: str) -> Engine:
        """The dancer called ``name``, or ValueError naming the dancers."""
        for e in self.engines:
            if e.name == name:
                return e
        known = ", ".join(e.name for e in self.engines)
        raise ValueError(f"no dancer is called {name!r}; the dancers: {known}")

    def addressed(self, name: str | None) -> tuple[Engine, ...]:
        """The dancer called ``name``, or every dancer for None."""
        return self.engines if name is None else (self.dancer(name),)

    @property
    def graph(self) -> MotionGraph:
        """The first dancer's graph (every dancer's has its rate and skeleton)."""
        return self.lead.graph

    @property
    def stage(self) -> tuple[float, float]:
        return self.lead.stage

    @property
    def clock(self) -> BeatClock | None:
        """The beat clock every dancer reads (one, shared)."""
        return self.lead.clock

    @clock.setter
    def clock(self, clock: BeatClock | None) -> None:
        for e in self.engines:
            e.clock = clock

    @property
    def tick(self) -> int:
        return self.lead.tick

    @property
    def paused(self) -> bool:
        """While True, `run` does not advance (the first dancer's flag: a gesture sets it)."""
        return self.lead.paused

    @paused.setter
    def paused(self, value: bool) -> None:
        for e in self.engines:
            e.paused = value

    @property
    def gesture_actions_on(self) -> bool:
        return self.lead.gesture_actions_on

    @gesture_actions_on.setter
    def gesture_actions_on(self, on: bool) -> None:
        self.lead.gesture_actions_on = on

    # -- influences, by name or for all ---------------------------------------------------

    def set_mode(self, name: str, dancer: str | None = None, **params: Any) -> None:
        """Mode ``name`` with ``params`` for ``dancer`` (every dancer for None). A bad mode
        or parameter raises ValueError before any dancer changes."""
        chosen = self.addressed(dancer)
        chosen[0].set_mode(name, **params)
        for e in chosen[1:]:
            e.set_mode(name, **params)

    def set_target(self, target: tuple[float, float] | None, dancer: str | None = None) -> None:
        """The choreographer's point for ``dancer`` (every dancer for None)."""
        for e in self.addressed(dancer):
            e.set_target(target)

    def set_performer(
        self,
        position: tuple[float, float] | None = None,
        velocity: tuple[float, float] | None = None,
        pose: npt.ArrayLike | None = None,
    ) -> None:
        """The performer, for every dancer (`Engine.set_performer`)."""
        for e in self.engines:
            e.set_performer(position, velocity, pose)

    def set_performer_body(
        self,
        names: Sequence[str],
        rest: npt.ArrayLike,
        root: int = 0,
        window: float = _core.DEFAULT_QUALITY_WINDOW,
    ) -> None:
        for e in self.engines:
            e.set_performer_body(names, rest, root, window)

    def set_gestures(
        self,
        recordings: Sequence[GestureRecording] | None,
        actions: Mapping[str, GestureAction | str] | None = None,
        refractory: float = _core.GESTURE_REFRACTORY,
    ) -> None:
        """Gestures, read once (on the first dancer); their actions apply to every dancer."""
        self.lead.set_gestures(recordings, actions, refractory)

    def map_gesture(self, name: str, action: GestureAction | str | None) -> None:
        self.lead.map_gesture(name, action)

    def _apply_gesture(self, action: GestureAction, pose: npt.NDArray[np.float32]) -> None:
        for e in self.engines:
            e.apply_gesture(action, pose)

    def tap(self) -> None:
        self.lead.tap()

    def cue(self) -> None:
        self.lead.cue()

    def warn(self, note: str) -> None:
        self.lead.warn(note)

    # -- running --------------------------------------------------------------------------

    @property
    def _single(self) -> bool:
        """One dancer: the ensemble is its engine (stepping it directly reaches the
        ensemble's subscribers, and its batches stay native)."""
        return len(self.engines) == 1

    def subscribe(self, callback: Callable[[TickSnapshot], object]) -> Subscription:
        """Call ``callback(snapshot)`` after every tick (the first dancer's, the others in
        `TickSnapshot.others`); a subscriber that raises is reported and unsubscribed."""
        if self._single:
            return self.lead.subscribe(callback)
        return super().subscribe(callback)

    def while_paused(self, callback: Callable[[], object]) -> Subscription:
        """Call ``callback()`` every few milliseconds while `run` is paused."""
        if self._single:
            return self.lead.while_paused(callback)
        return super().while_paused(callback)

    @property
    def snapshot(self) -> TickSnapshot:
        """The latest tick."""
        return self.lead.snapshot if self._single else self._last

    def step(self, n: int = 1) -> TickSnapshot:
        """Advance every dancer ``n`` ticks, in order each tick; returns the last snapshot."""
        if n < 0:
            raise ValueError(f"cannot step a negative number of ticks ({n})")
        if self._single:
            return self.lead.step(n)
        for _ in range(n):
            for e in self.engines:
                e.step(1)
            self._last = self._compose()
            self._notify(self._last)
        return self._last

    def refresh(self) -> TickSnapshot:
        if self._single:
            return self.lead.refresh()
        for e in self.engines:
            e.refresh()
        self._last = self._compose()
        return self._last

    def _compose(self) -> TickSnapshot:
        snaps = [e.snapshot for e in self.engines]
        if len(snaps) == 1:
            return snaps[0]
        return snaps[0].with_others(tuple(snaps[1:]))

    def _tick_seconds(self) -> float:
        return self.graph.frame_time

    def _is_paused(self) -> bool:
        return self.paused

    def paused_for(self, seconds: float) -> None:
        if self._single:
            self.lead.paused_for(seconds)
            return
        for e in self.engines:
            # The gesture clock goes on for every dancer (only the first reads gestures).
            e.paused_for(seconds)
        self._call_idle()
