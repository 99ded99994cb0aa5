"""Benchmark: the engine on the graph of the CMU salsa database (default data if absent).

Run by hand (not a test): ``python benches/engine.py``. Measures:

- one tick with pose output to numpy (`Sim.step(1)` + `Sim.pose()`), and a full `Engine.step`
  with its immutable `TickSnapshot`;
- one decision in each built-in mode (the single step that ends an edge, minus a plain tick),
  median and 99th percentile, with a performer walking a circle and a target to seek;
- one decision through a Python plugin (the example `orbit` mode);
- a headless hour of simulated performance (`Engine.run(3600, realtime=False)`) in `avoid`.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import pyengine
from pyengine._core import DEFAULT_STAGE, FOOT_LOCK_MODES, WORK_BUDGET, Sim
from pyengine.engine.engine import DEFAULT_PLUGIN_BUDGET, Engine

if TYPE_CHECKING:
    from collections.abc import Callable

ROOT = Path(__file__).resolve().parents[1]
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa"
sys.path.insert(0, str(ROOT / "examples" / "duet-mode-orbit"))


def per_call(fn: object, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()  # type: ignore[operator]
    return (time.perf_counter() - t) / n


def timed_decisions(
    position: Callable[[], tuple[int, int]],
    step: Callable[[], object],
    graph: pyengine.MotionGraph,
    count: int,
    before: Callable[[int], None] | None = None,
    after: Callable[[], None] | None = None,
) -> list[float]:
    """Seconds of each step that ends an edge (and so runs the mode's decision); ``after``
    runs after each such step."""
    table = graph.edge_table()
    out: list[float] = []
    i = 0
    while len(out) < count:
        edge, frame = position()
        if before is not None:
            before(i)
        t0 = time.perf_counter()
        step()
        if frame + 1 >= table[edge, 2]:
            out.append(time.perf_counter() - t0)
            if after is not None:
                after()
        i += 1
    return out


def decisions(
    sim: Sim, graph: pyengine.MotionGraph, count: int, work: list[int] | None = None
) -> list[float]:
    """Native decisions, with a performer walking a circle; each one's search work (path
    samples) is appended to ``work``."""

    def walk(i: int) -> None:
        t = i * graph.frame_time
        sim.observe_performer(1.5 * math.cos(0.3 * t), 1.5 * math.sin(0.3 * t), (0.0, 0.0))

    def note() -> None:
        if work is not None:
            work.append(sim.last_work())

    return timed_decisions(lambda: sim.position, lambda: sim.step(1), graph, count, walk, note)


def main() -> None:
    if SALSA.is_dir():
        db, name = pyengine.Database.load(SALSA), "CMU salsa"
    else:
        db, name = pyengine.load_default_database(), "default data"
    t = time.perf_counter()
    graph = pyengine.build_graph(db, progress=False)
    print(f"{name}: graph of {graph.num_edges} edges built in {time.perf_counter() - t:.1f} s")

    for lock in FOOT_LOCK_MODES:
        s = Sim(graph, 1, DEFAULT_STAGE, (0.0, 0.0, 0.0))
        s.foot_lock = lock
        t_lock = per_call(lambda s=s: s.step(1), 20000)
        print(f"tick, foot lock {lock:<11}   {t_lock * 1e6:8.2f} us")
    sim = Sim(graph, 1, DEFAULT_STAGE, (0.0, 0.0, 0.0))
    tick = per_call(lambda: sim.step(1), 20000)
    pose = per_call(lambda: (sim.step(1), sim.pose()), 20000)
    print(f"tick (native step)            {tick * 1e6:8.2f} us")
    print(f"tick + pose to numpy          {pose * 1e6:8.2f} us  (target < 20)")
    eng = Engine(graph, seed=1)
    snap = per_call(lambda: eng.step(1), 5000)
    print(f"Engine.step(1) with snapshot  {snap * 1e6:8.2f} us")

    hostile = [("lookahead", 30.0), ("max_expansions", 10000.0), ("horizon", 10.0)]
    for mode, params in (
        ("random", []),
        ("avoid", []),
        ("partner", []),
        ("seek", []),
        ("seek", hostile),  # every range at its limit: the work budget bounds it
    ):
        s = Sim(graph, 2, DEFAULT_STAGE, (0.0, 0.0, 0.0))
        s.set_mode(mode, params)
        targets = [(3.0, 2.0), (-3.0, -2.0), (2.5, -1.5), (-2.0, 1.5)]
        times: list[float] = []
        work: list[int] = []
        for k in range(4):
            s.set_target(targets[k])
            times += decisions(s, graph, 150, work)
        times = [max(0.0, x - tick) for x in times]
        med = statistics.median(times) * 1e6
        p99 = sorted(times)[int(0.99 * len(times))] * 1e6
        label = mode + (" (limits)" if params else "")
        print(
            f"decision {label:<16}     {med:8.1f} us median, {p99:8.1f} us p99 (target < 200); "
            f"work max {max(work) / WORK_BUDGET:.1%} of the budget"
        )

    from duet_mode_orbit import Orbit

    pyengine.engine.modes.register_mode("orbit")(Orbit)
    eng = Engine(graph, seed=3)
    eng.set_mode("orbit")
    plugin = timed_decisions(lambda: eng._sim.position, lambda: eng.step(1), graph, 300)
    print(f"decision via Python plugin    {statistics.median(plugin) * 1e6:8.1f} us median")
    inline = Engine(graph, seed=3, plugin_budget=None)
    inline.set_mode("orbit")
    plugin = timed_decisions(lambda: inline._sim.position, lambda: inline.step(1), graph, 300)
    print(f"  ... called inline (no budget) {statistics.median(plugin) * 1e6:6.1f} us median")

    @pyengine.engine.modes.register_mode("sleepy")
    class Sleepy:
        """50 ms per decision: far over any budget."""

        def choose(self, candidates: object, context: object) -> int:
            time.sleep(0.05)
            return 0

    for budget in (DEFAULT_PLUGIN_BUDGET, None):
        eng = Engine(graph, seed=3, plugin_budget=budget)
        eng.set_mode("sleepy")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            t = time.perf_counter()
            snap = eng.run(seconds=3.0)
            wall = time.perf_counter() - t
        rate = snap.tick / wall
        what = "budget" if budget else "no budget"
        print(
            f"sleeping plugin, {what:<9}     {rate:8.1f} ticks/s of {1 / graph.frame_time:.0f} "
            f"({eng.plugin_late} late decisions)"
        )

    eng = Engine(graph, seed=4)
    eng.set_mode("avoid")
    eng.set_performer((0.0, 0.0))
    t = time.perf_counter()
    eng.run(seconds=3600, realtime=False)
    hour = time.perf_counter() - t
    print(f"one hour headless (avoid)     {hour:8.2f} s  (target < 20)")


if __name__ == "__main__":
    main()
