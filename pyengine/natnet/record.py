"""Record the performer stream to a BVH take, frame by frame, losing nothing on a crash.

The header is written first, with the frame count in a fixed-width field; each pose is then
appended as one line with a single write and the count is updated in place, so the file on
disk is a complete BVH after every frame: Ctrl-C or a crash keeps everything recorded so far.
(A hard kill can land between the line and its count: `repair_recording` recounts the lines.)
Frames the network lost are filled with the previous pose, so the take keeps real time.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from pyengine.natnet.client import NatNetClient
    from pyengine.natnet.skeleton import PerformerPose, PerformerSkeleton

COUNT_WIDTH = 10
MAX_FILL = 1.0
"""Seconds of lost frames filled at most; a larger gap is a restart, not a loss."""


def euler_zxy(q: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
    """Degrees ``(z, x, y)`` with ``R = Rz(z) Rx(x) Ry(y)`` for xyzw quaternions (..., 4)."""
    q = np.asarray(q, np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m01 = 2 * (x * y - w * z)
    m11 = 1 - 2 * (x * x + z * z)
    m20 = 2 * (x * z - w * y)
    m21 = 2 * (y * z + w * x)
    m22 = 1 - 2 * (x * x + y * y)
    m00 = 1 - 2 * (y * y + z * z)
    m10 = 2 * (x * y + w * z)
    b = np.arcsin(np.clip(m21, -1.0, 1.0))
    gimbal = np.abs(m21) > 1 - 1e-9
    a = np.where(gimbal, np.arctan2(m10, m00), np.arctan2(-m01, m11))
    c = np.where(gimbal, 0.0, np.arctan2(-m20, m22))
    out: npt.NDArray[np.float64] = np.degrees(np.stack([a, b, c], axis=-1))
    return out


def _name(s: str) -> str:
    # BVH names are one token.
    return "_".join(s.split()) or "bone"


def bvh_header(skeleton: PerformerSkeleton, frame_time: float) -> tuple[str, int]:
    """The header text and the byte offset of its frame count field."""
    children: dict[int, list[int]] = {}
    for j, p in enumerate(skeleton.parents):
        children.setdefault(p, []).append(j)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        o = skeleton.offsets[j] if skeleton.parents[j] >= 0 else np.zeros(3)
        lines.append(
            f"{ind}{'ROOT' if skeleton.parents[j] < 0 else 'JOINT'} {_name(skeleton.names[j])}"
        )
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        if skeleton.parents[j] < 0:
            lines.append(
                f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            )
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children.get(j, []):
            emit(c, depth + 1)
        lines.append(f"{ind}}}")

    roots = children.get(-1, [])
    if len(roots) != 1:
        raise ValueError(f"skeleton {skeleton.name!r} has {len(roots)} roots; a BVH needs one")
    emit(roots[0], 0)
    text = "\n".join(lines) + "\nMOTION\nFrames: "
    at = len(text.encode("utf-8"))
    text += "0".ljust(COUNT_WIDTH) + f"\nFrame Time: {frame_time:.8f}\n"
    return text, at


class BvhRecorder:
    """Append `PerformerPose`s of one skeleton to a BVH file as they come."""

    def __init__(self, path: str | Path, skeleton: PerformerSkeleton, frame_time: float) -> None:
        if not (math.isfinite(frame_time) and frame_time > 0):
            raise ValueError(f"frame time must be positive, got {frame_time}")
        self.path, self.skeleton, self.frame_time = Path(path), skeleton, frame_time
        header, self._count_at = bvh_header(skeleton, frame_time)
        # Parents-first order is the order FK and the file use; the root is joint 0.
        self._order = self._file_order()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.write(self._fd, header.encode("utf-8"))
        self.frames = 0
        self.filled = 0
        self.interrupted = False
        self._last_frame: int | None = None
        self._last_line: bytes | None = None
        self._lock = threading.Lock()
        self._max_fill = max(1, round(MAX_FILL / frame_time))

    def _file_order(self) -> list[int]:
        children: dict[int, list[int]] = {}
        for j, p in enumerate(self.skeleton.parents):
            children.setdefault(p, []).append(j)
        order: list[int] = []
        stack = list(reversed(children.get(-1, [])))
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(children.get(j, [])))
        return order

    def line(
        self, local_rotations: npt.NDArray[np.floating], root: npt.NDArray[np.floating]
    ) -> bytes:
        angles = euler_zxy(np.asarray(local_rotations)[self._order])
        values = np.concatenate([np.asarray(root, np.float64), angles.ravel()])
        return (" ".join(f"{v:.6f}" for v in values) + "\n").encode("ascii")

    def write(self, pose: PerformerPose) -> None:
        """Append ``pose`` (filling frames lost since the last one) and update the count."""
        if pose.names != self.skeleton.names:
            raise ValueError(
                f"pose of skeleton {pose.skeleton!r} does not match the recording's bones"
            )
        root = pose.local_translations[self._order[0]]
        self.write_frame(pose.frame_number, pose.local_rotations, root)

    def write_frame(
        self,
        frame_number: int,
        local_rotations: npt.NDArray[np.floating],
        root: npt.NDArray[np.floating],
    ) -> None:
        """Append one frame: local rotations (J, 4) xyzw in the skeleton's order and the root's
        translation; frames missing before ``frame_number`` are filled with the last one."""
        line = self.line(local_rotations, root)
        with self._lock:
            if self._fd < 0:
                return
            data, n = line, 1
            last = self._last_frame
            if last is not None and self._last_line is not None:
                gap = frame_number - last - 1
                if 0 < gap <= self._max_fill:
                    data = self._last_line * gap + line
                    n += gap
                    self.filled += gap
            # One write for the lines, then the count: the file is whole after each frame.
            os.write(self._fd, data)
            self.frames += n
            os.pwrite(self._fd, str(self.frames).ljust(COUNT_WIDTH).encode(), self._count_at)
            self._last_frame, self._last_line = frame_number, line

    def close(self) -> None:
        with self._lock:
            if self._fd >= 0:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = -1

    def __enter__(self) -> BvhRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def repair_recording(path: str | Path) -> int:
    """Make a recording cut short by a hard kill load again: drop a partial last line and set
    the frame count to the complete lines. Returns the frame count."""
    p = Path(path)
    raw = p.read_bytes()
    k = raw.find(b"Frame Time:")
    at = raw.find(b"Frames:")
    if k < 0 or at < 0 or at > k:
        raise ValueError(f"{p}: not a Duet recording (no 'Frames:' then 'Frame Time:' line)")
    body_start = raw.find(b"\n", k) + 1
    body = raw[body_start:]
    end = body.rfind(b"\n") + 1
    frames = body[:end].count(b"\n")
    count_at = at + len(b"Frames: ")
    with p.open("r+b") as f:
        f.truncate(body_start + end)
        f.seek(count_at)
        f.write(str(frames).ljust(COUNT_WIDTH).encode())
    return frames


def record(
    client: NatNetClient,
    path: str | Path,
    *,
    seconds: float | None = None,
    frame_time: float | None = None,
    timeout: float = 5.0,
) -> BvhRecorder:
    """Record ``client``'s performer to ``path`` for ``seconds`` (until Ctrl-C when None).
    The file is complete at every moment; the finished recorder is returned (``interrupted``
    when Ctrl-C ended it)."""
    first = client.wait_for_pose(timeout)
    skeleton = client.skeleton
    assert skeleton is not None
    if frame_time is None:
        if client.frame_rate:
            frame_time = 1.0 / client.frame_rate
        else:
            second = client.wait_for_pose(timeout, after=first.frame_number)
            dt = (second.timestamp - first.timestamp) / max(
                1, second.frame_number - first.frame_number
            )
            frame_time = dt if dt > 0 else 1.0 / 120.0
    rec = BvhRecorder(path, skeleton, frame_time)
    sub = client.subscribe(rec.write)
    end = None if seconds is None else time.monotonic() + seconds
    try:
        while end is None or time.monotonic() < end:
            time.sleep(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))
    except KeyboardInterrupt:
        rec.interrupted = True
    finally:
        sub.unsubscribe()
        rec.close()
    return rec
