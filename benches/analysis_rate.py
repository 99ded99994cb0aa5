"""Benchmark: the salsa graph searched at 30 fps (every 4th frame) against every frame.

Run by hand (not a test): ``python benches/analysis_rate.py [--rate FPS]``.

Builds the CMU salsa graph at the full rate (120 fps) and at the analysis rate, the latter
with the former's threshold, and prints both times (the whole build and its distance stage),
how many of the full search's transitions the coarse one keeps (target: at least 95%) and
how many it misses, and the speed-up (target: 8x), with the most a faster search could
give while the clips and the annotations cost what they do.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pyengine
from pyengine.library.graph import analysis_report

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"


def stage_seconds(db: pyengine.Database, **kw: object) -> dict[str, float]:
    """Seconds of each build stage (from the progress callback's stage changes)."""
    marks: list[tuple[str, float]] = []
    t0 = time.perf_counter()

    def cb(done: int, total: int, stage: str) -> None:
        if not marks or marks[-1][0] != stage:
            marks.append((stage, time.perf_counter() - t0))

    pyengine.build_graph(db, progress=cb, **kw)  # type: ignore[arg-type]
    end = time.perf_counter() - t0
    ends = [t for _, t in marks[1:]] + [end]
    stages = {s: e - t for (s, t), e in zip(marks, ends, strict=True)}
    # Before the first stage: the clips made (FK, contacts, qualities, glitches).
    return {"clips": marks[0][1] if marks else end} | stages | {"whole": end}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=30.0)
    args = ap.parse_args()
    if not SALSA.is_dir():
        sys.exit(f"the salsa data is not at {SALSA}")
    db = pyengine.Database.load(SALSA)
    print(f"CMU salsa: {len(db)} takes, {db.total_frames} frames at {db.frame_rate:.0f} fps")
    r = analysis_report(db, args.rate)
    for line in r.lines():
        print(f"  {line}")
    full = stage_seconds(db, threshold=r.threshold)
    coarse = stage_seconds(db, threshold=r.threshold, analysis_rate=args.rate)
    print("stage          full rate   analysis rate")
    for stage in full:
        if stage in coarse:
            print(f"{stage:<14} {full[stage]:8.3f} s  {coarse[stage]:8.3f} s")
    print(
        f"speed-up: whole build {full['whole'] / coarse['whole']:.1f}x, distance search "
        f"{full['distances'] / coarse['distances']:.1f}x (target 8x)"
    )
    # The clips and the annotations (the blends at the full rate) are the same work at
    # either rate: a search that took no time at all would still leave them.
    fixed = coarse["clips"] + coarse.get("annotations", 0.0)
    print(f"  the stages every rate does take {fixed:.3f} s: at most {full['whole'] / fixed:.1f}x")
    print(f"transitions kept {r.kept_share:.1%} (target >= 95%), missed {r.missed}")


if __name__ == "__main__":
    main()
