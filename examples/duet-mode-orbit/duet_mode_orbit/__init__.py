"""An example Duet mode: the virtual dancer circles the stage centre at a chosen radius."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

    from pyengine.engine.modes import Candidate, Context


class Orbit:
    """Circle the stage centre at ``radius`` meters, counter-clockwise, keeping clear of the
    performer by ``clearance`` meters."""

    def __init__(self, radius: float = 2.0, clearance: float = 1.0) -> None:
        if radius <= 0:
            raise ValueError(f"orbit radius must be positive, got {radius}")
        self.radius = radius
        self.clearance = clearance

    def score(self, c: Candidate, context: Context) -> float:
        x, z = c.end
        off_circle = abs(math.hypot(x, z) - self.radius)
        # Progress around the circle: the angle swept from the dancer's position.
        x0, z0 = context.dancer[0], context.dancer[1]
        swept = math.remainder(math.atan2(z, x) - math.atan2(z0, x0), math.tau)
        score = swept * self.radius - off_circle
        if context.performer is not None:
            gap = math.dist((x, z), context.performer)
            score -= 10.0 * max(0.0, self.clearance - gap)
        if not context.on_stage(x, z):
            score -= 10.0
        return score

    def choose(self, candidates: Sequence[Candidate], context: Context) -> tuple[int, list[float]]:
        scores = [self.score(c, context) for c in candidates]
        best = max(scores)
        # Ties (several equally good moves) are broken with the engine's seeded generator,
        # so a run stays reproducible.
        ties = [i for i, s in enumerate(scores) if s == best]
        return context.rng.choice(ties), scores
