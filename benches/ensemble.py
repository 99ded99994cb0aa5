"""The ensemble's two targets (issue 16), by hand: ``python benches/ensemble.py [GRAPH]``.

1. Keeping apart: 8 dancers and a performer walking a Lissajous figure over the 8 x 6 stage
   (up to 0.75 m/s, blind to the dancers) for 10 minutes; the share of the time (sampled every
   0.1 s) in which every two bodies are at least 0.8 m apart (target: 98%), for avoid, for
   avoid by its moves alone (``steer=0``: no slide) and for random, seeds 0 to 2; and how often
   a dancer slides faster than 0.1 m/s.
2. Cost: milliseconds a tick for 1, 10 and 100 dancers in avoid with the walking performer,
   decisions and snapshots included, as the show runs them (one Python thread, one core):
   100 Hz needs under 10 ms. On the 8 x 6 stage and on a stage grown with the ensemble to the
   8-dancer crowd's room per dancer (100 dancers on 48 m2 leave each under half a square
   meter: every decision searches its whole work budget).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine.engine.ensemble import Ensemble

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.ensemble import apart
from tests.ensemble import walker as trial_walker


def walker(t: float, stage: tuple[float, float]) -> tuple[float, float]:
    """The trial's performer, on a stage of any size."""
    x, z = trial_walker(t)
    return x * stage[0] / 8.0, z * stage[1] / 6.0


def cost(
    graph: pyengine.MotionGraph, dancers: int, stage: tuple[float, float], seconds: float
) -> tuple[float, float, float]:
    """Mean, 99th percentile and worst milliseconds a tick, after 2 s of warming up."""
    ens = Ensemble.create(graph, dancers, seed=0, stage=stage)
    ens.set_mode("avoid")
    ticks = round(seconds / graph.frame_time)
    warm = round(2.0 / graph.frame_time)
    times = []
    for i in range(warm + ticks):
        ens.set_performer(walker(i * graph.frame_time, stage))
        t0 = time.perf_counter()
        ens.step(1)
        if i >= warm:
            times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1000
    return float(ms.mean()), float(np.percentile(ms, 99)), float(ms.max())


def main() -> None:
    if len(sys.argv) > 1:
        graph = pyengine.load_graph(sys.argv[1])
        label = sys.argv[1]
    else:
        graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
        label = "the embedded graph"
    print(f"{label}: {1 / graph.frame_time:.0f} fps")
    print("\n8 dancers and a walking performer, 10 minutes, share 0.8 m apart (target 98%)")
    for label, mode, params in (
        ("avoid", "avoid", {}),
        ("moves alone", "avoid", {"steer": 0.0}),
        ("random", "random", {}),
    ):
        for seed in range(3):
            t0 = time.perf_counter()
            both, pairs, perf, closest, sliding = apart(graph, mode, 8, 600.0, seed, **params)
            print(
                f"  {label:11} seed {seed}: all {100 * both:5.1f}%  dancers {100 * pairs:5.1f}%  "
                f"performer {100 * perf:5.1f}%  closest {closest:.2f} m  "
                f"sliding {100 * sliding:4.1f}%  ({time.perf_counter() - t0:.0f} s)"
            )
    print("\nms a tick, avoid, walking performer (100 Hz needs under 10 ms)")
    room = 48.0 / 9  # the 8-dancer crowd's square meters a body
    for n in (1, 10, 100):
        for name, stage in (
            ("8 x 6 stage", (8.0, 6.0)),
            ("grown stage", (math.sqrt(room * (n + 1) * 4 / 3), math.sqrt(room * (n + 1) * 3 / 4))),
        ):
            if n == 1 and name == "grown stage":
                continue
            mean, p99, worst = cost(graph, n, stage, 10.0)
            print(
                f"  {n:3} dancers, {name} ({stage[0]:.1f} x {stage[1]:.1f} m): mean {mean:6.2f}  "
                f"p99 {p99:6.2f}  worst {worst:6.2f}  ({mean / n * 1000:.0f} us a dancer)"
            )


if __name__ == "__main__":
    main()
