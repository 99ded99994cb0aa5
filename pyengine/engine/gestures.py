"""Gestures: recordings of key movements, and the actions they trigger on stage.

A recording (`GestureRecording`) keeps what was captured, the skeleton (joint names and rest
positions) and the global positions of every frame, so a template can be read again by any
later version of the core's spotter (`pyengine._core.GestureTemplate`). It is saved as a
``.npz`` file (numpy's own archive) named after the gesture; several recordings of one gesture
(``arms_up.npz``, ``arms_up-2.npz``) are all its templates, which helps the spotter take the
gesture from whatever stance it is made in.

An action says what a recognised gesture does, in one short text used alike by the command
line (``--gesture arms_up=mode:echo``), the setup file (``[gestures.actions]``) and the
control channel:

- ``mode:NAME`` or ``mode:NAME,PARAM=VALUE,...``: switch modes;
- ``param:NAME=VALUE``: set a parameter of the mode now playing;
- ``target:performer``: the choreographer's target where the performer stands;
- ``target:pointed``: where the performer points (the line from their head through the hand
  further from their body, down to the floor, kept on the stage);
- ``target:clear``, ``pause``, ``resume``, ``none`` (recognised and reported only).
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
import numpy.typing as npt

from pyengine import _core

if TYPE_CHECKING:
    from collections.abc import Sequence


SUFFIX = ".npz"
"""A recording's file suffix."""

MAX_RECORDING_BYTES = 64 << 20
"""Most bytes a recording may unpack to: minutes of a 100-joint skeleton at 120 fps, where a
gesture is seconds (a small compressed file could otherwise unpack to gigabytes)."""


class GestureError(ValueError):
    """A recording or an action that cannot be used; the message names it and why."""


@dataclass(frozen=True)
class GestureRecording:
    """One recording of a gesture: the skeleton and its global positions, frame by frame."""

    name: str
    joint_names: tuple[str, ...]
    rest: npt.NDArray[np.float32]
    """Rest positions (J, 3), the skeleton standing: their height is the body's size."""
    positions: npt.NDArray[np.float32]
    """Global positions (F, J, 3), in the rest positions' unit."""
    frame_time: float
    source: str = ""
    """Where it was recorded from: a BVH file and its seconds, or a NatNet server."""
    threshold: float | None = None
    """The score under which it matches (None: the core's default for it)."""
    root: int = 0
    """The pelvis joint."""

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\=:,") or self.name != self.name.strip():
            raise GestureError(
                f"gesture name {self.name!r}: use letters, digits, '_' or '-' (no '/', '=', "
                "':', ',' or spaces at the ends)"
            )
        j = len(self.joint_names)
        if (
            self.rest.shape != (j, 3)
            or self.positions.ndim != 3
            or self.positions.shape[1:]
            != (
                j,
                3,
            )
        ):
            raise GestureError(
                f"gesture {self.name!r}: {j} joints, rest {self.rest.shape}, positions "
                f"{self.positions.shape} do not agree"
            )
        if not 0 <= self.root < j:
            raise GestureError(
                f"gesture {self.name!r}: root {self.root} is not one of its {j} joints"
            )

    @property
    def duration(self) -> float:
        return len(self.positions) * self.frame_time

    def template(self) -> _core.GestureTemplate:
        """The core's template of this recording (GestureError if it cannot be read)."""
        try:
            return _core.GestureTemplate(
                self.name,
                list(self.joint_names),
                self.rest,
                self.positions,
                self.frame_time,
                self.threshold,
                self.root,
            )
        except ValueError as e:
            raise GestureError(f"{self.source or self.name}: {e}") from None

    def save(self, path: str | Path) -> Path:
        """Write it atomically (a temporary file beside it, then a rename)."""
        out = Path(path)
        fd, tmp = tempfile.mkstemp(dir=out.resolve().parent, prefix=f".{out.name}.", suffix=SUFFIX)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(
                    f,
                    name=np.array(self.name),
                    joint_names=np.array(self.joint_names),
                    rest=self.rest,
                    positions=self.positions,
                    frame_time=np.array(self.frame_time),
                    source=np.array(self.source),
                    threshold=np.array(np.nan if self.threshold is None else self.threshold),
                    root=np.array(self.root),
                )
            Path(tmp).replace(out)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return out

    @classmethod
    def load(cls, path: str | Path) -> GestureRecording:
        """A recording from its file, or GestureError naming the file and what is wrong."""
        p = Path(path)
        try:
            z = _read_npz(p)
            threshold = _scalar(z, "threshold", "f")
            return cls(
                name=_scalar(z, "name", "U"),
                joint_names=tuple(str(n) for n in _array(z, "joint_names", "U", 1)),
                rest=_array(z, "rest", "f", 2).astype(np.float32),
                positions=_array(z, "positions", "f", 3).astype(np.float32),
                frame_time=_scalar(z, "frame_time", "f"),
                source=_scalar(z, "source", "U"),
                threshold=None if math.isnan(threshold) else threshold,
                root=_scalar(z, "root", "i"),
            )
        except GestureError as e:
            raise GestureError(f"{p}: {e}") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise GestureError(f"{p}: not a gesture recording ({e})") from None


def _read_npz(path: Path) -> dict[str, npt.NDArray[Any]]:
    """The arrays of a ``.npz`` file, each header checked against the bytes it holds before
    anything is allocated (numpy's own reader allocates what a header claims: a 4 TB shape,
    a 2 GB zip bomb), the whole bounded by `MAX_RECORDING_BYTES`."""
    out: dict[str, npt.NDArray[Any]] = {}
    with zipfile.ZipFile(path) as zf:
        members = zf.infolist()
        unpacked = sum(m.file_size for m in members)
        if unpacked > MAX_RECORDING_BYTES:
            raise GestureError(
                f"unpacks to {unpacked} bytes; a recording is at most {MAX_RECORDING_BYTES}"
            )
        for m in members:
            with zf.open(m) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
                if dtype.hasobject:
                    raise GestureError(f"{m.filename} holds Python objects, not numbers or text")
                size = math.prod(shape) * dtype.itemsize
                if f.tell() + size != m.file_size:
                    raise GestureError(
                        f"{m.filename} says {shape} of {dtype} ({size} bytes) but holds "
                        f"{m.file_size - f.tell()}"
                    )
                data = np.frombuffer(f.read(size), dtype=dtype)
            out[m.filename.removesuffix(".npy")] = data.reshape(
                shape, order="F" if fortran else "C"
            )
    return out


def _array(z: Mapping[str, npt.NDArray[Any]], key: str, kind: str, ndim: int) -> npt.NDArray[Any]:
    """``z[key]`` if it has ``ndim`` dimensions of numbers (``kind`` "f", "i") or text ("U")."""
    if key not in z:
        raise GestureError(f"no {key!r} in it")
    a = z[key]
    kinds = {"f": "fiu", "i": "iu", "U": "U"}[kind]
    if a.ndim != ndim or a.dtype.kind not in kinds:
        what = {"f": "numbers", "i": "whole numbers", "U": "text"}[kind]
        raise GestureError(f"{key!r} is {a.dtype} of shape {a.shape}, not {ndim}-d {what}")
    return a


@overload
def _scalar(z: Mapping[str, npt.NDArray[Any]], key: str, kind: Literal["f"]) -> float: ...
@overload
def _scalar(z: Mapping[str, npt.NDArray[Any]], key: str, kind: Literal["i"]) -> int: ...
@overload
def _scalar(z: Mapping[str, npt.NDArray[Any]], key: str, kind: Literal["U"]) -> str: ...
def _scalar(z: Mapping[str, npt.NDArray[Any]], key: str, kind: str) -> float | int | str:
    """``z[key]`` as one number or one text (an array of them is refused)."""
    v = _array(z, key, kind, 0)[()]
    return str(v) if kind == "U" else int(v) if kind == "i" else float(v)


def load_recordings(*sources: str | Path) -> list[GestureRecording]:
    """Recordings from files and folders (every ``*.npz`` inside, sorted)."""
    out = []
    for s in sources:
        p = Path(s)
        if p.is_dir():
            files = sorted(p.glob(f"*{SUFFIX}"))
            if not files:
                raise GestureError(f"{p}: no gesture recordings (*{SUFFIX}) in this folder")
        elif p.is_file():
            files = [p]
        else:
            raise GestureError(f"{p}: no such file or folder")
        out += [GestureRecording.load(f) for f in files]
    return out


def free_path(folder: str | Path, name: str) -> Path:
    """``NAME.npz`` in ``folder``, or ``NAME-2.npz`` and on if taken (another recording of the
    same gesture, never overwriting one)."""
    d = Path(folder)
    p = d / f"{name}{SUFFIX}"
    k = 2
    while p.exists():
        p = d / f"{name}-{k}{SUFFIX}"
        k += 1
    return p


def rest_positions(motion: _core.Motion) -> npt.NDArray[np.float32]:
    """A take's rest positions (J, 3): the offsets summed down the tree."""
    rest = np.zeros((motion.num_joints, 3))
    for i, p in enumerate(motion.parents):
        rest[i] = motion.offsets[i] + (rest[p] if p >= 0 else 0.0)
    return rest.astype(np.float32)


def record_from_motion(
    motion: _core.Motion, name: str, start: float, end: float, source: str = ""
) -> GestureRecording:
    """The recording of seconds ``start`` to ``end`` of a take."""
    ft = motion.frame_time
    if not (math.isfinite(start) and math.isfinite(end)):
        raise GestureError(f"{source or name}: seconds {start:g} to {end:g} are not finite")
    inside = 0.0 <= start <= end <= motion.num_frames * ft
    a, b = (round(start / ft), round(end / ft) + 1) if inside else (0, 0)
    if not (0 <= a < b <= motion.num_frames):
        raise GestureError(
            f"{source or name}: seconds {start:g} to {end:g} are not within the take's "
            f"{motion.duration:.2f} s"
        )
    root = _core.carrier_joint([motion])
    rec = GestureRecording(
        name,
        tuple(motion.joint_names),
        rest_positions(motion),
        np.ascontiguousarray(motion.global_positions()[a:b]),
        ft,
        f"{source} {start:g}-{end:g} s" if source else f"{start:g}-{end:g} s",
        root=root,
    )
    rec.template()  # refuse now what the spotter could not read
    return rec


def trim_still(
    positions: npt.NDArray[np.float32], rest: npt.NDArray[np.float32], frame_time: float
) -> tuple[int, int]:
    """The frames ``a:b`` between the first and the last movement of a recording: where the
    joints' mean speed is at least the core's stillness (`pyengine._core.STILL_SPEED` body
    sizes a second). ``(0, 0)`` if it never moves."""
    size = float(np.ptp(rest[:, 1])) or 1.0
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=2).mean(axis=1) / frame_time / size
    moving = np.flatnonzero(speed >= _core.STILL_SPEED)
    if len(moving) == 0:
        return (0, 0)
    return (int(moving[0]), int(moving[-1]) + 2)


# -- actions ----------------------------------------------------------------------------------

ACTIONS = ("mode", "param", "target", "pause", "resume", "none")
"""The kinds of action, as the text of one starts."""
TARGETS = ("performer", "pointed", "clear")


@dataclass(frozen=True)
class GestureAction:
    """What a recognised gesture does (module docs); ``str()`` gives its text back."""

    kind: str
    mode: str | None = None
    params: Mapping[str, float] = field(default_factory=dict)
    target: str | None = None

    def __str__(self) -> str:
        if self.kind == "mode":
            extra = "".join(f",{k}={v:g}" for k, v in self.params.items())
            return f"mode:{self.mode}{extra}"
        if self.kind == "param":
            (k, v), *_ = self.params.items()
            return f"param:{k}={v:g}"
        if self.kind == "target":
            return f"target:{self.target}"
        return self.kind


def parse_action(text: str) -> GestureAction:
    """An action from its text (module docs), or GestureError saying what is wrong."""
    kind, _, rest = text.strip().partition(":")
    bad = f"gesture action {text!r}"

    def pairs(body: str) -> dict[str, float]:
        out = {}
        for item in filter(None, (x.strip() for x in body.split(","))):
            k, eq, v = item.partition("=")
            try:
                if not eq or not k.strip():
                    raise ValueError
                out[k.strip()] = float(v)
            except ValueError:
                raise GestureError(f"{bad}: {item!r} is not NAME=NUMBER") from None
        return out

    if kind == "mode":
        name, _, params = rest.partition(",")
        if not name.strip():
            raise GestureError(f"{bad}: say which mode, mode:NAME")
        return GestureAction("mode", mode=name.strip(), params=pairs(params))
    if kind == "param":
        p = pairs(rest)
        if len(p) != 1:
            raise GestureError(f"{bad}: give one parameter, param:NAME=VALUE")
        return GestureAction("param", params=p)
    if kind == "target":
        if rest.strip() not in TARGETS:
            raise GestureError(f"{bad}: the target is one of {', '.join(TARGETS)}")
        return GestureAction("target", target=rest.strip())
    if kind in ("pause", "resume", "none") and not rest:
        return GestureAction(kind)
    raise GestureError(
        f"{bad}: expected mode:NAME[,P=V...], param:NAME=VALUE, target:"
        f"{'|'.join(TARGETS)}, pause, resume or none"
    )


def parse_actions(mapping: Mapping[str, str] | Sequence[str]) -> dict[str, GestureAction]:
    """Actions by gesture name from a mapping or from ``NAME=ACTION`` texts."""
    items: list[tuple[str, str]] = []
    if isinstance(mapping, dict):
        items = list(mapping.items())
    else:
        for entry in mapping:
            name, eq, action = str(entry).partition("=")
            if not eq or not name.strip():
                raise GestureError(f"--gesture {entry!r}: expected NAME=ACTION")
            items.append((name.strip(), action))
    out = {}
    for name, action in items:
        if not isinstance(action, str):
            raise GestureError(f"gesture {name!r}: the action {action!r} is not a text")
        out[name] = parse_action(action)
    return out


def pointed_at(
    pose: npt.NDArray[np.float32], head: int, hands: tuple[int, int], pelvis: int
) -> tuple[float, float] | None:
    """Where on the floor a pose points: the line from the head through the hand further
    from the body's vertical axis, followed down to the floor (None if it does not go down,
    a hand held above the head)."""
    h = pose[head].astype(np.float64)
    axis = pose[pelvis, [0, 2]].astype(np.float64)
    far = max(hands, key=lambda j: float(np.linalg.norm(pose[j, [0, 2]] - axis)))
    d = pose[far].astype(np.float64) - h
    if d[1] >= -1e-6:
        return None
    s = -h[1] / d[1]
    return (float(h[0] + s * d[0]), float(h[2] + s * d[2]))


def recordings_info(recordings: Sequence[GestureRecording]) -> list[dict[str, Any]]:
    """One row per recording: name, seconds, threshold, source (for ``duet gesture list``)."""
    rows = []
    for r in recordings:
        t = r.template()
        rows.append(
            {
                "name": r.name,
                "seconds": t.duration,
                "threshold": t.threshold,
                "source": r.source,
                "joints": len(r.joint_names),
            }
        )
    return rows
