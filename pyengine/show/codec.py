"""The msgpack form of records, derived from their dataclass definitions.

`encode` and `decode` walk a record's fields and type hints: numbers, strings and booleans as
themselves, tuples as arrays, mappings as maps, ``X | None`` as nil or ``X``, numpy arrays as
``[shape, little-endian bytes]`` with the dtype the hint names, nested records as maps of
their fields. Nothing is spelled out per record, so a field added to a record is on the wire
at once; decoding checks every value against its hint and names the field that is wrong.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import types
import typing
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any, TypeVar

import msgpack
import numpy as np

T = TypeVar("T")

MAX_DEPTH = 16
"""How deeply any message may nest: records nest a few levels, a hostile message thousands
(which would exhaust Python's stack on decoding)."""


class CodecError(ValueError):
    """Bytes that are not the record asked for; the message names the field."""


@functools.cache
def _hints(cls: type) -> tuple[tuple[str, Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls))


@functools.cache
def _optional(cls: type) -> frozenset[str]:
    """Fields a message may leave out: those with a default in the record."""
    missing = dataclasses.MISSING
    return frozenset(
        f.name
        for f in dataclasses.fields(cls)
        if f.default is not missing or f.default_factory is not missing
    )


def _array_dtype(hint: Any) -> np.dtype[Any]:
    # npt.NDArray[np.float32] is ndarray[tuple[int, ...] | Any, dtype[float32]].
    args = typing.get_args(hint)
    dtype_args = typing.get_args(args[1]) if len(args) == 2 else ()
    return np.dtype(dtype_args[0] if dtype_args else np.float64)


Encoder = typing.Callable[[Any], Any]

_ENCODERS: dict[Any, Encoder] = {}


def _path(value: Any) -> Any:
    return None if value is None else str(value)


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _encoder(hint: Any) -> Encoder:
    """The function that makes a value of type ``hint`` plain, made once per type from its
    hints (walking the hints for every value cost 17 ms a tick of 100 dancers). It gives
    what `_walk` gives; a value not of its type goes to `_walk`."""
    try:
        return _ENCODERS[hint]
    except KeyError:
        pass
    except TypeError:  # an unhashable hint
        return lambda v: _walk(v, hint)
    enc: Encoder
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        fields: list[tuple[str, Encoder]] = []
        record = hint

        def enc(v: Any) -> Any:
            if type(v) is not record:
                return _walk(v, record)
            return {name: f(getattr(v, name)) for name, f in fields}

        _ENCODERS[hint] = enc  # first: a record may hold records of its own type
        fields += [(name, _encoder(h)) for name, h in _hints(hint)]
        return enc
    if origin is typing.Union or origin is types.UnionType:
        arms = [a for a in args if a is not type(None)]
        arm = _encoder(arms[0]) if len(arms) == 1 else (lambda v: _walk(v, Any))

        def enc(v: Any) -> Any:
            return None if v is None else arm(v)
    elif hint is np.ndarray or origin is np.ndarray:
        dtype = _array_dtype(hint).newbyteorder("<") if origin is np.ndarray else None

        def enc(v: Any) -> Any:
            if v is None:
                return None
            a = np.ascontiguousarray(v, dtype=dtype or np.asarray(v).dtype.newbyteorder("<"))
            return [list(a.shape), a.tobytes()]
    elif origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        item = _encoder(args[0])

        def enc(v: Any) -> Any:
            if not isinstance(v, (tuple, list)):
                return _walk(v, hint)
            return [item(x) for x in v]
    elif origin is tuple and args and args[-1] is not Ellipsis:
        items = [_encoder(a) for a in args]
        n = len(items)

        def enc(v: Any) -> Any:
            if not isinstance(v, (tuple, list)) or len(v) != n:
                return _walk(v, hint)
            return [f(x) for f, x in zip(items, v, strict=True)]
    elif origin in (Mapping, dict) and len(args) == 2:
        value = _encoder(args[1])

        def enc(v: Any) -> Any:
            if not isinstance(v, Mapping):
                return _walk(v, hint)
            return {str(k): value(x) for k, x in v.items()}
    elif hint is Path:
        enc = _path
    elif hint in (int, float, bool, str):
        enc = _scalar
    else:

        def enc(v: Any) -> Any:
            return _walk(v, hint)

    _ENCODERS[hint] = enc
    return enc


def to_plain(value: Any, hint: Any = Any) -> Any:
    """``value`` as msgpack-ready data, following ``hint``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _encoder(type(value))(value)
    return _walk(value, hint)


def _walk(value: Any, hint: Any = Any) -> Any:
    """`to_plain` reading the hints at every value: the definition the encoders follow."""
    if value is None:
        return None
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {name: _walk(getattr(value, name), h) for name, h in _hints(type(value))}
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        arms = [a for a in typing.get_args(hint) if a is not type(None)]
        return _walk(value, arms[0] if len(arms) == 1 else Any)
    if hint is np.ndarray or origin is np.ndarray or isinstance(value, np.ndarray):
        dtype = _array_dtype(hint) if origin is np.ndarray else np.asarray(value).dtype
        a = np.ascontiguousarray(value, dtype=dtype.newbyteorder("<"))
        return [list(a.shape), a.tobytes()]
    if isinstance(value, Mapping):
        args = typing.get_args(hint)
        vh = args[1] if len(args) == 2 else Any
        return {str(k): _walk(v, vh) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_walk(v, args[0]) for v in value]
        if args and len(args) == len(value):
            return [_walk(v, h) for v, h in zip(value, args, strict=True)]
        return [_walk(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, PurePath):
        return str(value)
    return value


def _fail(path: str, want: str, got: Any) -> CodecError:
    return CodecError(f"{path}: expected {want}, got {type(got).__name__} {got!r:.60}")


def from_plain(data: Any, hint: Any, path: str = "value") -> Any:
    """Data decoded by msgpack back to the type ``hint`` names, checked on the way (by the
    decoder made once for ``hint``, `_decoder`: it does what `_from_plain_walk` does)."""
    return _decoder(hint)(data, path)


Decoder = typing.Callable[[Any, str], Any]
_DECODERS: dict[Any, Decoder] = {}


def _decoder(hint: Any) -> Decoder:
    """The function that reads a value of type ``hint`` back, made once per type from its
    hints (walking them for every value cost 10 us a value: a show log's replay spent half
    its time there). Records, optionals, arrays, tuples and the scalars have their own; any
    other hint is walked."""
    try:
        return _DECODERS[hint]
    except KeyError:
        pass
    except TypeError:  # an unhashable hint
        return lambda d, p: _from_plain_walk(d, hint, p)
    dec: Decoder
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        record = hint
        fields: list[tuple[str, Decoder, bool]] = []

        def dec(d: Any, p: str) -> Any:
            if not isinstance(d, Mapping):
                raise _fail(p, f"a {record.__name__} map", d)
            out = {}
            for name, f, required in fields:
                if name in d:
                    out[name] = f(d[name], f"{p}.{name}")
                elif required:
                    raise CodecError(f"{p}.{name}: missing")
            return record(**out)

        _DECODERS[hint] = dec  # first: a record may hold records of its own type
        optional = _optional(record)
        fields += [(name, _decoder(h), name not in optional) for name, h in _hints(record)]
        return dec
    if (origin is typing.Union or origin is types.UnionType) and args:
        arms = [a for a in args if a is not type(None)]
        nullable = type(None) in args
        if len(arms) == 1:
            arm = _decoder(arms[0])

            def dec(d: Any, p: str) -> Any:
                if d is None:
                    if nullable:
                        return None
                    raise _fail(p, "a value", d)
                return arm(d, p)
        else:
            return lambda d, p: _from_plain_walk(d, hint, p)
    elif origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        item = _decoder(args[0])

        def dec(d: Any, p: str) -> Any:
            if not isinstance(d, (list, tuple)):
                raise _fail(p, "an array", d)
            return tuple(item(v, f"{p}[{i}]") for i, v in enumerate(d))
    elif origin is tuple and args:
        items = [_decoder(a) for a in args]
        n = len(items)

        def dec(d: Any, p: str) -> Any:
            if not isinstance(d, (list, tuple)):
                raise _fail(p, "an array", d)
            if len(d) != n:
                raise _fail(p, f"{n} items", d)
            return tuple(f(v, f"{p}[{i}]") for i, (f, v) in enumerate(zip(items, d, strict=True)))
    elif hint is float:

        def dec(d: Any, p: str) -> Any:
            if isinstance(d, bool) or not isinstance(d, (int, float)):
                raise _fail(p, "a number", d)
            return float(d)
    elif hint is int:

        def dec(d: Any, p: str) -> Any:
            if isinstance(d, bool) or not isinstance(d, int):
                raise _fail(p, "an integer", d)
            return d
    elif hint is str:

        def dec(d: Any, p: str) -> Any:
            if not isinstance(d, str):
                raise _fail(p, "a string", d)
            return d
    elif hint is bool:

        def dec(d: Any, p: str) -> Any:
            if not isinstance(d, bool):
                raise _fail(p, "a boolean", d)
            return d
    else:

        def dec(d: Any, p: str) -> Any:
            return _from_plain_walk(d, hint, p)

    _DECODERS[hint] = dec
    return dec


def _from_plain_walk(data: Any, hint: Any, path: str = "value") -> Any:
    """`from_plain` reading the hints at every value: the definition the decoders follow."""
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        args = typing.get_args(hint)
        if data is None:
            if type(None) in args:
                return None
            raise _fail(path, "a value", data)
        arms = [a for a in args if a is not type(None)]
        if len(arms) == 1:
            return from_plain(data, arms[0], path)
        return _any(data)
    if hint is Any:
        return _any(data)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(data, Mapping):
            raise _fail(path, f"a {hint.__name__} map", data)
        fields = {}
        for name, h in _hints(hint):
            if name in data:
                fields[name] = from_plain(data[name], h, f"{path}.{name}")
            elif name not in _optional(hint):
                raise CodecError(f"{path}.{name}: missing")
        return hint(**fields)
    if hint is np.ndarray or origin is np.ndarray:
        if not (isinstance(data, (list, tuple)) and len(data) == 2 and isinstance(data[1], bytes)):
            raise _fail(path, "[shape, bytes]", data)
        dtype = _array_dtype(hint).newbyteorder("<")
        try:
            a = np.frombuffer(data[1], dtype=dtype).reshape([int(n) for n in data[0]])
        except (ValueError, TypeError) as e:
            raise CodecError(f"{path}: bad array: {e}") from None
        out = a.astype(dtype.newbyteorder("="))
        out.flags.writeable = False
        return out
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(data, (list, tuple)):  # a tuple: free-form data read back
            raise _fail(path, "an array", data)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_plain(v, args[0], f"{path}[{i}]") for i, v in enumerate(data))
        if len(args) != len(data):
            raise _fail(path, f"{len(args)} items", data)
        return tuple(
            from_plain(v, h, f"{path}[{i}]")
            for i, (v, h) in enumerate(zip(data, args, strict=True))
        )
    if origin in (Mapping, dict) or hint in (Mapping, dict):
        args = typing.get_args(hint)
        vh = args[1] if len(args) == 2 else Any
        if not isinstance(data, Mapping):
            raise _fail(path, "a map", data)
        return types.MappingProxyType(
            {str(k): from_plain(v, vh, f"{path}[{k!r}]") for k, v in data.items()}
        )
    if hint is bool:
        if not isinstance(data, bool):
            raise _fail(path, "a boolean", data)
        return data
    if hint is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise _fail(path, "an integer", data)
        return data
    if hint is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            raise _fail(path, "a number", data)
        return float(data)
    if hint is str:
        if not isinstance(data, str):
            raise _fail(path, "a string", data)
        return data
    if hint is Path:
        if not isinstance(data, str):
            raise _fail(path, "a path", data)
        return Path(data)
    if hint is bytes:
        if not isinstance(data, bytes):
            raise _fail(path, "bytes", data)
        return data
    raise CodecError(f"{path}: no codec for {hint!r}")


def _any(data: Any) -> Any:
    # Free-form values (mode parameters): lists come back as tuples, maps read-only.
    if isinstance(data, list):
        return tuple(_any(v) for v in data)
    if isinstance(data, dict):
        return types.MappingProxyType({str(k): _any(v) for k, v in data.items()})
    return data


def pack(plain: Any) -> bytes:
    """Plain data (from `to_plain`) as msgpack bytes."""
    out = msgpack.packb(plain, use_bin_type=True)
    assert isinstance(out, bytes)
    return out


def encode(record: Any) -> bytes:
    """A record (any dataclass of this package) as msgpack bytes."""
    return pack(to_plain(record))


def unpack(data: bytes, *, max_bytes: int | None = None, max_items: int | None = None) -> Any:
    """msgpack bytes as plain data, or CodecError: a message over ``max_bytes``, nested
    deeper than `MAX_DEPTH` or holding more than ``max_items`` values in all is refused
    before it is decoded any further."""
    if max_bytes is not None and len(data) > max_bytes:
        raise CodecError(f"a message of {len(data)} bytes; at most {max_bytes} are read")
    try:
        plain = msgpack.unpackb(data, raw=False)
    except (msgpack.UnpackException, ValueError, TypeError) as e:
        raise CodecError(f"not msgpack: {e}") from None
    _check_shape(plain, max_items)
    return plain


def unpack_json(text: str, *, max_bytes: int, max_items: int) -> Any:
    """JSON text (a web page's message) as plain data, bounded as `unpack` bounds msgpack."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise CodecError(f"a message of {size} bytes; at most {max_bytes} are read")
    try:
        plain = json.loads(text)
    except (ValueError, RecursionError) as e:  # the parser recurses on nesting
        raise CodecError(f"not JSON: {str(e)[:80]}") from None
    _check_shape(plain, max_items)
    return plain


def _check_shape(plain: Any, max_items: int | None) -> None:
    """Depth and size bounds, walked without recursion (so no message can exhaust the stack)."""
    stack: list[tuple[Any, int]] = [(plain, 1)] if isinstance(plain, (list, dict)) else []
    items = 0
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise CodecError(f"nested deeper than {MAX_DEPTH} levels")
        children = value.values() if isinstance(value, dict) else value
        items += len(value)
        if max_items is not None and items > max_items:
            raise CodecError(f"more than {max_items} values in one message")
        stack.extend((c, depth + 1) for c in children if isinstance(c, (list, dict)))


def decode(cls: type[T], data: bytes) -> T:
    """msgpack bytes as a ``cls`` record, or CodecError naming the wrong field."""
    out: T = from_plain(unpack(data), cls, cls.__name__)
    return out
