"""Benchmark: a tick of 100 dancers on the wire (issue 30), by hand: ``python benches/wire.py``.

The snapshot of an ensemble of 100 dancers (the documented maximum) with its telemetry, made
plain by the encoders `pyengine.show.codec` makes once per type against the walk that reads
the type hints at every value (the definition the encoders follow), in the same run; then
packed (msgpack) and decoded back, as a frontend does.
"""

from __future__ import annotations

import time

from pyengine._core import DOWNSTAGE
from pyengine.engine.ensemble import Ensemble
from pyengine.library.data import default_graph
from pyengine.records import Telemetry
from pyengine.show import codec
from pyengine.show.wire import decode, encode


def timed(f: object, reps: int) -> float:
    t = time.perf_counter()
    for _ in range(reps):
        f()  # type: ignore[operator]
    return (time.perf_counter() - t) / reps


def main() -> None:
    ens = Ensemble.create(default_graph(), 100)
    for _ in range(50):
        snap = ens.step(1)
    tel = Telemetry(100.0, 100.0, False, ens.stage, None, (), None, None, "bench", tuple(DOWNSTAGE))
    reps = 50
    made = timed(lambda: codec.to_plain(snap), reps)
    walked = timed(lambda: codec._walk(snap), reps)
    assert codec.to_plain(snap) == codec._walk(snap)
    whole = timed(lambda: encode(snap, tel), reps)
    message = encode(snap, tel)
    back = timed(lambda: decode(message), reps)
    print(f"a tick of {len(snap.dancers)} dancers, {len(message)} bytes on the wire")
    print(
        f"  plain: {made * 1e3:.2f} ms by the encoders made once, {walked * 1e3:.2f} ms walking "
        f"the hints ({walked / made:.1f}x)"
    )
    print(f"  encoded whole (plain + msgpack) {whole * 1e3:.2f} ms; decoded {back * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
