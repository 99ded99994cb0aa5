"""The real-time pacing on a coarse timer, by hand: ``python benches/coarse_timer.py``.

Windows' default timer ticks every 15.625 ms, so a sleep lasts a whole tick however short it
was asked to be. This runs the engine's real-time loop for a minute of show on a simulated
clock whose sleeps are rounded up so (`pyengine.system.COARSE_SLEEP`) and prints how it keeps
time: the ticks made, the wall time they took, how late each came against its schedule and
how many came at one wake-up.
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pyengine import system
from pyengine.engine import engine as engine_module
from pyengine.library.data import default_graph
from tests.test_system import CoarseClock


def main(seconds: float = 60.0) -> None:
    graph = default_graph()
    clock = CoarseClock(system.COARSE_SLEEP)
    engine_module.time.perf_counter_ns = clock.perf_counter_ns  # type: ignore[assignment]
    engine_module.time.sleep = clock.sleep  # type: ignore[assignment]
    e = engine_module.Engine(graph, seed=1)
    stamps: list[int] = []
    with e.subscribe(lambda s: stamps.append(clock.now)):
        e.run(seconds=seconds)
    dt = graph.frame_time
    late = [t / 1e9 - (i + 1) * dt for i, t in enumerate(stamps)]
    wakes = collections.Counter(collections.Counter(stamps).values())
    print(f"{system.COARSE_SLEEP * 1e3:.3f} ms timer, {1 / dt:.0f} ticks/s, {seconds:g} s of show")
    print(f"  {len(stamps)} ticks in {clock.now / 1e9:.3f} s of wall time, {clock.sleeps} sleeps")
    print(
        f"  late by at most {max(late) * 1e3:.1f} ms, {sum(late) / len(late) * 1e3:.1f} on average"
    )
    print(f"  ticks a wake-up: {dict(sorted(wakes.items()))}")


if __name__ == "__main__":
    main()
