"""The engine: determinism, continuity, the built-in modes, plugins, snapshots, real time."""

from __future__ import annotations

import importlib
import math
import random
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine.engine.engine import Engine, TickSnapshot
from pyengine.engine.modes import (
    Candidate,
    Context,
    load_entry_points,
    nearest,
    register_mode,
    unregister_mode,
)

if TYPE_CHECKING:
    from collections.abc import Sequence


def record(engine: Engine, ticks: int, inputs: object = None) -> list[TickSnapshot]:
    out: list[TickSnapshot] = []
    with engine.subscribe(out.append):
        for i in range(ticks):
            if callable(inputs):
                inputs(engine, i)
            engine.step(1)
    return out


def max_source_step(g: pyengine.MotionGraph) -> float:
    """The largest frame-to-frame joint displacement in the graph's source clips, meters."""
    steps = (
        np.linalg.norm(np.diff(g.clip_motion(c).global_positions(), axis=0), axis=2).max()
        for c in range(len(g.clip_names))
    )
    return float(max(steps))


def performer_on_a_circle(engine: Engine, i: int) -> None:
    t = i * engine.graph.frame_time
    engine.set_performer((1.5 * math.cos(0.3 * t), 1.5 * math.sin(0.3 * t)))
    if i == 300:
        engine.set_mode("avoid", min_distance=1.2)


def test_same_seed_and_inputs_give_identical_ticks(graph: pyengine.MotionGraph) -> None:
    runs = []
    for _ in range(2):
        e = Engine(graph, seed=42, start=(2.0, 1.0, 0.5))
        runs.append(record(e, 900, performer_on_a_circle))
    for a, b in zip(*runs, strict=True):
        assert a.tick == b.tick
        np.testing.assert_array_equal(a.positions, b.positions)
        assert a.decision == b.decision
    other = record(Engine(graph, seed=43, start=(2.0, 1.0, 0.5)), 900, performer_on_a_circle)
    pairs = zip(runs[0], other, strict=True)
    assert any(not np.array_equal(x.positions, y.positions) for x, y in pairs)


def test_no_jump_at_edge_boundaries(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph, seed=5)
    ticks = record(e, 4000)
    pos = np.stack([t.positions for t in ticks]).astype(np.float64)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=2)  # (ticks - 1, joints)
    source = max_source_step(graph)
    boundaries = [i for i in range(1, len(ticks)) if ticks[i].edge != ticks[i - 1].edge]
    assert len(boundaries) > 100
    assert float(step.max()) <= source * 1.001, (float(step.max()), source)
    # Root heading and position change continuously too.
    roots = np.array([t.root for t in ticks])
    assert float(np.linalg.norm(np.diff(roots, axis=0), axis=1).max()) <= source * 1.001


def test_switching_modes_never_moves_the_current_pose(graph: pyengine.MotionGraph) -> None:
    a, b = Engine(graph, seed=9), Engine(graph, seed=9)
    table = graph.edge_table()
    # Walk both to a move with frames left, then switch one of them to seek.
    while True:
        sa, sb = a.step(1), b.step(1)
        if table[sa.edge, 2] - sa.frame > 3:
            break
    b.set_mode("seek")
    b.set_target((3.0, 2.0))
    # The move under way finishes the same way; only the next decision may differ.
    left = int(table[sa.edge, 2] - sa.frame - 1)
    for _ in range(left):
        sa, sb = a.step(1), b.step(1)
        assert sa.edge == sb.edge
        np.testing.assert_array_equal(sa.positions, sb.positions)
    assert left >= 3


def min_distance_to_performer(graph: pyengine.MotionGraph, mode: str, seed: int) -> float:
    e = Engine(graph, seed=seed, start=(2.5, 0.0, 0.0))
    e.set_mode(mode)
    closest = math.inf
    for i in range(int(40 / graph.frame_time)):
        t = i * graph.frame_time
        p = (1.5 * math.cos(0.3 * t), 1.5 * math.sin(0.3 * t))
        e.set_performer(p)
        s = e.step(1)
        # The first edge is the seed's, not a decision, and starts 1 m from the performer.
        if t >= 1.0:
            closest = min(closest, math.dist((s.root[0], s.root[2]), p))
    return closest


def min_distance_to_still_performer(graph: pyengine.MotionGraph, seed: int) -> float:
    at = (1.0, 1.0)
    e = Engine(graph, seed=seed, start=(at[0] + 2.0, at[1], 0.0))
    e.set_mode("avoid")
    closest = math.inf
    for _ in range(int(30 / graph.frame_time)):
        e.set_performer(at)
        s = e.step(1)
        closest = min(closest, math.dist((s.root[0], s.root[2]), at))
    return closest


def test_avoid_keeps_its_distance(graph: pyengine.MotionGraph) -> None:
    # A performer standing still: the prediction is exact, so the distance always holds (the
    # lookahead samples every 4 frames, a few centimeters of travel).
    for seed in range(4):
        assert min_distance_to_still_performer(graph, seed) >= 0.97
    # One walking a circle across the dancer's start: the straight-line prediction is off,
    # the slack it carries covers that.
    avoid = [min_distance_to_performer(graph, "avoid", s) for s in range(3)]
    walk = [min_distance_to_performer(graph, "random", s) for s in range(3)]
    assert sum(avoid) > sum(walk)
    assert min(avoid) > 0.9


def test_a_stale_performer_is_reported(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph, seed=1)
    e.set_mode("avoid", stale_after=0.5)
    e.set_performer((3.0, 2.0))
    s = e.step(int(2.0 / graph.frame_time))
    assert s.performer is not None
    assert s.performer.stale
    assert s.note is not None
    assert "stale" in s.note
    assert s.decision is not None
    assert "stale" in s.decision.reason


def seek_trials(graph: pyengine.MotionGraph, seconds: float, seed: int) -> int:
    """Targets (of 10 spread over the stage) reached within ``seconds`` each."""
    e = Engine(graph, seed=seed)
    rng = random.Random(seed)
    reached = 0
    for _ in range(10):
        target = (rng.uniform(-3, 3), rng.uniform(-2, 2))
        e.set_target(target)
        e.set_mode("seek")
        for _ in range(int(seconds / graph.frame_time / 20)):
            if e.step(20).arrived:
                reached += 1
                break
    return reached


def test_seek_reaches_targets_on_the_default_graph(graph: pyengine.MotionGraph) -> None:
    # 28 of these 30 targets are reached within 30 s today (48 of 50 over five seeds; the
    # salsa graph reaches 10 of 10). Arcs, quarter turns and chasses in the embedded takes
    # are what let it travel in every direction.
    assert sum(seek_trials(graph, 30.0, seed) for seed in range(3)) >= 24


@pytest.mark.salsa
def test_salsa_engine(salsa_dir: Path) -> None:
    g = pyengine.build_graph(pyengine.Database.load(salsa_dir), progress=False)
    assert seek_trials(g, 20.0, 0) >= 9
    avoid = [min_distance_to_performer(g, "avoid", s) for s in range(2)]
    walk = [min_distance_to_performer(g, "random", s) for s in range(2)]
    assert sum(avoid) > sum(walk)
    assert min(avoid) > 0.9
    assert min_distance_to_still_performer(g, 0) >= 0.97
    e = Engine(g, seed=2)
    ticks = record(e, 2000)
    pos = np.stack([t.positions for t in ticks]).astype(np.float64)
    source = max_source_step(g)
    assert float(np.linalg.norm(np.diff(pos, axis=0), axis=2).max()) <= source * 1.001


def test_a_plugin_mode_decides(graph: pyengine.MotionGraph) -> None:
    seen: list[tuple[int, Context]] = []

    @register_mode("towards-corner")
    class Corner:
        """Head for the stage's (+x, +z) corner."""

        def __init__(self, margin: float = 0.5) -> None:
            self.margin = margin

        def choose(
            self, candidates: Sequence[Candidate], context: Context
        ) -> tuple[int, list[float]]:
            seen.append((len(candidates), context))
            w, d = context.stage
            goal = (w / 2 - self.margin, d / 2 - self.margin)
            scores = [-math.dist(c.end, goal) for c in candidates]
            return nearest(candidates, *goal), scores

    try:
        # Inline, without a time budget: on a loaded machine a late call would be decided by
        # the random walk (tested in test_plugin_hardening), and this checks the plugin's own.
        e = Engine(graph, seed=4, plugin_budget=None)
        e.set_mode("towards-corner", margin=1.0)
        s = e.step(600)
        assert seen
        assert all(n >= 1 for n, _ in seen)
        assert s.mode == "towards-corner"
        assert s.mode_params == {"margin": 1.0}
        assert s.decision is not None
        assert s.decision.mode == "towards-corner"
        assert s.decision.chosen == int(np.argmax(s.decision.scores))
        assert "towards-corner" in pyengine.engine.modes.available_modes()
    finally:
        unregister_mode("towards-corner")


def test_a_broken_plugin_falls_back_to_random(graph: pyengine.MotionGraph) -> None:
    @register_mode("broken")
    class Broken:
        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            raise ZeroDivisionError("plugin bug")

    try:
        e = Engine(graph, seed=4)
        e.set_mode("broken")
        with pytest.warns(RuntimeWarning, match="plugin bug"):
            s = e.step(500)
        assert s.tick == 500
        assert s.mode == "random"
        assert s.note is not None
        assert "fell back to random" in s.note
    finally:
        unregister_mode("broken")


def test_mode_errors(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph)
    with pytest.raises(ValueError, match="unknown mode 'nope'"):
        e.set_mode("nope")
    with pytest.raises(ValueError, match="no parameter 'radius'; it takes min_distance"):
        e.set_mode("avoid", radius=2)
    with pytest.raises(ValueError, match="min_distance"):
        e.set_mode("avoid", min_distance=-1)
    # Every range is bounded (a horizon of 1e300 would make one decision last forever) and a
    # refused change leaves the mode as it was.
    e.set_mode("seek", radius=0.3)
    for bad in ({"horizon": 1e300}, {"lookahead": float("inf")}, {"max_expansions": 2.5}):
        with pytest.raises(ValueError, match=f"{next(iter(bad))} = "):
            e.set_mode("seek", **bad)
        assert (e.mode, e.mode_params["radius"]) == ("seek", 0.3)
    with pytest.raises(ValueError, match="is not a number"):
        e.set_mode("avoid", min_distance="far")
    with pytest.raises(ValueError, match="built in"):
        register_mode("seek")(object)


def test_snapshots_are_immutable_copies(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph, seed=1)
    kept: list[TickSnapshot] = []
    sub = e.subscribe(kept.append)
    first = e.step(1)
    with pytest.raises(ValueError, match="read-only"):
        first.positions[0, 0] = 99.0
    with pytest.raises(AttributeError):
        first.tick = 5  # type: ignore[misc]
    e.step(10)
    sub.unsubscribe()
    e.step(10)
    assert len(kept) == 11
    assert kept[0].tick == 1
    assert kept[-1].tick == 11


def test_a_raising_subscriber_is_dropped(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph, seed=1)
    calls: list[int] = []
    good: list[int] = []

    def bad(s: TickSnapshot) -> None:
        calls.append(s.tick)
        raise RuntimeError("frontend crashed")

    e.subscribe(bad)
    e.subscribe(lambda s: good.append(s.tick))
    with pytest.warns(RuntimeWarning, match="frontend crashed"):
        s = e.step(5)
    assert s.tick == 5
    assert calls == [1]  # called once, then unsubscribed
    assert good == [1, 2, 3, 4, 5]  # the others go on receiving every tick
    assert s.note is not None
    assert "unsubscribed" in s.note


def test_root_velocity_matches_positions(graph: pyengine.MotionGraph) -> None:
    e = Engine(graph, seed=2)
    a = e.step(50)
    b = e.step(1)
    want = [(y - x) / graph.frame_time for x, y in zip(a.root, b.root, strict=True)]
    assert b.velocity == pytest.approx(want)
    c = e.step(10)  # batched: the mean over the ten ticks
    want = [(y - x) / (10 * graph.frame_time) for x, y in zip(b.root, c.root, strict=True)]
    assert c.velocity == pytest.approx(want)


class FakeClock:
    """A wall clock that advances by jittered steps each time it is read, and records sleeps
    (the engine's loop reads ``time.perf_counter_ns`` and sleeps with ``time.sleep``)."""

    def __init__(self, seed: int, mean_ns: int) -> None:
        self.rng = random.Random(seed)
        self.now = 0
        self.mean = mean_ns
        self.slept = 0.0

    def perf_counter_ns(self) -> int:
        # Irregular wake-ups, with the odd long stall (a loaded machine).
        step = self.rng.randint(0, 2 * self.mean)
        if self.rng.random() < 0.01:
            step += 30 * self.mean
        self.now += step
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept += seconds
        self.now += round(seconds * 1e9)


def test_run_paces_real_time(graph: pyengine.MotionGraph, monkeypatch: pytest.MonkeyPatch) -> None:
    """On a clock with jittered steps and stalls, ``run`` keeps real time (the clock's
    elapsed time matches the ticks, less the debt dropped after stalls), sleeps when ahead,
    and produces exactly the ticks of as many ``step`` calls."""
    from pyengine.engine import engine as engine_module

    clock = FakeClock(seed=3, mean_ns=4_000_000)
    monkeypatch.setattr(engine_module.time, "perf_counter_ns", clock.perf_counter_ns)
    monkeypatch.setattr(engine_module.time, "sleep", clock.sleep)
    e = Engine(graph, seed=1)
    e.set_mode("avoid")
    e.set_performer((1.0, 0.5))
    ticks: list[TickSnapshot] = []
    with e.subscribe(ticks.append):
        s = e.run(seconds=5.0, realtime=True, max_catch_up=5)
    n = round(5.0 / graph.frame_time)
    assert s.tick == n == len(ticks)
    assert 0.0 <= e.alpha < 1.0
    assert clock.slept > 0.5  # it waited for the clock, it did not spin ahead
    # Real time: no faster than the clock, and behind it only by the stalls' dropped debt.
    elapsed = clock.now / 1e9
    assert elapsed >= 5.0 - graph.frame_time
    twin = Engine(graph, seed=1)
    twin.set_mode("avoid")
    twin.set_performer((1.0, 0.5))
    same = [twin.step(1) for _ in range(n)]
    for a, b in zip(ticks, same, strict=True):
        assert (a.tick, a.edge, a.frame, a.root) == (b.tick, b.edge, b.frame, b.root)
    # Without real time it runs as fast as it can: the clock hardly moves.
    before = clock.now
    fast = Engine(graph, seed=1).run(seconds=20.0, realtime=False)
    assert fast.time == pytest.approx(20.0)
    assert clock.now - before < 1e9


def test_measure_graph_meter() -> None:
    g = pyengine.build_graph(pyengine.load_default_database(), measure=True, progress=False)
    e = Engine(g, seed=2)
    ticks = record(e, 450)
    assert ticks[0].measure == 0
    assert ticks[-1].measure == 450 // 200
    # A decision falls exactly on every measure boundary.
    changes = [t.tick for i, t in enumerate(ticks[1:], 1) if t.edge != ticks[i - 1].edge]
    assert changes == [200, 400]
    assert ticks[198].tick == 199
    assert ticks[198].measure_phase == pytest.approx(199 / 200)
    # 4/4 at 120 BPM and 100 fps: a beat every 50 frames, numbered from the downbeat.
    assert [t.beat for t in ticks[:200:50]] == [0, 1, 2, 3]
    assert (ticks[48].tick, ticks[48].beat) == (49, 0)
    assert (ticks[49].tick, ticks[49].beat) == (50, 1)


ROOT = Path(__file__).resolve().parents[1]


def test_the_example_plugin_installs_and_runs_through_its_entry_point(
    graph: pyengine.MotionGraph, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(target),
            str(ROOT / "examples" / "duet-mode-orbit"),
        ],
        check=True,
        capture_output=True,
    )
    monkeypatch.syspath_prepend(str(target))
    importlib.invalidate_caches()
    try:
        load_entry_points(force=True)
        assert "orbit" in pyengine.engine.modes.available_modes()
        e = Engine(graph, seed=6, start=(2.0, 0.0, 0.0), plugin_budget=None)
        e.set_mode("orbit", radius=2.0)
        s = e.step(1500)
        assert s.mode == "orbit"
        assert s.decision is not None
        assert s.decision.mode == "orbit"
    finally:
        unregister_mode("orbit")


def test_a_plugin_that_fails_to_import_warns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dist = tmp_path / "broken_mode-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-mode\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[pyengine.modes]\nghost = no_such_module:Ghost\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    with pytest.warns(RuntimeWarning, match="'ghost'.*failed to import"):
        load_entry_points(force=True)
    assert "ghost" not in pyengine.engine.modes.available_modes()
