"""The control channel's requests and replies, each defined once.

A request is a record; on the wire it is the map of its fields plus ``"cmd"``, the name in
`COMMANDS` (fields with a default may be left out). The show answers every request with a
`Reply`, an error one for anything it cannot parse or apply. Both sides encode and decode
through here, with `pyengine.show.codec`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pyengine.records import ModeSpec
from pyengine.show.codec import (
    CodecError,
    encode,
    from_plain,
    pack,
    to_plain,
    unpack,
    unpack_json,
)

MAX_REQUEST_BYTES = 64 * 1024
"""The largest request the show reads: a mode with its parameters is a few hundred bytes."""

MAX_REQUEST_ITEMS = 1024
"""The most values (map entries and list items, all levels together) one request may hold."""


@dataclass(frozen=True)
class SetMode:
    """Switch modes: ``name`` with ``params`` (the rest at their defaults), for ``dancer``
    (every dancer for None)."""

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)
    dancer: str | None = None


@dataclass(frozen=True)
class SetTarget:
    """Set the choreographer's point ``(x, z)`` meters, or clear it with None, for
    ``dancer`` (every dancer for None)."""

    target: tuple[float, float] | None
    dancer: str | None = None


@dataclass(frozen=True)
class Pause:
    """Stop the engine's clock."""


@dataclass(frozen=True)
class Resume:
    """Start the engine's clock again."""


@dataclass(frozen=True)
class Tap:
    """The operator tapped a downbeat (a ``tap`` clock sets its tempo from the taps)."""


@dataclass(frozen=True)
class Cue:
    """Put the beat clock's downbeat on now."""


@dataclass(frozen=True)
class MapGesture:
    """Make gesture ``name`` do ``action`` (an action's text, `pyengine.engine.gestures`), or only
    report it with None."""

    name: str
    action: str | None = None


@dataclass(frozen=True)
class GesturesOn:
    """Turn the gestures' actions on or off (gestures are still recognised and reported)."""

    on: bool


@dataclass(frozen=True)
class Modes:
    """Ask for every mode the engine can switch to, with its parameters (the core's table
    for the built-ins; a plugin's come without); changes nothing."""


@dataclass(frozen=True)
class Seek:
    """In a replay (`duet replay --frontend`): go to ``seconds`` into the show."""

    seconds: float


@dataclass(frozen=True)
class Speed:
    """In a replay: play at ``factor`` times real time (`PLAYBACK_SPEEDS` bounds it)."""

    factor: float


@dataclass(frozen=True)
class Step:
    """In a replay: pause, and go ``ticks`` ticks on (back, negative)."""

    ticks: int = 1


PLAYBACK_SPEEDS = (0.25, 4.0)
"""The slowest and fastest a replay plays."""


@dataclass(frozen=True)
class Status:
    """Ask for the state of ``dancer`` (the first for None); changes nothing."""

    dancer: str | None = None


Request = (
    SetMode
    | SetTarget
    | Pause
    | Resume
    | Tap
    | Cue
    | MapGesture
    | GesturesOn
    | Status
    | Modes
    | Seek
    | Speed
    | Step
)

COMMANDS: dict[str, type[Request]] = {
    "mode": SetMode,
    "target": SetTarget,
    "pause": Pause,
    "resume": Resume,
    "tap": Tap,
    "cue": Cue,
    "gesture": MapGesture,
    "gestures": GesturesOn,
    "status": Status,
    "modes": Modes,
    "seek": Seek,
    "speed": Speed,
    "step": Step,
}
_NAMES = {cls: name for name, cls in COMMANDS.items()}


@dataclass(frozen=True)
class Reply:
    """The show's answer: the engine's state after the request, or what went wrong."""

    ok: bool
    error: str | None = None
    tick: int | None = None
    """The engine's tick when the request was applied: what it changed is in the snapshots
    of every later tick (`RemoteEngine.latest` with ``after=tick``)."""
    mode: str | None = None
    paused: bool | None = None
    target: tuple[float, float] | None = None
    dancer: str | None = None
    """The dancer the reply's mode and target are of."""
    dancers: tuple[str, ...] = ()
    """Every dancer's name, in order."""
    modes: tuple[ModeSpec, ...] = ()
    """Every mode with its parameters, in answer to `Modes`."""


class ControlError(ValueError):
    """A request that cannot be read; the message says why."""


def request_map(request: Request) -> dict[str, Any]:
    """The request as the wire carries it: its fields and ``cmd``."""
    return {"cmd": _NAMES[type(request)], **to_plain(request)}


def encode_request(request: Request) -> bytes:
    return pack(request_map(request))


def request_from_plain(data: Any) -> Request:
    """A request from decoded data (a map with ``cmd``), or ControlError."""
    if not isinstance(data, dict) or "cmd" not in data:
        raise ControlError("a request is a map with a 'cmd'")
    body = dict(data)
    cmd = body.pop("cmd")
    cls = COMMANDS.get(cmd) if isinstance(cmd, str) else None
    if cls is None:
        raise ControlError(f"unknown command {cmd!r}; commands: {', '.join(COMMANDS)}")
    try:
        req: Request = from_plain(body, cls, cmd)
    except CodecError as e:
        raise ControlError(str(e)) from None
    extra = set(body) - set(cls.__dataclass_fields__)
    if extra:
        raise ControlError(f"{cmd}: unknown fields {', '.join(sorted(extra))}")
    return req


def decode_request(data: bytes) -> Request:
    """A request from the wire, or ControlError."""
    try:
        return request_from_plain(
            unpack(data, max_bytes=MAX_REQUEST_BYTES, max_items=MAX_REQUEST_ITEMS)
        )
    except CodecError as e:
        raise ControlError(str(e)) from None


def decode_request_json(text: str) -> tuple[Any, Request | ControlError]:
    """A request from a web page (JSON: the same map as on the wire, with an optional
    ``"id"`` that its reply echoes): the id, and the request or the error that names what is
    wrong with it (an unreadable message has no id)."""
    try:
        data = unpack_json(text, max_bytes=MAX_REQUEST_BYTES, max_items=MAX_REQUEST_ITEMS)
    except CodecError as e:
        return None, ControlError(str(e))
    ident = data.pop("id", None) if isinstance(data, dict) else None
    try:
        return ident, request_from_plain(data)
    except ControlError as e:
        return ident, e


def encode_reply(reply: Reply) -> bytes:
    return encode(reply)


def decode_reply(data: bytes) -> Reply:
    """A reply from the wire, or ControlError."""
    try:
        out: Reply = from_plain(unpack(data), Reply, "reply")
    except CodecError as e:
        raise ControlError(f"not a reply: {e}") from None
    return out
