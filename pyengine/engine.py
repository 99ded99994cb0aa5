"""The engine: the virtual dancer walking a motion graph under its three influences.

`Engine` drives the native fixed-timestep simulation (`pyengine._core.Sim`, one tick per frame
of the graph), sets the mode, the performer and the target, and publishes an immutable
`TickSnapshot` per tick to its subscribers. Real time is kept here, outside the simulation:
`Engine.run` paces ticks with an integer-nanosecond accumulator, caps catch-up after a stall,
and exposes the interpolation fraction between ticks (`Engine.alpha`) for renderers.
"""

from __future__ import annotations

import random
import time
import traceback
import warnings
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from pyengine import modes as _modes
from pyengine._core import MotionGraph, Sim

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    import numpy.typing as npt


def _frozen(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Decision:
    """A mode's choice at a decision point."""

    tick: int
    mode: str
    candidates: tuple[int, ...]
    """Candidate edges."""
    scores: tuple[float, ...]
    chosen: int
    """Index into ``candidates``."""
    reason: str

    @property
    def edge(self) -> int:
        """The edge chosen."""
        return self.candidates[self.chosen]


@dataclass(frozen=True)
class PerformerState:
    """The performer as the engine knows it."""

    position: tuple[float, float]
    velocity: tuple[float, float]
    age: float
    """Seconds since the last update."""
    stale: bool
    """No update for longer than the avoid rule's ``stale_after``."""
    pose: npt.NDArray[np.float32] | None
    """Global joint positions (J, 3) if a whole pose was given."""


@dataclass(frozen=True)
class TickSnapshot:
    """Everything about one tick, as copies: a subscriber may keep or mutate nothing shared."""

    tick: int
    time: float
    positions: npt.NDArray[np.float32]
    """Dancer's global joint positions (J, 3), meters, on the stage (read-only)."""
    rotations: npt.NDArray[np.float32]
    """Global joint rotations (J, 4) xyzw (read-only)."""
    root: tuple[float, float, float]
    heading: float
    """Yaw of the root's +Z axis, radians."""
    velocity: tuple[float, float, float]
    """Root velocity, m/s."""
    performer: PerformerState | None
    target: tuple[float, float] | None
    arrived: bool
    mode: str
    mode_params: Mapping[str, Any]
    decision: Decision | None
    edge: int
    frame: int
    clip: str
    measure: int | None
    """Measures completed since the start, in a measure-synchronous graph."""
    beat_phase: float | None
    """Position within the current measure, 0..1, in a measure-synchronous graph."""
    note: str | None
    """A warning for the operator (a plugin failed, the performer is stale), else None."""


class Subscription:
    """Returned by `Engine.subscribe`; call `unsubscribe` (or use it as a context manager)."""

    def __init__(self, engine: Engine, callback: Callable[[TickSnapshot], object]) -> None:
        self._engine = engine
        self.callback = callback

    def unsubscribe(self) -> None:
        """Stop receiving ticks (idempotent)."""
        self._engine._subscribers = [s for s in self._engine._subscribers if s is not self]

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.unsubscribe()


class Engine:
    """A virtual dancer on ``graph``.

    ``stage`` is ``(width, depth)`` in meters centred at the origin; ``start`` places the root
    at ``(x, z, heading)``. The same graph, seed and inputs give bit-identical ticks.
    """

    def __init__(
        self,
        graph: MotionGraph,
        seed: int = 0,
        stage: tuple[float, float] = (8.0, 6.0),
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.graph = graph
        self.seed = seed
        self.paused = False
        """While True, `run` does not advance (and no debt builds up); `step` still does."""
        self.stage = (float(stage[0]), float(stage[1]))
        self._sim = Sim(graph, seed, self.stage, start)
        self._rng = random.Random(seed)
        self._subscribers: list[Subscription] = []
        self._mode = "random"
        self._params: dict[str, Any] = {}
        self._plugin: _modes.Mode | None = None
        self._note: str | None = None
        self._performer_pose: npt.NDArray[np.float32] | None = None
        self._perf_prev: tuple[float, float, float] | None = None
        self._perf_vel = (0.0, 0.0)
        self._target: tuple[float, float] | None = None
        self._prev_root: tuple[tuple[float, float, float], int] | None = None
        self._vel = (0.0, 0.0, 0.0)
        self._clips = graph.clip_names
        self._edge_clip = graph.edge_table()
        self._nodes = graph.nodes()
        self._measure = graph.measure_frames
        self.alpha = 0.0
        """Fraction of a tick elapsed since the last one (for renderers), set by `run`."""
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
    def tick(self) -> int:
        """Ticks simulated so far."""
        return int(self._sim.tick)

    def set_mode(self, name: str, **params: Any) -> None:
        """Switch to mode ``name`` (built in or plugin) with ``params``; the current move
        finishes and the new mode takes the next decision, so the motion never jumps."""
        native = _modes.BUILTIN.get(name)
        if native is not None:
            unknown = set(params) - set(native.params)
            if unknown:
                raise ValueError(
                    f"mode {name!r} has no parameter {', '.join(sorted(unknown))}; "
                    f"it takes {', '.join(native.params) or 'none'}"
                )
            full = {**native.params, **params}
            if name == "random":
                self._sim.set_mode_random()
            elif name == "avoid":
                self._sim.set_mode_avoid(
                    float(full["min_distance"]), float(full["horizon"]), float(full["stale_after"])
                )
            else:
                self._sim.set_mode_seek(
                    float(full["radius"]),
                    float(full["lookahead"]),
                    int(full["max_expansions"]),
                    float(full["min_distance"]),
                    float(full["horizon"]),
                    float(full["stale_after"]),
                )
            self._plugin = None
        else:
            cls = _modes.plugin(name)
            if cls is None:
                known = ", ".join(_modes.available_modes())
                raise ValueError(f"unknown mode {name!r}; available: {known}")
            self._plugin = cls(**params)
            self._sim.set_mode_external()
            full = dict(params)
        self._mode, self._params, self._note = name, full, None

    def set_performer(
        self,
        position: tuple[float, float] | None = None,
        velocity: tuple[float, float] | None = None,
        pose: npt.ArrayLike | None = None,
    ) -> None:
        """The performer's floor position ``(x, z)`` (or a whole pose (J, 3), whose first
        joint is the root), measured now. Without ``velocity`` it is estimated from the
        previous update. ``set_performer()`` with nothing forgets the performer."""
        now = self._sim.time
        if position is None and pose is None:
            self._sim.clear_performer()
            self._performer_pose, self._perf_prev = None, None
            self._perf_vel = (0.0, 0.0)
            return
        if pose is not None:
            arr = np.asarray(pose, dtype=np.float32)
            if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
                raise ValueError(f"a performer pose is (J, 3) positions, got shape {arr.shape}")
            self._performer_pose = _frozen(arr)
            if position is None:
                position = (float(arr[0, 0]), float(arr[0, 2]))
        assert position is not None
        x, z = float(position[0]), float(position[1])
        if velocity is None:
            prev = self._perf_prev
            if prev is not None and now > prev[2]:
                velocity = ((x - prev[0]) / (now - prev[2]), (z - prev[1]) / (now - prev[2]))
            else:
                # Two updates in one tick: keep the last estimate.
                velocity = self._perf_vel if prev is not None else (0.0, 0.0)
        self._perf_prev = (x, z, now)
        self._perf_vel = (float(velocity[0]), float(velocity[1]))
        self._sim.set_performer(x, z, float(velocity[0]), float(velocity[1]), now)

    def set_target(self, target: tuple[float, float] | None) -> None:
        """The choreographer's target on the stage, ``(x, z)`` meters (None to clear)."""
        self._target = None if target is None else (float(target[0]), float(target[1]))
        self._sim.set_target(self._target)

    # -- running --------------------------------------------------------------------------

    def subscribe(self, callback: Callable[[TickSnapshot], object]) -> Subscription:
        """Call ``callback(snapshot)`` after every tick; returns a handle to unsubscribe.

        A subscriber that raises is reported and unsubscribed; the engine goes on."""
        sub = Subscription(self, callback)
        self._subscribers.append(sub)
        return sub

    @property
    def snapshot(self) -> TickSnapshot:
        """The latest tick."""
        return self._last

    def step(self, n: int = 1) -> TickSnapshot:
        """Advance ``n`` ticks; returns the last snapshot."""
        if n < 0:
            raise ValueError(f"cannot step a negative number of ticks ({n})")
        left = n
        while left > 0:
            # Without subscribers native steps run in one batch; snapshots cost copies.
            batch = left if not self._subscribers else 1
            done, pending = self._sim.step(batch)
            left -= done
            if pending:
                self._decide_in_python()
                left -= 1
            if self._subscribers:
                self._publish()
        self._last = self._snapshot()
        return self._last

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
        dt_ns = round(self.graph.frame_time * 1e9)
        total = None if seconds is None else round(seconds / self.graph.frame_time)
        ticks = 0
        acc = 0
        last = time.perf_counter_ns()
        while total is None or ticks < total:
            if should_stop is not None and should_stop():
                break
            if self.paused:
                # Time stands still: no debt builds up, the loop keeps polling.
                time.sleep(0.005)
                last = time.perf_counter_ns()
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
                time.sleep(max(0.0, (dt_ns - acc) / 1e9 * 0.9))
        return self._last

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
            beat=snap.beat_phase,
            params=MappingProxyType(dict(self._params)),
            rng=self._rng,
        )

    def _decide_in_python(self) -> None:
        raw = self._sim.candidates()
        cands = [
            _modes.Candidate(i, int(e), _frozen(path), _LazyEdge(self.graph, int(e)))
            for i, (e, path) in enumerate(raw)
        ]
        assert self._plugin is not None
        try:
            self._last = self._snapshot()
            out = self._plugin.choose(cands, self._context())
            if isinstance(out, tuple):
                idx, scores = int(out[0]), [float(s) for s in out[1]]
            else:
                idx, scores = int(out), [0.0] * len(cands)
            if not 0 <= idx < len(cands) or len(scores) != len(cands):
                raise ValueError(
                    f"returned candidate {idx} with {len(scores)} scores "
                    f"for {len(cands)} candidates"
                )
            self._sim.choose(idx, scores, self._mode, "plugin")
        except Exception as e:  # a plugin may fail in any way: keep dancing
            failed = self._mode
            detail = "".join(traceback.format_exception_only(type(e), e)).strip()
            self._note = f"mode {failed!r} failed ({detail}); fell back to random"
            warnings.warn(self._note, RuntimeWarning, stacklevel=3)
            self._sim.set_mode_random()
            self._plugin, self._mode, self._params = None, "random", {}
            self._sim.step(1)

    def _publish(self) -> None:
        snap = self._snapshot()
        self._last = snap
        for sub in list(self._subscribers):
            try:
                sub.callback(snap)
            except Exception as e:  # a broken frontend must not stop the dancer
                self._note = f"subscriber {sub.callback!r} raised {e!r}; unsubscribed"
                warnings.warn(self._note, RuntimeWarning, stacklevel=2)
                sub.unsubscribe()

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
        d = self._sim.last_decision()
        decision = None
        if d is not None:
            decision = Decision(
                tick=d["tick"],
                mode=d["mode"],
                candidates=tuple(d["candidates"]),
                scores=tuple(d["scores"]),
                chosen=d["chosen"],
                reason=d["reason"],
            )
        perf = None
        age = self._sim.performer_age
        note = self._note
        if age is not None and self._perf_prev is not None:
            stale_after = float(self._params.get("stale_after", 1.0))
            stale = age > stale_after
            perf = PerformerState(
                position=(self._perf_prev[0], self._perf_prev[1]),
                velocity=self._perf_vel,
                age=age,
                stale=stale,
                pose=self._performer_pose,
            )
            if stale and note is None:
                note = f"performer stale: no update for {age:.1f} s"
        target = self._target
        measure = phase = None
        if self._measure:
            # Every edge of a measure-synchronous graph is one measure long.
            measure = self._sim.tick // self._measure
            phase = (self._sim.tick % self._measure) / self._measure
        clip_index = int(self._nodes[self._edge_clip[edge, 0], 0])
        return TickSnapshot(
            tick=self._sim.tick,
            time=t,
            positions=pos,
            rotations=rot,
            root=r,
            heading=float(heading),
            velocity=self._vel,
            performer=perf,
            target=target,
            arrived=self._sim.arrived,
            mode=self._mode,
            mode_params=MappingProxyType(dict(self._params)),
            decision=decision,
            edge=int(edge),
            frame=int(frame),
            clip=self._clips[clip_index],
            measure=measure,
            beat_phase=phase,
            note=note,
        )


class _LazyEdge(dict):  # type: ignore[type-arg]
    """An edge's annotations, fetched from the graph on first access."""

    def __init__(self, graph: MotionGraph, edge: int) -> None:
        super().__init__()
        self._graph, self._edge = graph, edge

    def __missing__(self, key: str) -> Any:
        self.update(self._graph.edge(self._edge))
        return dict.__getitem__(self, key)
