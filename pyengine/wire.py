"""Snapshots on the network: a compact msgpack encoding of `TickSnapshot` plus telemetry.

A message is one msgpack map: the snapshot's fields (arrays as raw little-endian bytes with
their shape), the skeletons' parent indices (so a frontend can draw bones without the graph),
and `Telemetry`: the tick rate aimed at and achieved, whether the engine is paused, and the
NatNet statistics when a live performer feeds it. Decoding rebuilds the same immutable types
the engine hands to in-process subscribers, so a frontend does not care where it runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import msgpack
import numpy as np
import numpy.typing as npt

from pyengine.engine import Decision, PerformerState, TickSnapshot
from pyengine.natnet.client import NatNetStats

WIRE_VERSION = 1


@dataclass(frozen=True)
class Telemetry:
    """What a frontend shows besides the snapshot."""

    target_rate: float
    """Ticks per second the engine keeps (the graph's frame rate)."""
    actual_rate: float
    """Ticks per second over the last second."""
    paused: bool
    parents: tuple[int, ...]
    """The dancer's skeleton: parent index per joint (-1 for the root)."""
    performer_parents: tuple[int, ...] | None
    """The performer's skeleton, when a whole pose is known."""
    natnet: NatNetStats | None
    source: str
    """Where the performer comes from: "none", "natnet HOST:PORT", "replay TAKE"."""


def _array(a: npt.NDArray[Any] | None) -> list[Any] | None:
    if a is None:
        return None
    c = np.ascontiguousarray(a, dtype="<f4")
    return [list(c.shape), c.tobytes()]


def _unarray(v: list[Any] | None) -> npt.NDArray[np.float32] | None:
    if v is None:
        return None
    shape, raw = v
    a = np.frombuffer(raw, dtype="<f4").reshape(shape).astype(np.float32)
    a.flags.writeable = False
    return a


def _plain(value: Any) -> Any:
    # Mode parameters are numbers, strings, booleans or tuples of them.
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def encode(snapshot: TickSnapshot, telemetry: Telemetry) -> bytes:
    s = snapshot
    p = s.performer
    d = s.decision
    msg = {
        "v": WIRE_VERSION,
        "tick": s.tick,
        "time": s.time,
        "positions": _array(s.positions),
        "rotations": _array(s.rotations),
        "root": list(s.root),
        "heading": s.heading,
        "velocity": list(s.velocity),
        "performer": None
        if p is None
        else {
            "position": list(p.position),
            "velocity": list(p.velocity),
            "age": p.age,
            "stale": p.stale,
            "pose": _array(p.pose),
        },
        "target": None if s.target is None else list(s.target),
        "arrived": s.arrived,
        "mode": s.mode,
        "mode_params": {k: _plain(v) for k, v in s.mode_params.items()},
        "decision": None
        if d is None
        else {
            "tick": d.tick,
            "mode": d.mode,
            "candidates": list(d.candidates),
            "scores": [float(x) for x in d.scores],
            "chosen": d.chosen,
            "reason": d.reason,
        },
        "edge": s.edge,
        "frame": s.frame,
        "clip": s.clip,
        "measure": s.measure,
        "beat_phase": s.beat_phase,
        "note": s.note,
        "telemetry": {
            "target_rate": telemetry.target_rate,
            "actual_rate": telemetry.actual_rate,
            "paused": telemetry.paused,
            "parents": list(telemetry.parents),
            "performer_parents": None
            if telemetry.performer_parents is None
            else list(telemetry.performer_parents),
            "natnet": None if telemetry.natnet is None else dataclasses.asdict(telemetry.natnet),
            "source": telemetry.source,
        },
    }
    out = msgpack.packb(msg, use_bin_type=True)
    assert isinstance(out, bytes)
    return out


class WireError(ValueError):
    """A message that is not a Duet snapshot (or one from another wire version)."""


def decode(data: bytes) -> tuple[TickSnapshot, Telemetry]:
    try:
        m = msgpack.unpackb(data, raw=False)
    except (msgpack.UnpackException, ValueError) as e:
        raise WireError(f"not a Duet snapshot message: {e}") from e
    if not isinstance(m, dict) or m.get("v") != WIRE_VERSION:
        got = m.get("v") if isinstance(m, dict) else type(m).__name__
        raise WireError(f"snapshot wire version {got!r}, this frontend reads {WIRE_VERSION}")
    try:
        p = m["performer"]
        d = m["decision"]
        t = m["telemetry"]
        positions = _unarray(m["positions"])
        rotations = _unarray(m["rotations"])
        assert positions is not None
        assert rotations is not None
        snap = TickSnapshot(
            tick=int(m["tick"]),
            time=float(m["time"]),
            positions=positions,
            rotations=rotations,
            root=tuple(m["root"]),
            heading=float(m["heading"]),
            velocity=tuple(m["velocity"]),
            performer=None
            if p is None
            else PerformerState(
                position=tuple(p["position"]),
                velocity=tuple(p["velocity"]),
                age=float(p["age"]),
                stale=bool(p["stale"]),
                pose=_unarray(p["pose"]),
            ),
            target=None if m["target"] is None else tuple(m["target"]),
            arrived=bool(m["arrived"]),
            mode=str(m["mode"]),
            mode_params=MappingProxyType(
                {k: tuple(v) if isinstance(v, list) else v for k, v in m["mode_params"].items()}
            ),
            decision=None
            if d is None
            else Decision(
                tick=int(d["tick"]),
                mode=str(d["mode"]),
                candidates=tuple(d["candidates"]),
                scores=tuple(d["scores"]),
                chosen=int(d["chosen"]),
                reason=str(d["reason"]),
            ),
            edge=int(m["edge"]),
            frame=int(m["frame"]),
            clip=str(m["clip"]),
            measure=m["measure"],
            beat_phase=m["beat_phase"],
            note=m["note"],
        )
        tel = Telemetry(
            target_rate=float(t["target_rate"]),
            actual_rate=float(t["actual_rate"]),
            paused=bool(t["paused"]),
            parents=tuple(t["parents"]),
            performer_parents=None
            if t["performer_parents"] is None
            else tuple(t["performer_parents"]),
            natnet=None if t["natnet"] is None else NatNetStats(**t["natnet"]),
            source=str(t["source"]),
        )
    except (KeyError, TypeError, ValueError, AssertionError) as e:
        raise WireError(f"malformed snapshot message: {type(e).__name__}: {e}") from e
    return snap, tel
