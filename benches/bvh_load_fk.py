"""Benchmark: BVH load + global positions for every CMU salsa file, against public peers.

Run by hand (not a test): ``pip install -e '.[bench]' && python benches/bvh_load_fk.py``.
Peers, in the same run: pybvh 0.9.0 (the fastest correct public Python parser) and `bvh` 0.3
parsing plus a vectorised numpy FK. Also: single-core parse throughput (MB/s, a subprocess with
RAYON_NUM_THREADS=1) and FK throughput (joint transforms per second) from Euler channels and from
local quaternions. Prints per-file times (best of N) and the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import pyengine

# The `bvh` 0.3 + numpy peer is the same reference FK the tests check against.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.reference import reference_fk

if TYPE_CHECKING:
    from collections.abc import Callable

SALSA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh" / "cmu-salsa"


def best(fn: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def duet_load_fk(path: Path) -> np.ndarray:
    return pyengine.load_bvh(path).global_positions()


def pybvh_load_fk(path: Path) -> np.ndarray:
    import pybvh

    return pybvh.read_bvh_file(path, warn_on_world_up_disagreement=False).joint_positions()


def bvh03_load_fk(path: Path) -> np.ndarray:
    """`bvh` 0.3 parses; numpy does FK vectorised over frames (the tests' reference)."""
    return reference_fk(path.read_text())[1]


def single_core_parse(files: list[Path], repeat: int) -> dict[str, float]:
    """Parse throughput with one thread: run in a child process with RAYON_NUM_THREADS=1."""
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--parse-only", "--repeat", str(repeat), *map(str, files)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def parse_only(files: list[Path], repeat: int) -> None:
    total_bytes = sum(f.stat().st_size for f in files)
    texts = [f.read_bytes() for f in files]
    t = sum(best(lambda b=b: pyengine.loads_bvh(b), repeat) for b in texts)
    ms = [pyengine.loads_bvh(b) for b in texts]
    fk = sum(best(m.global_positions, repeat) for m in ms)
    joints = sum(m.num_frames * m.num_joints for m in ms)
    print(json.dumps({"mb_per_s": total_bytes / t / 1e6, "fk_per_s": joints / fk}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--parse-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    files = args.files or sorted(SALSA.glob("*.bvh"))
    if not files:
        sys.exit(f"no BVH files (looked in {SALSA})")
    if args.parse_only:
        parse_only(files, args.repeat)
        return

    peers: dict[str, Callable[[Path], np.ndarray]] = {"duet": duet_load_fk}
    for name, fn, module in [
        ("pybvh", pybvh_load_fk, "pybvh"),
        ("bvh03+numpy", bvh03_load_fk, "bvh"),
    ]:
        try:
            __import__(module)
            peers[name] = fn
        except ImportError:
            print(f"({name} not installed: pip install -e '.[bench]')")
    print(
        f"{len(files)} files, {sum(f.stat().st_size for f in files) / 1e6:.1f} MB, "
        f"{os.cpu_count()} cores, best of {args.repeat}"
    )
    header = f"{'file':<20}{'frames':>8}" + "".join(f"{p + ' ms':>16}" for p in peers)
    print(header)
    totals = dict.fromkeys(peers, 0.0)
    ratios: dict[str, list[float]] = {p: [] for p in peers if p != "duet"}
    for f in files:
        ref = duet_load_fk(f)
        row = f"{f.name:<20}{ref.shape[0]:>8}"
        times = {}
        for p, fn in peers.items():
            out = fn(f)
            err = float(np.abs(np.asarray(out)[:, : ref.shape[1]] - ref).max())
            assert err < 1e-4, f"{p} disagrees with duet on {f.name} by {err} m"
            times[p] = best(lambda fn=fn, f=f: fn(f), args.repeat)
            totals[p] += times[p]
            row += f"{times[p] * 1e3:>16.2f}"
        for p in ratios:
            ratios[p].append(times[p] / times["duet"])
        print(row)
    print(f"{'total':<28}" + "".join(f"{totals[p] * 1e3:>16.1f}" for p in peers))
    for p, r in ratios.items():
        print(
            f"duet vs {p}: {np.min(r):.1f}x to {np.max(r):.1f}x faster per file "
            f"(median {np.median(r):.1f}x, total {totals[p] / totals['duet']:.1f}x)"
        )

    print("target: >= 10x faster than pybvh per file")
    one = single_core_parse(files, args.repeat)
    print(f"parse on one core: {one['mb_per_s']:.0f} MB/s of BVH text (target >= 200)")
    print(f"FK from Euler channels on one core: {one['fk_per_s'] / 1e6:.1f} M joint transforms/s")
    ms = [pyengine.load_bvh(f) for f in files]
    chan = sum(best(m.global_positions, args.repeat) for m in ms)
    joints = sum(m.num_frames * m.num_joints for m in ms)
    print(f"FK from Euler channels, all cores: {joints / chan / 1e6:.1f} M joint transforms/s")
    local = [
        (m.parents.tolist(), m.local_rotations(), m.local_translations().astype(np.float32))
        for m in ms
    ]
    t = sum(best(lambda a=a: pyengine.forward_kinematics(*a), args.repeat) for a in local)
    print(
        f"FK from local quaternions, all cores: {joints / t / 1e6:.1f} M joint transforms/s "
        f"(target >= 50)"
    )


if __name__ == "__main__":
    main()
