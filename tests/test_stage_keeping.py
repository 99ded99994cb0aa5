"""The random walk keeps to the stage and does not loop (issue 13): ten-minute seeded runs on
the default 8 x 6 stage, measured from the dancer's root on stage, not from the mode's own
scores."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import DEFAULT_STAGE, Sim

if TYPE_CHECKING:
    from pathlib import Path

MINUTES = 10


def walk(graph: pyengine.MotionGraph, seed: int) -> tuple[np.ndarray, list[int]]:
    """Each tick's distance past the stage's edge (meters, 0 on it) and the edges started."""
    sim = Sim(graph, seed, DEFAULT_STAGE, (0.0, 0.0, 0.0))
    sim.set_mode("random", [])
    half_w, half_d = DEFAULT_STAGE[0] / 2, DEFAULT_STAGE[1] / 2
    n = round(MINUTES * 60 / graph.frame_time)
    past = np.empty(n)
    started = []
    for i in range(n):
        sim.step(1)
        _, _, root, _ = sim.pose()
        dx, dz = max(abs(root[0]) - half_w, 0.0), max(abs(root[2]) - half_d, 0.0)
        past[i] = float(np.hypot(dx, dz))
        edge, frame = sim.position
        if frame == 0:
            started.append(int(edge))
    return past, started


def repeated_share(started: list[int], seconds: np.ndarray, longest: int = 12) -> float:
    """Share of the walk's time spent playing a cycle of up to ``longest`` edges again right
    after playing it (the second and later turns of a back-to-back loop)."""
    again = np.zeros(len(started), dtype=bool)
    for length in range(1, longest + 1):
        for i in range(len(started) - 2 * length + 1):
            if started[i : i + length] == started[i + length : i + 2 * length]:
                again[i + length : i + 2 * length] = True
    t = seconds[started]
    return float(t[again].sum() / t.sum())


@pytest.mark.parametrize("seed", range(5))
def test_random_walks_stay_on_the_stage_and_do_not_loop(
    graph: pyengine.MotionGraph, seed: int
) -> None:
    past, started = walk(graph, seed)
    seconds = graph.edge_table()[:, 2] * graph.frame_time
    # Before: 84-99% of the time off the stage, up to 46 m away.
    assert past.max() <= 0.3, f"{past.max():.2f} m past the edge"
    assert np.mean(past > 0) < 0.02
    assert repeated_share(started, seconds) < 0.10


@pytest.mark.parametrize("seed", range(5))
def test_salsa_walks_stay_on_the_stage(salsa_graph: pyengine.MotionGraph, seed: int) -> None:
    past, started = walk(salsa_graph, seed)
    seconds = salsa_graph.edge_table()[:, 2] * salsa_graph.frame_time
    # Before: 18-60% of the time off the stage, up to 3.6 m away.
    assert past.max() <= 0.3, f"{past.max():.2f} m past the edge"
    assert repeated_share(started, seconds) < 0.10


def test_the_repeat_measure_sees_a_loop() -> None:
    # The measure itself: a walk that plays (3, 4) five times spends 4 of its turns repeating.
    seconds = np.ones(10)
    assert repeated_share([1, 2, 3, 4, 3, 4, 3, 4, 3, 4, 3, 4, 5], seconds) == pytest.approx(8 / 13)
    assert repeated_share([1, 2, 3, 4, 5, 6], seconds) == 0.0


@pytest.mark.parametrize("seed", range(3))
def test_avoid_keeps_the_stage_with_measure_long_edges(
    measure_graph: pyengine.MotionGraph, seed: int
) -> None:
    # Two-second edges (one measure each) and a performer standing mid-stage: keeping clear
    # alone walked the dancer off the stage (98% of the time off it, up to 2.9 m); counting
    # the stage's edges as obstacles it then stood trapped beside the performer for minutes
    # (the walk with the farthest closest approach stayed). Now it keeps to both.
    eng = pyengine.Engine(measure_graph, seed=seed, start=(2.0, 1.0, 0.0))
    eng.set_mode("avoid")
    eng.set_performer((0.0, 0.0))
    width, depth = eng.stage
    roots = []
    for _ in range(6000):  # 10 minutes, sampled every 0.1 s
        snap = eng.step(10)
        roots.append((snap.root[0], snap.root[2]))
    r = np.array(roots)
    excess = np.maximum(np.abs(r) - [width / 2, depth / 2], 0.0).max()
    assert excess == 0.0
    # ...and clear of the performer, its first concern, but for moments.
    d = np.linalg.norm(r, axis=1)
    assert (d < eng.mode_params["min_distance"]).mean() < 0.01
    assert d.min() > 0.5


def _outbound(candidates: list, context: object) -> int:
    """The candidate whose move ends farthest from the stage's centre."""
    return max(range(len(candidates)), key=lambda i: float(np.hypot(*candidates[i].end)))


class Runaway:
    """A plugin that always heads for the wings: the worst a mode can do to the stage."""

    def choose(self, candidates: list, context: object) -> int:
        return _outbound(candidates, context)


@pytest.mark.parametrize("graph_kind", ["free", "measure"])
def test_every_mode_stays_on_the_stage_even_one_that_runs_for_the_wings(
    graph: pyengine.MotionGraph, measure_graph: pyengine.MotionGraph, graph_kind: str
) -> None:
    # The guarantee, not a tendency: a plugin that always picks the move ending farthest out
    # (and the blind random walk) never has the root past the edge by more than the stage's
    # tolerance, on free and measure-synchronous graphs, phase-locked to a beat clock.
    from pyengine._core import STAGE_TOLERANCE
    from pyengine.engine.modes import register_mode, unregister_mode
    from pyengine.music.clock import parse_clock

    g = graph if graph_kind == "free" else measure_graph
    register_mode("runaway")(Runaway)
    try:
        for mode in ("runaway", "random"):
            clock = parse_clock("fixed:120") if graph_kind == "measure" else None
            eng = pyengine.Engine(g, seed=3, clock=clock, plugin_budget=None)
            eng.set_mode(mode)
            width, depth = eng.stage
            worst, near = 0.0, 0
            for _ in range(3000):  # 5 minutes, every 0.1 s
                snap = eng.step(10)
                x, z = snap.root[0], snap.root[2]
                past = float(np.hypot(max(abs(x) - width / 2, 0), max(abs(z) - depth / 2, 0)))
                worst = max(worst, past)
                near += abs(x) > width / 2 - 1.0 or abs(z) > depth / 2 - 1.0
            assert worst <= STAGE_TOLERANCE + 1e-6, f"{mode}: {worst:.3f} m past the edge"
            assert snap.off_stage[1] == pytest.approx(worst, abs=0.05)
            if mode == "runaway":
                assert near > 1000  # it did press on the edges: the guard held it
    finally:
        unregister_mode("runaway")


def test_the_demo_with_a_beat_clock_stays_on_the_stage(tmp_path: Path) -> None:
    # The first rehearsal's defect, as a user meets it: `duet demo --clock fixed:120` (a
    # measure-synchronous graph, phase-locked, avoid, the replayed performer walking) had the
    # root past the stage's edge 44% of the first 20 s, up to 0.90 m. The recording is what
    # was shown.
    import subprocess
    import sys

    from pyengine._core import STAGE_TOLERANCE

    take = tmp_path / "demo.bvh"
    argv = ["demo", "--clock", "fixed:120", "--seconds", "20", "--frontend", "none", "-q"]
    out = subprocess.run(
        [sys.executable, "-m", "pyengine", *argv, "--record", str(take)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    root = pyengine.load_bvh(take).global_positions()[:, 0]
    width, depth = DEFAULT_STAGE
    past = np.hypot(
        np.maximum(np.abs(root[:, 0]) - width / 2, 0), np.maximum(np.abs(root[:, 2]) - depth / 2, 0)
    )
    assert len(root) > 1500
    assert past.max() <= STAGE_TOLERANCE + 1e-4, f"{past.max():.2f} m past the edge"
