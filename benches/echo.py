"""Benchmark: the `echo` mode's phrase retrieval (issue 15).

Run by hand (not a test): ``python benches/echo.py``. Prints, with the issue's targets:

- the phrase index over at least 30,000 frames (the salsa takes, and the same takes resampled
  to 100 fps so that the frames are not duplicates; the embedded takes, repeated at several
  rates, without the salsa takes): build time and the time of one query (median and p99),
  against numpy in the same run doing the same arithmetic (one BLAS matrix-vector product
  and an argpartition over a matrix of the same shape);
- call and response through the engine (the tests' scenario): the performer replays 3 s of a
  database take and stands still; the share of queries whose answer starts within 5 frames
  of the replayed material's own (target 90%), and the share in which the dancer danced at
  least half the phrase.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

import pyengine
from pyengine import _core

ROOT = Path(__file__).resolve().parents[1]
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa"
sys.path.insert(0, str(ROOT))

from tests.test_echo import call_and_response  # noqa: E402


def timed(f: object, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        f()  # type: ignore[operator]
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    if SALSA.is_dir():
        db = pyengine.Database.load(SALSA)
        motions = [t.motion for t in db]
        motions += [m.resampled(0.01) for m in motions]
        where = "salsa takes at 120 and 100 fps"
    else:
        db = pyengine.load_default_database()
        base = [t.motion for t in db]
        motions = [m.resampled(dt) for dt in (0.01, 0.008, 0.0125, 0.009, 0.011) for m in base]
        where = "embedded takes at five rates (salsa absent)"
    t = time.perf_counter()
    index = _core.PhraseIndex(motions, 2.0)
    build = time.perf_counter() - t
    print(f"{where}: {len(index)} phrases of 2 s indexed in {build:.2f} s")
    rng = np.random.default_rng(0)
    queries = []
    for _ in range(50):
        m = motions[int(rng.integers(len(motions)))]
        end = int(rng.integers(round(2.0 / m.frame_time), m.num_frames))
        q = index.feature(m, end)
        assert q is not None
        queries.append(q)
    it = iter(queries * 4)
    ours = timed(lambda: index.nearest(next(it), 1), 200)
    rows = rng.standard_normal((len(index), _core.PHRASE_FEATURE)).astype(np.float32)
    norms = (rows * rows).sum(axis=1)

    def numpy_query() -> None:
        q = queries[0]
        d = norms - 2.0 * (rows @ q)
        np.argpartition(d, 8)[:8]

    peer = timed(numpy_query, 200)
    med, p99 = statistics.median(ours), float(np.percentile(ours, 99))
    print(
        f"query over {len(index)} phrases      {1e3 * med:7.2f} ms median, {1e3 * p99:.2f} ms "
        f"p99 (target < 5)"
    )
    print(
        f"numpy, same arithmetic         {1e3 * statistics.median(peer):7.2f} ms median "
        f"({statistics.median(peer) / med:.1f}x ours)"
    )

    graphs = [("embedded", pyengine.load_default_database(), None)]
    if SALSA.is_dir():
        graphs.append(("salsa", pyengine.Database.load(SALSA), None))
    for name, gdb, _ in graphs:
        graph = pyengine.build_graph(gdb, progress=False)
        sim = _core.Sim(graph, 0, _core.DEFAULT_STAGE, (0.0, 0.0, 0.0))
        t = time.perf_counter()
        sim.set_mode("echo", [])
        made = time.perf_counter() - t
        for seed in (0, 1):
            res = call_and_response(gdb, graph, 30, seed)
            near = np.mean(
                [
                    q.answer is not None
                    and q.answer.clip == q.take
                    and abs(q.answer.start - q.start) <= 5
                    for q in res
                ]
            )
            danced = np.mean([q.played >= 0.5 for q in res])
            print(
                f"{name} graph (index made in {made:.2f} s), seed {seed}: answer within 5 frames "
                f"{near:.0%} (target 90%), half the phrase danced {danced:.0%}"
            )


if __name__ == "__main__":
    main()
