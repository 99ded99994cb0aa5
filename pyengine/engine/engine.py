"""The engine: the virtual dancer walking a motion graph under its three influences.

`Engine` drives the native fixed-timestep simulation (`pyengine._core.Sim`, one tick per frame
of the graph), sets the mode, the performer and the target, and publishes an immutable
`TickSnapshot` per tick to its subscribers. Real time is kept here, outside the simulation:
`Engine.run` paces ticks with an integer-nanosecond accumulator, caps catch-up after a stall,
and exposes the interpolation fraction between ticks (`Engine.alpha`) for renderers.

A plugin mode's ``choose`` runs on a worker thread under a time budget (`plugin_budget`): a
call that is late, raises (anything, `SystemExit` included) or returns something that is not
a candidate index with finite scores never stalls or ends the show. A late call is answered
by the built-in random walk for that decision; a failing plugin is replaced by it.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import numbers
import queue
import random
import threading
import time
import traceback
import warnings
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from pyengine import _core
from pyengine._core import Sim
from pyengine.engine import modes as _modes
from pyengine.engine.gestures import GestureAction, GestureRecording, parse_action, pointed_at
from pyengine.library.graph import MotionGraph, as_graph
from pyengine.music.clock import BeatClock, ClockError
from pyengine.records import (
    Answer,
    Decision,
    GestureEvent,
    PerformerState,
    Qualities,
    RecognisedStyle,
    TickSnapshot,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator, Sequence

    import numpy.typing as npt

__all__ = ["Decision", "Engine", "PerformerState", "Subscription", "TickSnapshot"]

DEFAULT_PLUGIN_BUDGET = 0.005
"""Seconds a plugin's ``choose`` may take for one decision (a tick is ~8 to 33 ms): beyond it
the engine decides without the plugin, so the show keeps real time."""
_CLOCK_BATCH = 0.05
"""Seconds of ticks the engine steps between two readings of its beat clock."""


class _Late(Exception):
    """A plugin's decision that did not come within its budget."""


class _Worker:
    """One daemon thread that runs plugin calls: a call that never returns cannot keep the
    process from exiting (a `ThreadPoolExecutor` joins its threads at exit)."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[
            tuple[concurrent.futures.Future[object], Callable[[], object]]
        ] = queue.SimpleQueue()
        threading.Thread(target=self._run, name="duet-plugin", daemon=True).start()

    def submit(self, job: Callable[[], object]) -> concurrent.futures.Future[object]:
        fut: concurrent.futures.Future[object] = concurrent.futures.Future()
        self._jobs.put((fut, job))
        return fut

    def _run(self) -> None:
        while True:
            fut, job = self._jobs.get()
            try:
                fut.set_result(job())
            except BaseException as e:  # handed to the engine thread, which decides
                fut.set_exception(e)


def _checked_choice(out: object, n: int) -> tuple[int, list[float]]:
    """A plugin's answer as ``(index, scores)`` of the types the core takes, or ValueError
    saying what is wrong with it: nothing is coerced (``"0"``, ``0.9`` and ``True`` are errors,
    not choices). The index's range and the scores' count and finiteness are the core's to
    check (`Sim.choose`), once."""
    raw: object = None
    idx = out
    if isinstance(out, tuple) and len(out) == 2:
        idx, raw = out
    if isinstance(idx, bool) or not isinstance(idx, numbers.Integral):
        raise ValueError(f"returned {idx!r} as its choice; a candidate index (int) is needed")
    if raw is None:
        return int(idx), [0.0] * n
    if isinstance(raw, (str, bytes)) or not hasattr(raw, "__iter__"):
        raise ValueError(f"returned {raw!r} as its scores; one number per candidate is needed")
    scores = []
    for k, v in enumerate(raw):
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ValueError(f"score {k} is {v!r}; scores are numbers")
        scores.append(float(v))
    return int(idx), scores


def _numbers(what: str, params: Mapping[str, Any]) -> list[tuple[str, float]]:
    """Native mode parameters as the core takes them; a value that is not a real number (a
    bool, a string) is refused, never coerced."""
    given = []
    for key, value in params.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{what}: {key} = {value!r} is not a number")
        given.append((str(key), float(value)))
    return given


def _keep_clear(name: str, keep: object) -> list[tuple[str, float]] | None:
    """A plugin's ``keep_clear`` as the external mode takes it: None for no slide, the avoid
    mode's parameters (an empty list for its defaults) for one."""
    if keep is None or keep is False:
        return None
    if keep is True:
        return []
    if isinstance(keep, Mapping):
        return _numbers(f"mode {name!r}: keep_clear", keep)
    raise ValueError(
        f"mode {name!r}: keep_clear is True, False or a mapping of the avoid mode's "
        f"parameters, not {keep!r}"
    )


def _frozen(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


class _Publisher(Protocol):
    def _drop(self, sub: Subscription) -> None: ...


class Subscription:
    """Returned by `Engine.subscribe` and `Engine.while_paused` (and an ensemble's); call
    `unsubscribe` (or use it as a context manager)."""

    def __init__(self, engine: _Publisher, callback: Callable[..., object]) -> None:
        self._engine = engine
        self.callback = callback
        self._linked: list[Subscription] = []

    def link(self, other: Subscription) -> Subscription:
        """Unsubscribe ``other`` too when this one is (one handle for a source's two)."""
        self._linked.append(other)
        return self

    def unsubscribe(self) -> None:
        """Stop receiving ticks (idempotent)."""
        self._engine._drop(self)
        for other in self._linked:
            other.unsubscribe()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.unsubscribe()


class Paced:
    """What an engine and an ensemble share: their subscribers, and the real-time loop (ticks
    paced by an integer-nanosecond accumulator, nothing owed while paused)."""

    alpha = 0.0
    """Fraction of a tick elapsed since the last one (for renderers), set by `run`."""

    def __init__(self) -> None:
        self._subscribers: list[Subscription] = []
        self._idle: list[Subscription] = []
        self._pauses: list[Callable[[float], object]] = []
        self.waker: threading.Event | None = None
        """Set, it ends `run`'s wait for the next tick at once (a request came in: it is
        answered now, not at the next tick); None, `run` just sleeps."""

    def _nap(self, seconds: float) -> None:
        """Wait up to ``seconds`` for the next tick, or until the waker is set."""
        if self.waker is None:
            time.sleep(seconds)
        else:
            self.waker.wait(seconds)
            self.waker.clear()

    def subscribe(self, callback: Callable[[TickSnapshot], object]) -> Subscription:
        """Call ``callback(snapshot)`` after every tick; returns a handle to unsubscribe.

        A subscriber that raises is reported and unsubscribed; the show goes on."""
        sub = Subscription(self, callback)
        self._subscribers.append(sub)
        return sub

    def while_paused(self, callback: Callable[[], object]) -> Subscription:
        """Call ``callback()`` every few milliseconds while `run` is paused (a performer
        source keeps feeding poses, so a gesture can resume the show); returns a handle to
        unsubscribe."""
        sub = Subscription(self, callback)
        self._idle.append(sub)
        return sub

    def observe_pauses(self, callback: Callable[[float], object]) -> None:
        """Call ``callback(seconds)`` whenever `run` lets ``seconds`` go by paused, before
        the paused sources are (a show log: the time paused is an input of the gestures'
        clock)."""
        self._pauses.append(callback)

    def _drop(self, sub: Subscription) -> None:
        self._subscribers = [s for s in self._subscribers if s is not sub]
        self._idle = [s for s in self._idle if s is not sub]

    def warn(self, note: str) -> None:
        """Show ``note`` to the operator in the next snapshots."""
        raise NotImplementedError

    def _notify(self, snap: TickSnapshot) -> None:
        """Hand ``snap`` to every subscriber; one that raises is dropped, loudly."""
        for sub in list(self._subscribers):
            try:
                sub.callback(snap)
            except Exception as e:  # a broken frontend must not stop the dancers
                note = f"subscriber {sub.callback!r} raised {e!r}; unsubscribed"
                self.warn(note)
                warnings.warn(note, RuntimeWarning, stacklevel=3)
                sub.unsubscribe()

    def _call_idle(self) -> None:
        """Call every paused source; one that raises is dropped, loudly."""
        for sub in list(self._idle):
            try:
                sub.callback()
            except Exception as e:  # a broken source must not stop the show
                note = f"{sub.callback!r} raised {e!r} while paused; dropped"
                self.warn(note)
                warnings.warn(note, RuntimeWarning, stacklevel=4)
                sub.unsubscribe()

    def step(self, n: int = 1) -> TickSnapshot:
        raise NotImplementedError

    @property
    def snapshot(self) -> TickSnapshot:
        """The latest tick."""
        raise NotImplementedError

    def refresh(self) -> TickSnapshot:
        """The latest tick's snapshot made again with what has changed since (a mode, a
        target, a note), without stepping or telling subscribers: what a paused show
        shows."""
        raise NotImplementedError

    def _tick_seconds(self) -> float:
        raise NotImplementedError

    def _is_paused(self) -> bool:
        raise NotImplementedError

    def paused_for(self, seconds: float) -> None:
        """``seconds`` went by paused: the paused sources feed poses (`while_paused`)."""
        raise NotImplementedError

    def run(
        self,
        seconds: float | None = None,
        realtime: bool = True,
        max_catch_up: int = 5,
        should_stop: Callable[[], bool] | None = None,
    ) -> TickSnapshot:
        """Run for ``seconds`` of simulated time (forever if None, until ``should_stop()``
        or Ctrl-C; ``should_stop`` is called at every wake-up, a place to poll controls).
        While `paused` the clock stands still. Real time is kept by an integer-nanosecond
        accumulator: after a stall at most ``max_catch_up`` ticks are replayed at once and the
        rest of the debt is dropped, so the dancer never races. ``realtime=False`` runs as fast
        as it can."""
        dt_ns = round(self._tick_seconds() * 1e9)
        total = None if seconds is None else round(seconds / self._tick_seconds())
        ticks = 0
        acc = 0
        last = time.perf_counter_ns()
        while total is None or ticks < total:
            if should_stop is not None and should_stop():
                break
            if self._is_paused():
                # Time stands still: no debt builds up, the loop keeps polling (and the
                # performer's gestures keep being read, on a clock that goes on).
                self._nap(0.005)
                now = time.perf_counter_ns()
                seconds = (now - last) / 1e9
                for observe in self._pauses:
                    observe(seconds)
                self.paused_for(seconds)
                last = now
                acc = 0
                continue
            if not realtime:
                n = 1024 if total is None else min(1024, total - ticks)
                self.step(n)
                ticks += n
                continue
            now = time.perf_counter_ns()
            acc += now - last
            last = now
            due = acc // dt_ns
            if due > max_catch_up:
                acc -= (due - max_catch_up) * dt_ns
                due = max_catch_up
            if total is not None:
                due = min(due, total - ticks)
            for _ in range(due):
                self.step(1)
            ticks += due
            acc -= due * dt_ns
            self.alpha = acc / dt_ns
            if due == 0:
                self._nap(max(0.0, (dt_ns - acc) / 1e9 * 0.9))
        return self.snapshot


class Engine(Paced):
    """A virtual dancer on ``graph``.

    ``stage`` is ``(width, depth)`` in meters centred at the origin (default: the core's,
    `pyengine._core.DEFAULT_STAGE`); ``start`` places the root at ``(x, z, heading)``. The same
    graph, seed and inputs give bit-identical ticks (with plugins too, while they answer within
    ``plugin_budget`` seconds; None gives them all the time they take). ``foot_lock`` says
    where planted feet are held (one of `pyengine._core.FOOT_LOCK_MODES`, the first the
    default: in blends).
    """

    def __init__(
        self,
        graph: _core.MotionGraph,
        seed: int = 0,
        stage: tuple[float, float] | None = None,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        plugin_budget: float | None = DEFAULT_PLUGIN_BUDGET,
        foot_lock: str = _core.FOOT_LOCK_MODES[0],
        clock: BeatClock | None = None,
        warp_band: float = _core.PHASE_LOCK["band"],
        name: str = "dancer",
    ) -> None:
        if plugin_budget is not None and not (
            math.isfinite(plugin_budget) and 0 < plugin_budget <= 1.0
        ):
            raise ValueError(f"plugin_budget = {plugin_budget} s is outside 0 to 1 s")
        self.plugin_budget = plugin_budget
        """Seconds a plugin may take per decision; None calls it inline with no limit (an
        offline run that must be reproducible whatever the machine's load)."""
        self.plugin_late = 0
        """Decisions a plugin did not make in time (the random walk made them)."""
        self._worker: _Worker | None = None
        self._late_call: concurrent.futures.Future[object] | None = None
        self.graph: MotionGraph = as_graph(graph)
        self.seed = seed
        self.name = name
        """The dancer's name (`TickSnapshot.dancer`)."""
        self._among: tuple[_core.Commitments, int] | None = None
        self.on_gesture: Callable[[GestureAction, npt.NDArray[np.float32]], None] | None = None
        """Who applies a recognised gesture's action (an ensemble, to every dancer); None:
        this engine (`apply_gesture`)."""
        self.feeds_clock = True
        """Whether the performer's poses go to the beat clock too (one dancer of an ensemble
        sharing a clock feeds it, so it sees each pose once)."""
        self.paused = False
        """While True, `run` does not advance (and no debt builds up); `step` still does."""
        size = _core.DEFAULT_STAGE if stage is None else stage
        whole = not isinstance(seed, bool) and isinstance(seed, numbers.Integral)
        if not whole or not 0 <= int(seed) < 2**64:
            raise ValueError(f"the seed is a whole number from 0 to 2**64 - 1, not {seed!r}")
        seed = self.seed = int(seed)
        self._sim = Sim(graph, seed, (float(size[0]), float(size[1])), start)
        self._sim.foot_lock = foot_lock
        self._sim.warp_band = warp_band
        self._clock = clock
        self._clock_batch = max(1, round(_CLOCK_BATCH / graph.frame_time))
        self.stage: tuple[float, float] = self._sim.stage
        """The stage ``(width, depth)``, meters."""
        self._rng = random.Random(seed)
        super().__init__()
        self._mode: str = self._sim.mode  # the core's starting mode
        self._params: dict[str, Any] = {}
        self._plugin: _modes.Mode | None = None
        # The avoid mode's parameters the plugin keeps clear with (None: it does not).
        self._keep_clear: list[tuple[str, float]] | None = None
        self._note: str | None = None
        self._performer_pose: npt.NDArray[np.float32] | None = None
        self._has_body = False
        self._performer_qualities: Qualities | None = None
        self._target: tuple[float, float] | None = None
        self._prev_root: tuple[tuple[float, float, float], int] | None = None
        self._vel = (0.0, 0.0, 0.0)
        self._clips = graph.clip_names
        self._edge_clip = graph.edge_table()
        self._nodes = graph.nodes()
        self._clip_of_edge: dict[int, str] = {}
        self._decision: tuple[int, Decision | None] = (-1, None)
        self._params_view: tuple[dict[str, Any], Mapping[str, Any]] = ({}, MappingProxyType({}))
        self._gesture: GestureEvent | None = None
        self._gesture_actions: dict[str, GestureAction] = {}
        self._gestures_set = False
        self._gesture_names: frozenset[str] = frozenset()
        self.gesture_actions_on = True
        """Whether recognised gestures apply their actions (they are reported either way)."""
        self._paused_seconds = 0.0
        self._last: TickSnapshot = self._snapshot()

    # -- influences ---------------------------------------------------------------------

    @property
    def mode(self) -> str:
        """The active mode's name."""
        return self._mode

    @property
    def mode_params(self) -> Mapping[str, Any]:
        """The active mode's parameters."""
        return MappingProxyType(dict(self._params))

    @property
    def target(self) -> tuple[float, float] | None:
        """The choreographer's target, if one is set."""
        return self._target

    @property
    def clock(self) -> BeatClock | None:
        """The beat clock read at every tick (`pyengine.music.clock`), or None."""
        return self._clock

    @clock.setter
    def clock(self, clock: BeatClock | None) -> None:
        self._clock = clock

    @property
    def warp_band(self) -> float:
        """The phase lock's band: in a measure-synchronous graph with a confident clock the
        playback rate stays within ``1 ± warp_band`` (the core's default, ±12%)."""
        return self._sim.warp_band

    @warp_band.setter
    def warp_band(self, band: float) -> None:
        self._sim.warp_band = float(band)

    def tap(self) -> None:
        """The operator tapped a downbeat now (the clock must take taps)."""
        self._require_clock().tap(self._sim.time)

    def cue(self) -> None:
        """Put the clock's downbeat on now."""
        self._require_clock().cue(self._sim.time)

    def _require_clock(self) -> BeatClock:
        if self._clock is None:
            raise ClockError("the show has no beat clock (start it with --clock)")
        return self._clock

    @property
    def tick(self) -> int:
        """Ticks simulated so far (as of the latest snapshot: safe to read from another thread
        while the engine steps, when the native simulation is busy without the GIL)."""
        return self._last.tick

    def set_mode(self, name: str, **params: Any) -> None:
        """Switch to mode ``name`` (built in or plugin) with ``params``; the current move
        finishes and the new mode takes the next decision, so the motion never jumps.

        Built-in parameters are checked by the core against their ranges
        (`pyengine.engine.modes.BUILTIN`); a bad one raises ValueError and changes nothing. A plugin
        with a ``keep_clear`` attribute (``True``, or a mapping of the ``avoid`` mode's
        parameters; on its class or set by its ``__init__``) slides out of other bodies' way
        as the built-in modes do."""
        native = _modes.BUILTIN.get(name)
        if native is not None:
            self._sim.set_mode(name, _numbers(f"mode {name!r}", params))
            integer = {p.name for p in native.params if p.integer}
            full: dict[str, Any] = {
                k: int(v) if k in integer else v for k, v in self._sim.mode_params()
            }
            self._plugin, self._keep_clear = None, None
        else:
            cls = _modes.plugin(name)
            if cls is None:
                known = ", ".join(_modes.available_modes())
                raise ValueError(f"unknown mode {name!r}; available: {known}")
            try:
                plugin = cls(**params)
                # Read from the instance: its __init__ may set it from the mode's parameters.
                keep = getattr(plugin, "keep_clear", None)
            except (Exception, SystemExit) as e:  # a plugin may fail in any way
                detail = "".join(traceback.format_exception_only(type(e), e)).strip()
                raise ValueError(f"mode {name!r} could not start: {detail}") from e
            keep_clear = _keep_clear(name, keep)
            try:
                # The core checks the values against the avoid mode's table; a refusal changes
                # nothing.
                self._sim.set_mode("external", keep_clear)
            except ValueError as e:
                raise ValueError(f"mode {name!r}: {e}") from None
            self._plugin, self._keep_clear = plugin, keep_clear
            full = dict(params)
        self._mode, self._params, self._note = name, full, None

    def set_performer(
        self,
        position: tuple[float, float] | None = None,
        velocity: tuple[float, float] | None = None,
        pose: npt.ArrayLike | None = None,
    ) -> None:
        """The performer's floor position ``(x, z)`` (or a whole pose (J, 3), whose first
        joint is the root), measured now. Without ``velocity`` the core estimates it from the
        previous update. ``set_performer()`` with nothing forgets the performer."""
        if position is None and pose is None:
            self._sim.clear_performer()
            self._performer_pose = None
            self._performer_qualities = None
            self._sim.set_performer_qualities(None)
            return
        frozen = None
        if pose is not None:
            arr = np.asarray(pose, dtype=np.float32)
            if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
                raise ValueError(f"a performer pose is (J, 3) positions, got shape {arr.shape}")
            frozen = _frozen(arr)
            if position is None:
                position = (float(arr[0, 0]), float(arr[0, 2]))
        assert position is not None
        v = None if velocity is None else (float(velocity[0]), float(velocity[1]))
        self._sim.observe_performer(float(position[0]), float(position[1]), v)
        self._performer_pose = frozen
        if frozen is not None and self._has_body and np.isfinite(frozen).all():
            # (A pose with a NaN, a marker lost for a frame, is skipped: the body stays.)
            try:
                q = self._sim.observe_performer_pose(frozen)
            except ValueError:
                # A pose of another skeleton: no qualities until the body is set again.
                self._sim.set_performer_body(None)
                self._has_body, q = False, None
            self._performer_qualities = None if q is None else _qualities(q)
            self._spot_gesture(frozen)
        if frozen is not None and self._clock is not None and self.feeds_clock:
            # A clock that reads the performer's motion (the others ignore it).
            self._clock.observe(self._sim.time, frozen)

    def set_performer_body(
        self,
        names: Sequence[str],
        rest: npt.ArrayLike,
        root: int = 0,
        window: float = _core.DEFAULT_QUALITY_WINDOW,
    ) -> None:
        """The performer's skeleton: joint ``names`` and ``rest`` positions (J, 3) in the
        order of the poses `set_performer` will get, its pelvis ``root``; from then on each
        pose's qualities of movement, smoothed over ``window`` seconds, are in the snapshot
        (`PerformerState.qualities`) and the plugins' `Context`, its front gives the facing
        relation (`PerformerState.facing`) and its phrases are what `echo` answers."""
        self._sim.set_performer_body(
            list(names), np.asarray(rest, dtype=np.float32), int(root), float(window)
        )
        self._has_body, self._performer_qualities = True, None
        if self._gestures_set and not self._sim.reads_gestures:
            self._note = (
                "gestures cannot be read: the performer's skeleton names no head, hands and feet"
            )

    def set_gestures(
        self,
        recordings: Sequence[GestureRecording] | None,
        actions: Mapping[str, GestureAction | str] | None = None,
        refractory: float = _core.GESTURE_REFRACTORY,
    ) -> None:
        """Read the performer's poses for the gestures of ``recordings`` (None for none),
        none within ``refractory`` seconds of another, each applying its action from
        ``actions`` (by gesture name; texts as `pyengine.engine.gestures.parse_action` reads them).
        The performer's body must be set (`set_performer_body`) for gestures to be read; a
        recognised gesture is in every later snapshot (`TickSnapshot.gesture`)."""
        templates = None if recordings is None else [r.template() for r in recordings]
        names = frozenset(() if recordings is None else (r.name for r in recordings))
        parsed = {k: self._checked_action(k, v, names) for k, v in (actions or {}).items()}
        self._sim.set_gestures(templates, float(refractory))
        self._gesture_actions = parsed
        self._gesture_names = names
        self._gestures_set = bool(templates)

    def map_gesture(self, name: str, action: GestureAction | str | None) -> None:
        """Make gesture ``name`` (one of the recordings') do ``action`` (None: only report
        it); ValueError, changing nothing, for an unknown gesture or an action that could not
        be done (an unknown mode, a parameter out of its range)."""
        if action is None:
            if name not in self._gesture_names:
                raise ValueError(self._unknown_gesture(name))
            self._gesture_actions.pop(name, None)
        else:
            self._gesture_actions[name] = self._checked_action(name, action, self._gesture_names)

    def _unknown_gesture(self, name: str) -> str:
        known = ", ".join(sorted(self._gesture_names)) or "none: no gestures are set"
        return f"no gesture is called {name[:40]!r}; the gestures: {known}"

    def _checked_action(
        self, name: str, action: GestureAction | str, names: frozenset[str]
    ) -> GestureAction:
        """``action`` parsed and checked as far as can be before it fires: the gesture is
        known, a mode exists, its parameters are finite and in their ranges."""
        if name not in names:
            raise ValueError(self._unknown_gesture(name))
        a = action if isinstance(action, GestureAction) else parse_action(action)
        for key, value in a.params.items():
            if not math.isfinite(value):
                raise ValueError(f"gesture {name}: {a}: {key} = {value} is not finite")
        if a.kind == "mode":
            assert a.mode is not None
            if a.mode in _modes.BUILTIN:
                _core.check_mode(a.mode, _numbers(f"gesture {name}", a.params))
            elif _modes.plugin(a.mode) is None:
                known = ", ".join(_modes.available_modes())
                raise ValueError(f"gesture {name}: unknown mode {a.mode!r}; available: {known}")
        return a

    @property
    def gesture_actions(self) -> Mapping[str, GestureAction]:
        """What each gesture does, by name."""
        return MappingProxyType(dict(self._gesture_actions))

    def _gesture_clock(self) -> float:
        """Seconds on the clock gestures are read on: the simulation's, plus the time spent
        paused (gestures go on being read while the show stands still)."""
        return self._sim.time + self._paused_seconds

    def _spot_gesture(self, pose: npt.NDArray[np.float32]) -> None:
        if not self._sim.reads_gestures:
            return
        d = self._sim.observe_gesture(self._gesture_clock(), pose)
        if d is None:
            return
        action = self._gesture_actions.get(d["name"]) if self.gesture_actions_on else None
        error = None
        if action is not None:
            try:
                (self.on_gesture or self.apply_gesture)(action, pose)
            except (ValueError, TypeError) as e:
                error = f"{type(e).__name__}: {e}"
                self._note = f"gesture {d['name']}: {action} failed: {error}"
        number = 1 if self._gesture is None else self._gesture.number + 1
        self._gesture = GestureEvent(
            name=d["name"],
            confidence=float(d["confidence"]),
            time=self._sim.time,
            number=number,
            seconds=float(d["end"] - d["start"]),
            action=None if action is None else str(action),
            error=error,
        )

    def apply_gesture(self, action: GestureAction, pose: npt.NDArray[np.float32]) -> None:
        """Do what ``action`` says, the performer in ``pose`` (their pointing, their place);
        ValueError if it cannot be done."""
        match action.kind:
            case "mode":
                assert action.mode is not None
                self.set_mode(action.mode, **action.params)
            case "param":
                self.set_mode(self._mode, **{**self._params, **action.params})
            case "target":
                if action.target == "clear":
                    self.set_target(None)
                elif action.target == "performer":
                    self.set_target(self._on_stage(float(pose[0, 0]), float(pose[0, 2])))
                else:
                    marks = self._sim.performer_landmarks
                    if marks is None:
                        raise ValueError("the performer's skeleton names no head and hands")
                    at = pointed_at(pose, marks[1], (marks[2], marks[3]), marks[0])
                    if at is None:
                        raise ValueError("the performer points at no place on the floor")
                    self.set_target(self._on_stage(*at))
            case "pause":
                self.paused = True
            case "resume":
                self.paused = False

    def _on_stage(self, x: float, z: float) -> tuple[float, float]:
        """The nearest point of the stage (a performer in the wings, pointing past the edge:
        a target there could not be reached, and the core refuses it)."""
        w, d = self.stage
        return (min(max(x, -w / 2), w / 2), min(max(z, -d / 2), d / 2))

    def warn(self, note: str) -> None:
        """Show ``note`` to the operator in the next snapshots (a failed request, a plugin)."""
        self._note = note

    def set_target(self, target: tuple[float, float] | None) -> None:
        """The choreographer's target on the stage, ``(x, z)`` meters (None to clear)."""
        t = None if target is None else (float(target[0]), float(target[1]))
        self._sim.set_target(t)  # the core refuses what it cannot use; nothing is kept then
        self._target = t

    def join(self, commitments: _core.Commitments, index: int) -> None:
        """Dance as number ``index`` of an ensemble whose moves are in ``commitments``: keep
        clear of the others' as they are when deciding, leave this one's there."""
        if not 0 <= index < len(commitments):
            raise ValueError(f"dancer {index} is not one of the ensemble's {len(commitments)}")
        self._among = (commitments, index)
        commitments.update(index, self._sim)

    # -- running --------------------------------------------------------------------------

    @property
    def snapshot(self) -> TickSnapshot:
        """The latest tick."""
        return self._last

    def refresh(self) -> TickSnapshot:
        self._last = self._snapshot()
        return self._last

    def step(self, n: int = 1) -> TickSnapshot:
        """Advance ``n`` ticks; returns the last snapshot."""
        if n < 0:
            raise ValueError(f"cannot step a negative number of ticks ({n})")
        left = n
        while left > 0:
            # Without subscribers native steps run in one batch; snapshots cost copies. The
            # core runs the clock's reading forward at its tempo, a batch at most _CLOCK_BATCH.
            batch = left if not self._subscribers else 1
            if self._clock is not None:
                batch = min(batch, self._clock_batch)
                self._feed_clock()
            done, pending = self._sim.step(batch, self._among)
            left -= done
            if pending:
                self._decide_in_python()
                left -= 1
            if self._subscribers:
                self._publish()
        self._last = self._snapshot()
        return self._last

    def _tick_seconds(self) -> float:
        return self.graph.frame_time

    def _is_paused(self) -> bool:
        return self.paused

    def paused_for(self, seconds: float) -> None:
        self._paused_seconds += seconds
        self._call_idle()

    # -- internals ------------------------------------------------------------------------

    def _context(self) -> _modes.Context:
        snap = self._last
        perf = snap.performer
        return _modes.Context(
            time=self._sim.time,
            tick=self._sim.tick,
            stage=self.stage,
            dancer=(snap.root[0], snap.root[2], snap.heading),
            performer=None if perf is None else perf.position,
            performer_velocity=None if perf is None else perf.velocity,
            performer_stale=bool(perf and perf.stale),
            target=snap.target,
            beat=snap.measure_phase,
            params=MappingProxyType(dict(self._params)),
            rng=self._rng,
            clock=snap.clock,
            performer_qualities=None if perf is None else perf.qualities,
            performer_history=()
            if perf is None
            else tuple((t, _qualities(q)) for t, q in self._sim.performer_history(_modes.HISTORY)),
            facing=snap.facing,
            performer_facing=None if perf is None else perf.facing,
            others_at=None if self._among is None else self._others_at,
        )

    def _others_at(self, ahead: float) -> tuple[tuple[float, float, float], ...]:
        """Where the ensemble's other dancers are committed to be ``ahead`` seconds on."""
        assert self._among is not None
        board, me = self._among
        at = self._sim.time + ahead
        found = (board.at(k, at) for k in range(len(board)) if k != me)
        return tuple(w for w in found if w is not None)

    def _call_plugin(self, cands: list[_modes.Candidate], ctx: _modes.Context) -> object:
        plugin = self._plugin
        assert plugin is not None
        budget = self.plugin_budget
        if budget is None:
            return plugin.choose(cands, ctx)
        if self._late_call is not None and not self._late_call.done():
            raise _Late("is still busy with a late decision")
        if self._worker is None:
            self._worker = _Worker()
        call = self._worker.submit(lambda: plugin.choose(cands, ctx))
        try:
            return call.result(timeout=budget)
        except concurrent.futures.TimeoutError:
            self._late_call = call  # its answer, when it comes, is dropped
            raise _Late(f"took over its budget of {budget * 1000:g} ms") from None

    def _decide_in_python(self) -> None:
        raw = self._sim.candidates()
        cands = [
            _modes.Candidate(i, int(e), _frozen(path), _EdgeAnnotations(self.graph, int(e)))
            for i, (e, path) in enumerate(raw)
        ]
        self._last = self._snapshot()
        try:
            idx, scores = _checked_choice(self._call_plugin(cands, self._context()), len(cands))
            self._sim.choose(idx, scores, self._mode, "plugin")
            self._committed()
        except _Late as e:
            # This decision only: the plugin stays, the dancer does not wait for it.
            self.plugin_late += 1
            self._note = f"mode {self._mode!r} {e}; the random walk decided"
            warnings.warn(self._note, RuntimeWarning, stacklevel=3)
            self._sim.choose_fallback(self._mode, f"{self._mode} late")
            self._committed()
        except (Exception, SystemExit) as e:  # a plugin may fail in any way: keep dancing
            failed = self._mode
            detail = "".join(traceback.format_exception_only(type(e), e)).strip()
            # A plugin that kept clear is followed by the mode that keeps clear the same way:
            # a show must not lose its safety net with its plugin.
            fallback = "random" if self._keep_clear is None else "avoid"
            self._note = f"mode {failed!r} failed ({detail}); fell back to {fallback}"
            warnings.warn(self._note, RuntimeWarning, stacklevel=3)
            self._sim.set_mode(fallback, self._keep_clear)
            params = dict(self._sim.mode_params())
            self._plugin, self._keep_clear = None, None
            self._mode, self._params = fallback, params
            self._sim.step(1, self._among)

    def _committed(self) -> None:
        """A choice made from outside the step: the ensemble sees the new move at once."""
        if self._among is not None:
            self._among[0].update(self._among[1], self._sim)

    def _feed_clock(self) -> None:
        """Hand the core the music the phase lock follows: the clock read now."""
        assert self._clock is not None
        c = self._clock.read(self._sim.time)
        if c is None:
            self._sim.set_music(None)
            return
        period = c.beats_per_measure * 60.0 / c.bpm
        phase = min(max(c.phase, 0.0), 1.0)
        conf = min(max(c.confidence, 0.0), 1.0)
        self._sim.set_music((period, phase, c.time, conf), c.loudness, c.onset_rate)

    def _publish(self) -> None:
        self._last = self._snapshot()
        self._notify(self._last)

    def _snapshot(self) -> TickSnapshot:
        pos, rot, root, heading = self._sim.pose()
        pos.setflags(write=False)
        rot.setflags(write=False)
        t = self._sim.time
        r = (float(root[0]), float(root[1]), float(root[2]))
        # Velocity over the ticks since the last snapshot (several after a batched step).
        tick = self._sim.tick
        prev = self._prev_root
        if prev is not None and tick > prev[1]:
            dt = (tick - prev[1]) * self.graph.frame_time
            vel = tuple((a - b) / dt for a, b in zip(r, prev[0], strict=True))
            self._vel = (float(vel[0]), float(vel[1]), float(vel[2]))
        self._prev_root = (r, tick)
        edge, frame = self._sim.position
        # Records made only when what they hold changes (a snapshot a dancer a tick).
        made = self._sim.decisions
        if made != self._decision[0]:
            d = self._sim.last_decision()
            self._decision = (made, None if d is None else Decision(**d))
        decision = self._decision[1]
        if self._params is not self._params_view[0]:
            self._params_view = (self._params, MappingProxyType(dict(self._params)))
        note = self._note
        perf = None
        known = self._sim.performer()
        facing = self._sim.facing
        answer = self._sim.echo_answer()
        style = self._sim.recognised_style()
        if known is not None:
            perf = PerformerState(
                **known,
                pose=self._performer_pose,
                qualities=self._performer_qualities,
                facing=None if facing is None else facing[1],
            )
            if perf.stale and note is None:
                note = f"performer stale: no update for {perf.age:.1f} s"
        meter = self._sim.meter()
        clip = self._clip_of_edge.get(edge)
        if clip is None:
            clip = self._clip_of_edge[edge] = self._clips[
                int(self._nodes[self._edge_clip[edge, 0], 0])
            ]
        return TickSnapshot.assemble(
            tick=self._sim.tick,
            time=t,
            positions=pos,
            rotations=rot,
            root=r,
            heading=float(heading),
            velocity=self._vel,
            performer=perf,
            target=self._target,
            arrived=self._sim.arrived,
            mode=self._mode,
            mode_params=self._params_view[1],
            decision=decision,
            edge=int(edge),
            frame=int(frame),
            clip=clip,
            measure=None if meter is None else meter["measure"],
            beat=None if meter is None else meter["beat"],
            measure_phase=None if meter is None else meter["phase"],
            note=note,
            clock=None if self._clock is None else self._clock.read(t),
            warp=self._sim.warp,
            phase_locked=self._sim.phase_locked,
            phase_error=self._sim.phase_error,
            facing=None if facing is None else facing[0],
            slide=self._sim.slide,
            off_stage=self._sim.off_stage,
            answer=None if answer is None else Answer(**answer),
            style=None if style is None else RecognisedStyle(*style),
            gesture=self._gesture,
            gestures_on=self._sim.reads_gestures and self.gesture_actions_on,
            gestures_read=self._sim.reads_gestures,
            dancer=self.name,
        )


def _qualities(values: Sequence[float]) -> Qualities:
    """A `Qualities` record from the core's numbers, in its names' order."""
    return Qualities(**dict(zip(_core.QUALITY_NAMES, values, strict=True)))


class _EdgeAnnotations(Mapping[str, Any]):
    """An edge's annotations, read from the graph the first time any is used."""

    def __init__(self, graph: MotionGraph, edge: int) -> None:
        self._graph, self._edge = graph, edge
        self._data: dict[str, Any] | None = None

    def _load(self) -> dict[str, Any]:
        if self._data is None:
            record = self._graph.edge(self._edge)
            self._data = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
        return self._data

    def __getitem__(self, key: str) -> Any:
        return self._load()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __len__(self) -> int:
        return len(self._load())
