"""Snapshots on the network: one msgpack map per tick, ``{"v", "snapshot", "telemetry"}``,
whose two records are encoded by `pyengine.show.codec` from their definitions in
`pyengine.records`. Decoding rebuilds the same immutable types the engine hands to
in-process subscribers, so a frontend does not care where it runs.
"""

from __future__ import annotations

from typing import Any

from pyengine.records import Telemetry, TickSnapshot
from pyengine.show.codec import CodecError, from_plain, pack, to_plain, unpack

WIRE_VERSION = 2
"""Bumped whenever a record's fields change meaning (new fields need no bump)."""


class WireError(ValueError):
    """A message that is not a Duet snapshot (or one from another wire version)."""


def encode(snapshot: TickSnapshot, telemetry: Telemetry) -> bytes:
    """One tick as a message."""
    msg: dict[str, Any] = {
        "v": WIRE_VERSION,
        "snapshot": to_plain(snapshot),
        "telemetry": to_plain(telemetry),
    }
    return pack(msg)


def decode(data: bytes) -> tuple[TickSnapshot, Telemetry]:
    """A message as ``(snapshot, telemetry)``, or WireError saying what is wrong."""
    try:
        m = unpack(data)
    except CodecError as e:
        raise WireError(f"not a Duet snapshot message: {e}") from e
    if not isinstance(m, dict) or m.get("v") != WIRE_VERSION:
        got = m.get("v") if isinstance(m, dict) else type(m).__name__
        raise WireError(f"snapshot wire version {got!r}, this frontend reads {WIRE_VERSION}")
    try:
        snap: TickSnapshot = from_plain(m.get("snapshot"), TickSnapshot, "snapshot")
        tel: Telemetry = from_plain(m.get("telemetry"), Telemetry, "telemetry")
    except (CodecError, TypeError) as e:
        raise WireError(f"malformed snapshot message: {e}") from e
    return snap, tel
