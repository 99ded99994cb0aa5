"""The show log's size an hour and its cost a tick, and how fast a log replays.

A show on the embedded graph (100 ticks/s) follows a performer take (wander, its 120 Hz
frames handed over as Motive's would be, the newest after each tick), headless and as fast as
it goes, for ``--minutes`` of show: once without a log, once with one (the same work, every
input and tick logged). Prints the log's bytes per hour of show, the tick's cost without and
with the log (and the difference as a share), then replays the log and says whether every
tick was bit-identical and how much faster than real time it ran.

    python benches/log.py [--minutes 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pyengine import load_bvh
from pyengine.library.data import default_graph
from pyengine.paths import default_data_dir


class TakeClient:
    """A NatNet client's face (what `follow` reads) over a take: the frame of the engine's
    time, at the take's own rate."""

    def __init__(self, path: Path, engine: Any) -> None:
        m = load_bvh(path)
        self.positions = m.global_positions().astype(np.float32)
        scale = 0.01 if float(np.ptp(self.positions[:, :, 1])) > 20 else 1.0
        self.positions *= scale
        self.scale = scale
        self.rate = 1.0 / m.frame_time
        self.rotations = m.local_rotations().astype(np.float32)
        self.translations = (m.local_translations() * 1.0).astype(np.float32)
        self.engine = engine
        self.names = tuple(m.joint_names)
        rest = m.global_positions()[0].astype(np.float32) * scale
        self.skeleton = type(
            "Skeleton",
            (),
            {
                "names": self.names,
                "parents": tuple(int(p) for p in m.parents),
                "offsets": np.asarray(m.offsets, dtype=np.float64) * scale,
                "rest_positions": staticmethod(lambda: rest),
            },
        )()

    def pose(self) -> Any:
        t = self.engine.tick * self.engine.graph.frame_time
        n = int(t * self.rate)
        p = self.positions[n % len(self.positions)]
        prev = self.positions[(n - 1) % len(self.positions)]
        v = (p[0, [0, 2]] - prev[0, [0, 2]]) * self.rate
        return type(
            "Pose",
            (),
            {
                "frame_number": n,
                "names": self.names,
                "root": (float(p[0, 0]), float(p[0, 1]), float(p[0, 2])),
                "velocity": (float(v[0]), float(v[1])),
                "positions": p,
                "local_rotations": self.rotations[n % len(self.positions)],
                "local_translations": self.translations[n % len(self.positions)] * self.scale,
                "timecode": 0,
                "timecode_subframe": 0,
            },
        )()

    def stats(self) -> None:
        return None

    def close(self) -> None:
        pass


def run(minutes: float, log_path: Path | None) -> tuple[float, int, Any]:
    from pyengine.show.config import Config
    from pyengine.show.server import Show
    from pyengine.show.settings import ensemble_of, graph_of, open_log, resolve

    options = {"mode": "avoid", "seed": 1, "log": None if log_path is None else str(log_path)}
    settings = resolve(Config(), options)
    graph = graph_of(settings)
    ensemble = ensemble_of(settings, graph)
    client = TakeClient(default_data_dir() / "wander.bvh", ensemble)
    log = None if log_path is None else open_log(settings, graph, ensemble)
    show = Show(ensemble, client=client, log=log)  # type: ignore[arg-type]
    if log is not None:
        # The engine thread's own share: the time in what the log asks of it each tick.
        spent = [0.0]
        inside = [False]
        real_write = log.write

        def write(record: Any) -> None:
            t = time.perf_counter()
            real_write(record)
            if not inside[0]:
                spent[0] += time.perf_counter() - t

        log.write = write  # type: ignore[method-assign]
        real_tick = show._log_tick

        def log_tick(snap: Any) -> None:
            t = time.perf_counter()
            inside[0] = True
            real_tick(snap)
            inside[0] = False
            spent[0] += time.perf_counter() - t

        show._log_sub.callback = log_tick
        log.spent = spent  # type: ignore[attr-defined]
    start = time.perf_counter()
    show.run(minutes * 60.0, realtime=False)
    took = time.perf_counter() - start
    ticks = ensemble.tick
    show.close()
    return took, ticks, log


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=20.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.duetlog"
        bare, ticks, _ = run(args.minutes, None)
        logged, ticks2, log = run(args.minutes, path)
        assert ticks == ticks2
        hours = ticks * default_graph().frame_time / 3600
        size = path.stat().st_size
        print(f"{ticks} ticks ({args.minutes:g} min of show), a performer frame a tick")
        print(
            f"  the log: {size / 1e6:.1f} MB, {size / hours / 1e6:.0f} MB an hour "
            f"({log.records} records, {log.packed / size:.1f}x smaller than packed)"
        )
        a, b = bare / ticks * 1e6, logged / ticks * 1e6
        own = log.spent[0] / ticks * 1e6
        period = default_graph().frame_time * 1e6
        print(
            f"  the engine's thread spends {own:.1f} us a tick on the log: "
            f"{100 * own / period:.2f}% of a tick's {period / 1000:g} ms in real time"
        )
        print(
            f"  run as fast as it goes (the log's thread compressing beside it): a tick "
            f"{a:.1f} us without the log, {b:.1f} us with it (+{100 * (b - a) / a:.0f}%)"
        )
        from pyengine.show.log import open_log
        from pyengine.show.replay import Replayer

        start = time.perf_counter()
        report = Replayer(open_log(path)).run()
        took = time.perf_counter() - start
        seconds = report.ticks * default_graph().frame_time
        same = "every tick bit-identical" if report.mismatch is None else str(report.mismatch)
        print(f"  replayed in {took:.1f} s ({seconds / took:.0f}x real time): {same}")


if __name__ == "__main__":
    main()
