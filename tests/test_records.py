"""Records defined once: every field of every record survives the wire, by construction from
the records' own type hints (so a new field is covered the day it is added); bad messages name
the field; the control channel's requests and replies round-trip the same way."""

from __future__ import annotations

import collections.abc
import dataclasses
import random
import types
import typing
from typing import Any

import msgpack
import numpy as np
import pytest

from pyengine import records
from pyengine.show import codec, control, log, wire

RECORDS = [
    records.Decision,
    records.PerformerState,
    records.TickSnapshot,
    records.NatNetStats,
    records.Telemetry,
    records.ParamSpec,
    control.SetMode,
    control.SetTarget,
    control.Pause,
    control.Reply,
    control.Seek,
    control.Step,
    records.PlaybackState,
    *log.KINDS.values(),
]


def generate(hint: Any, rng: random.Random, none: bool, depth: int = 0) -> Any:
    """A random value of the type ``hint`` names (``none``: optional fields left empty);
    ``depth`` counts the records it is inside (a snapshot holds snapshots: they thin out)."""
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        arms = [a for a in typing.get_args(hint) if a is not type(None)]
        return None if none else generate(arms[0], rng, none, depth)
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return hint(
            **{
                f.name: generate(hints[f.name], rng, none, depth + 1)
                for f in dataclasses.fields(hint)
            }
        )
    if origin is np.ndarray:
        dtype = typing.get_args(typing.get_args(hint)[1])[0]
        shape = (rng.randint(1, 30), rng.choice([3, 4]))
        a = np.random.default_rng(rng.randint(0, 1 << 30)).standard_normal(shape).astype(dtype)
        a.flags.writeable = False
        return a
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            most = 6 if depth < 2 else 0
            return tuple(generate(args[0], rng, none, depth) for _ in range(rng.randint(0, most)))
        return tuple(generate(a, rng, none, depth) for a in args)
    if origin is collections.abc.Mapping:
        return types.MappingProxyType({f"p{i}": rng.uniform(-5, 5) for i in range(3)})
    if hint is bool:
        return rng.random() < 0.5
    if hint is int:
        return rng.randint(-(2**40), 2**40)
    if hint is float:
        return rng.uniform(-1e6, 1e6)
    if hint is str:
        return "".join(rng.choice("abcé ñ:/") for _ in range(rng.randint(0, 12)))
    if hint is bytes:
        return rng.randbytes(rng.randint(0, 40))
    if hint is Any:
        return rng.choice([None, 3, -2.5, "x", (1, "y")])
    raise AssertionError(f"the test cannot generate {hint!r}: teach it")


def same(a: Any, b: Any, path: str) -> None:
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype, path
        np.testing.assert_array_equal(a, b, err_msg=path)
        assert not b.flags.writeable, path
    elif isinstance(a, typing.Mapping):
        assert dict(a) == dict(b), path
    elif isinstance(a, tuple):
        assert isinstance(b, tuple), path
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{path}[{i}]")
    else:
        assert a == b, path
        assert type(a) is type(b), f"{path}: {type(a)} != {type(b)}"


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("none", [False, True], ids=["filled", "empty"])
def test_every_field_of_every_record_round_trips(cls: type, none: bool) -> None:
    rng = random.Random(hash((cls.__name__, none)) & 0xFFFF)
    for _ in range(20):
        value = generate(cls, rng, none)
        back = codec.decode(cls, codec.encode(value))
        same(value, back, cls.__name__)


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_the_compiled_encoders_give_what_walking_the_hints_gives(cls: type) -> None:
    # The encoders made once per type (for speed: 100 dancers) against the walk that reads
    # the hints at every value, on random records and on numpy scalars in plain fields.
    rng = random.Random(hash(cls.__name__) & 0xFFFF)
    for none in (False, True):
        for _ in range(20):
            value = generate(cls, rng, none)
            assert codec.to_plain(value) == codec._walk(value)
    snap = generate(records.TickSnapshot, rng, False)
    odd = dataclasses.replace(snap, time=np.float32(1.5), tick=np.int64(7))
    plain = codec.to_plain(odd)
    assert plain == codec._walk(odd)
    assert type(plain["time"]) is float
    assert type(plain["tick"]) is int


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_the_compiled_decoders_read_what_walking_the_hints_reads(cls: type) -> None:
    # The decoders made once per type (a log's replay reads a record a tick) against the walk
    # that reads the hints at every value: the same records, and the same errors.
    rng = random.Random(hash(cls.__name__) & 0xFF)
    for none in (False, True):
        for _ in range(10):
            plain = msgpack.unpackb(codec.encode(generate(cls, rng, none)), raw=False)
            same(codec._from_plain_walk(plain, cls), codec.from_plain(plain, cls), cls.__name__)
            broken = dict(plain)
            if not broken:
                continue  # a record without fields: nothing to break
            key = rng.choice(sorted(broken))
            for bad in ("?", 1.5, [], None):
                broken[key] = bad
                errors = []
                for read in (codec._from_plain_walk, codec.from_plain):
                    try:
                        read(broken, cls)
                        errors.append(None)
                    except (codec.CodecError, TypeError) as e:
                        errors.append(str(e))
                assert errors[0] == errors[1], (cls.__name__, key, bad)


def test_a_snapshot_message_round_trips_whole() -> None:
    rng = random.Random(7)
    snap = generate(records.TickSnapshot, rng, False)
    tel = generate(records.Telemetry, rng, False)
    back, tel2 = wire.decode(wire.encode(snap, tel))
    same(snap, back, "snapshot")
    same(tel, tel2, "telemetry")


def test_bad_messages_name_the_field() -> None:
    rng = random.Random(3)
    snap = codec.to_plain(generate(records.TickSnapshot, rng, False))
    tel = codec.to_plain(generate(records.Telemetry, rng, False))
    snap["performer"]["age"] = "old"
    raw = msgpack.packb({"v": wire.WIRE_VERSION, "snapshot": snap, "telemetry": tel})
    with pytest.raises(wire.WireError, match=r"snapshot\.performer\.age: expected a number"):
        wire.decode(raw)
    del tel["stage"]
    snap["performer"]["age"] = 1.0
    raw = msgpack.packb({"v": wire.WIRE_VERSION, "snapshot": snap, "telemetry": tel})
    with pytest.raises(wire.WireError, match=r"telemetry\.stage: missing"):
        wire.decode(raw)
    with pytest.raises(wire.WireError, match="wire version 1"):
        wire.decode(msgpack.packb({"v": 1}))
    with pytest.raises(wire.WireError, match="not a Duet snapshot"):
        wire.decode(b"\xc1garbage")


def test_control_requests_on_the_wire() -> None:
    for req in (
        control.SetMode("seek", {"radius": 0.3}),
        control.SetTarget((1.0, -2.0)),
        control.SetTarget(None),
        control.Pause(),
        control.Resume(),
        control.Status(),
    ):
        assert control.decode_request(control.encode_request(req)) == req
    # The map form other tools send (and older frontends did) is the same request.
    raw = msgpack.packb({"cmd": "mode", "name": "avoid"})
    assert control.decode_request(raw) == control.SetMode("avoid", {})
    for bad, why in (
        ({"cmd": "dance"}, "unknown command 'dance'"),
        ({"name": "x"}, "a map with a 'cmd'"),
        ({"cmd": "target", "target": "here"}, r"target\.target: expected an array"),
        ({"cmd": "pause", "now": True}, "unknown fields now"),
        ([1, 2], "a map with a 'cmd'"),
    ):
        with pytest.raises(control.ControlError, match=why):
            control.decode_request(msgpack.packb(bad))
    with pytest.raises(control.ControlError, match="not msgpack"):
        control.decode_request(b"\xc1")
