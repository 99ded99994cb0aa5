"""Snapshots on the network: one msgpack map per tick, ``{"v", "snapshot", "telemetry"}``,
whose two records are encoded by `pyengine.show.codec` from their definitions in
`pyengine.records`. Decoding rebuilds the same immutable types the engine hands to
in-process subscribers, so a frontend does not care where it runs.
"""

from __future__ import annotations

from pyengine.records import Telemetry, TickSnapshot
from pyengine.show.codec import CodecError, from_plain, pack, to_plain, unpack

WIRE_VERSION = 2
"""Bumped whenever a record's fields change meaning (new fields need no bump)."""


class WireError(ValueError):
    """A message that is not a Duet snapshot (or one from another wire version)."""


def encode(snapshot: TickSnapshot, telemetry: Telemetry) -> bytes:
    """One tick as a message."""
    return assemble(pack_snapshot(snapshot), telemetry)


def pack_snapshot(snapshot: TickSnapshot) -> bytes:
    """A snapshot packed alone: the show packs each tick once, for the wire and the log."""
    return pack_dancers(snapshot)[0]


_EMPTY_OTHERS = pack("others") + pack([])


def pack_dancers(snapshot: TickSnapshot) -> tuple[bytes, list[bytes]]:
    """``snapshot`` packed whole, and each of its dancers packed alone (the whole's bytes
    made from theirs: ``others`` is a snapshot's last field, so the first dancer's map ends
    with its empty list, which the others' maps, packed, replace)."""
    alone = [pack(to_plain(d if not d.others else d.with_others(()))) for d in snapshot.dancers]
    if len(alone) == 1:
        return alone[0], alone
    lead = alone[0]
    if not lead.endswith(_EMPTY_OTHERS):  # never, while others is the last field
        return pack(to_plain(snapshot)), alone
    n = len(alone) - 1
    head = bytes([0x90 | n]) if n < 16 else b"\xdc" + n.to_bytes(2, "big")
    return lead[:-1] + head + b"".join(alone[1:]), alone


_HEAD = b"\x83" + pack("v") + pack(WIRE_VERSION) + pack("snapshot")
"""A map of three entries, the version, then the snapshot's key (msgpack concatenates)."""


def assemble(snapshot: bytes, telemetry: Telemetry) -> bytes:
    """The message of a snapshot already packed (`pack_snapshot`) and ``telemetry``: the same
    bytes as packing the map ``{"v", "snapshot", "telemetry"}`` whole."""
    return _HEAD + snapshot + pack("telemetry") + pack(to_plain(telemetry))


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
