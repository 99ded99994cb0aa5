"""The ensemble's trial, shared by its test and its benchmark: 8 dancers (or any number) and a
performer walking the stage blind to them, distances measured from the snapshots' roots."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from pyengine.engine.ensemble import Ensemble

if TYPE_CHECKING:
    import pyengine


def walker(t: float) -> tuple[float, float]:
    """A performer walking a Lissajous figure over the whole stage at up to 0.75 m/s, with
    no regard for the dancers."""
    return 2.6 * math.sin(0.21 * t), 1.8 * math.sin(0.29 * t + 0.7)


def apart(
    graph: pyengine.MotionGraph,
    mode: str,
    dancers: int,
    seconds: float,
    seed: int = 0,
    **params: float,
) -> tuple[float, float, float, float, float]:
    """Shares of the run (sampled every 0.1 s) in which every two bodies (dancers and the
    performer) are 0.8 m apart, every two dancers are, and every dancer is from the
    performer; the closest approach; and the share of the dancers' samples sliding faster
    than 0.1 m/s. ``params`` go to the mode."""
    # Plugins take the time they take: a late decision would make the run depend on load.
    ens = Ensemble.create(graph, dancers, seed=seed, plugin_budget=None)
    ens.set_mode(mode, **params)
    per = round(0.1 / graph.frame_time)
    n = round(seconds * 10)
    both = pairs = performer = sliding = 0
    closest = math.inf
    for i in range(n):
        x, z = walker(i * 0.1)
        ens.set_performer((x, z))
        s = ens.step(per)
        pts = np.array([[d.root[0], d.root[2]] for d in s.dancers])
        dd = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        dd[np.arange(dancers), np.arange(dancers)] = np.inf
        dp = np.linalg.norm(pts - [x, z], axis=-1)
        pairs += dd.min() >= 0.8
        performer += dp.min() >= 0.8
        both += min(dd.min(), dp.min()) >= 0.8
        closest = min(closest, dd.min(), dp.min())
        sliding += sum(math.hypot(*e._sim.slide) > 0.1 for e in ens.engines)
    return both / n, pairs / n, performer / n, closest, sliding / (n * dancers)
