"""The partner modes' targets (issue 15), by hand: ``python benches/partners.py``.

1. ``mirror`` and ``contrast``: a performer alternating 20 s standing with 20 s dancing the
   embedded ``party`` take, for 2 minutes; the correlation of the performer's and the dancer's
   mean joint speed over 1-second windows (targets: mirror at least 0.5, contrast at most
   -0.3, random about 0), seeds 0 to 11, and their means.
2. ``partner``: a performer walking a 1.5 m circle at 0.5 m/s for 20 s, then standing 10 s,
   for 10 minutes; the share of the time in the 1.2 to 2.5 m band (target 90%) and facing
   them within 45 degrees (target 70%), seeds 0 to 2, on the embedded graph and (when the
   takes are present) on the salsa graph; with the slide off (``steer=0``) for comparison.

The trials are the tests' own (``tests/test_qualities.py``, ``tests/test_partner.py``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import pyengine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_partner import partner_run
from tests.test_qualities import energy_correlation, performer_stream

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"
SEEDS = range(12)


def main() -> None:
    db = pyengine.load_default_database()
    graph = pyengine.build_graph(db, progress=False)
    stream = performer_stream(db, 12000)
    print("energy correlation over 1 s windows, the embedded graph, seeds 0 to 11")
    for mode, target in (("mirror", ">= 0.5"), ("contrast", "<= -0.3"), ("random", "about 0")):
        t0 = time.perf_counter()
        c = [energy_correlation(graph, stream, mode, s) for s in SEEDS]
        print(
            f"  {mode:8} mean {np.mean(c):+.3f} (target {target}): "
            f"{' '.join(f'{v:+.2f}' for v in c)}  ({time.perf_counter() - t0:.0f} s)"
        )
    graphs = [("embedded", graph)]
    if SALSA.is_dir():
        salsa = pyengine.Database.load(SALSA)
        graphs.append(("salsa", pyengine.build_graph(salsa, progress=False)))
    print("\npartner, 10 minutes: in the band (target 90%), facing within 45 degrees (target 70%)")
    for name, g in graphs:
        for label, params in (("", {}), (" steer=0", {"steer": 0.0})):
            rows = [partner_run(g, "partner", seed, 10, **params) for seed in range(3)]
            band = " / ".join(f"{r[0]:.3f}" for r in rows)
            face = " / ".join(f"{r[1]:.3f}" for r in rows)
            close = max(r[2] for r in rows)
            print(
                f"  {name + label:18} band {band}   facing {face}   "
                f"within min_distance at most {close:.3f}"
            )


if __name__ == "__main__":
    main()
