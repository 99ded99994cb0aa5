"""Stage keeping: how far past the stage's edge each mode takes the dancer, by hand.

Ten-minute runs (``--minutes``) of every built-in mode and a plugin that always heads for
the wings, three seeds each, on the embedded free graph, the embedded measure-synchronous
graph phase-locked to a 120 BPM clock, and (when ``../shared`` has it) the salsa
measure-synchronous graph at 120 BPM, with a performer standing at the centre and one
walking (the embedded ``wander`` take replayed). Every row prints the seconds the root spent
more than 0.1 m past the edge (the target: 0), the worst distance the root reached, and the
worst any joint reached (an arm may reach over the edge while the body stays on it).

    python benches/stage_keeping.py [--minutes 10] [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine.engine.modes import register_mode
from pyengine.library.database import Music
from pyengine.music.clock import parse_clock

SALSA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh" / "cmu-salsa"
LIMIT = 0.1
"""Meters past the edge that count (the issue's target: no time beyond it)."""


@register_mode("runaway")
class Runaway:
    """Always the candidate whose move ends farthest from the centre."""

    def choose(self, candidates: list, context: object) -> int:
        return max(range(len(candidates)), key=lambda i: float(np.hypot(*candidates[i].end)))


def past(xz: np.ndarray, stage: tuple[float, float]) -> np.ndarray:
    """Meters past the stage's edge of floor points ``(..., 2)`` (0 on the stage)."""
    d = np.maximum(np.abs(xz) - np.array(stage) / 2, 0.0)
    return np.hypot(d[..., 0], d[..., 1])


def run(
    graph: pyengine.MotionGraph,
    mode: str,
    seed: int,
    minutes: float,
    clock: str | None,
    walker: np.ndarray | None,
) -> tuple[float, float, float]:
    eng = pyengine.Engine(
        graph,
        seed=seed,
        start=(2.0, 1.0, 0.0),
        clock=None if clock is None else parse_clock(clock),
        plugin_budget=None,
    )
    eng.set_mode(mode)
    if mode == "seek":
        eng.set_target((3.5, 2.5))  # a corner: the nearest a choreographer asks to the edge
    n = round(minutes * 60 / graph.frame_time)
    beyond = worst_root = worst_joint = 0.0
    for i in range(n):
        if walker is None:
            eng.set_performer((0.0, 0.0), velocity=(0.0, 0.0))
        else:
            eng.set_performer(pose=walker[i % len(walker)])
        snap = eng.step(1)
        root = past(np.array([snap.root[0], snap.root[2]]), eng.stage)
        if root > LIMIT:
            beyond += graph.frame_time
        worst_root = max(worst_root, float(root))
        if i % 10 == 0:
            worst_joint = max(worst_joint, float(past(snap.positions[:, [0, 2]], eng.stage).max()))
    return beyond, worst_root, worst_joint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="avoid and random only")
    args = ap.parse_args()
    db = pyengine.load_default_database()
    graphs = [
        ("embedded free", pyengine.library.data.default_graph(progress=False), None),
        (
            "embedded measure",
            pyengine.library.data.default_graph(progress=False, measure=True),
            "fixed:120",
        ),
    ]
    if SALSA.is_dir():
        salsa = pyengine.Database.load(SALSA)
        # The salsa takes' claps are not found by the clap rule: a 120 BPM measure instead.
        g = pyengine.build_graph(salsa, measure=Music(120.0), progress=False)
        graphs.append(("salsa measure", g, "fixed:120"))
    wander = db["wander"].motion.global_positions()
    modes = (
        ["random", "avoid"]
        if args.quick
        else [m.name for m in pyengine.engine.modes.BUILTIN.values()]
    )
    modes = [*modes, "runaway"]
    print(f"{args.minutes:g}-minute runs, seeds 0-{args.seeds - 1}, the default stage")
    print(
        f"{'graph':17} {'performer':9} {'mode':9} {'s > 0.1 m':>9} {'root max':>9} {'joint max':>9}"
    )
    total = 0.0
    for gname, graph, clock in graphs:
        for who, walker in (("standing", None), ("walking", wander)):
            for mode in modes:
                t0 = time.perf_counter()
                rows = [run(graph, mode, s, args.minutes, clock, walker) for s in range(args.seeds)]
                beyond = sum(r[0] for r in rows)
                total += beyond
                print(
                    f"{gname:17} {who:9} {mode:9} {beyond:9.1f} {max(r[1] for r in rows):9.3f} "
                    f"{max(r[2] for r in rows):9.3f}   ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    print(f"seconds more than {LIMIT} m past the edge, all rows: {total:.1f}")


if __name__ == "__main__":
    main()
