"""Record the performer stream to a BVH take, frame by frame, losing nothing on a crash.

The core's streaming writer (`pyengine._core.BvhWriter`) writes the header first, then each
pose as one write of its line followed by the frame count in place, so the file on disk is a
complete BVH after every frame: Ctrl-C or a crash keeps everything recorded so far (a hard
kill between the two writes is mended by `repair_recording`). Frames the network lost are
filled with the previous pose, so the take keeps real time; a pose that is not finite, or of
another skeleton (a restarted server's), is counted and skipped, so a take never holds NaN.
A write that fails (a full disk) stops the recorder only: the file keeps its whole frames,
`error` says why, and `record` raises it once the stream is left.
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from pyengine._core import BvhWriter, repair_bvh

if TYPE_CHECKING:
    from pathlib import Path

    import numpy.typing as npt

    from pyengine.natnet.client import NatNetClient
    from pyengine.natnet.skeleton import PerformerPose, PerformerSkeleton

MAX_FILL = 1.0
"""Seconds of lost frames filled at most; a larger gap is a restart, not a loss."""


class BvhRecorder:
    """Append `PerformerPose`s of one skeleton to a BVH file as they come."""

    def __init__(self, path: str | Path, skeleton: PerformerSkeleton, frame_time: float) -> None:
        if not (math.isfinite(frame_time) and frame_time > 0):
            raise ValueError(f"frame time must be positive, got {frame_time}")
        roots = [j for j, p in enumerate(skeleton.parents) if p < 0]
        if roots != [0]:
            raise ValueError(
                f"skeleton {skeleton.name!r} has {len(roots)} roots; a BVH needs one, first"
            )
        self.skeleton, self.frame_time = skeleton, frame_time
        self._writer = BvhWriter.from_bones(
            path,
            list(skeleton.names),
            list(skeleton.parents),
            np.asarray(skeleton.offsets, dtype=np.float64),
            frame_time,
        )
        self.path = self._writer.path
        self.filled = 0
        self.skipped = 0
        """Poses refused for values that are not finite."""
        self.foreign = 0
        """Poses of another skeleton (a server restarted with a new one), not recorded."""
        self.error: str | None = None
        """Why recording stopped early (a write failed), or None."""
        self.interrupted = False
        self._last_frame: int | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._max_fill = max(1, round(MAX_FILL / frame_time))

    @property
    def frames(self) -> int:
        """Frames in the file."""
        return self._writer.frames

    def write(self, pose: PerformerPose) -> None:
        """Append ``pose`` (filling frames lost since the last one) and update the count.
        Never raises: it runs on the network thread, and one pose must not end a take."""
        if pose.names != self.skeleton.names:
            with self._lock:
                self.foreign += 1
            return
        self.write_frame(pose.frame_number, pose.local_rotations, pose.local_translations)

    def write_frame(
        self,
        frame_number: int,
        local_rotations: npt.ArrayLike,
        local_translations: npt.ArrayLike,
    ) -> None:
        """Append one frame: local rotations (J, 4) xyzw and translations (J, 3) in the
        skeleton's order (the root's is its position); frames missing before
        ``frame_number`` are filled with the last one."""
        rot = np.asarray(local_rotations, dtype=np.float64)
        tr = np.asarray(local_translations, dtype=np.float64)
        with self._lock:
            if self._closed:
                return  # a pose that arrives while the recording closes
            last = self._last_frame
            gap = 0 if last is None else frame_number - last - 1
            fill = gap if 0 < gap <= self._max_fill else 0
            if self.error is not None:
                return
            try:
                self._writer.append_local(rot, tr, fill)
            except ValueError:
                self.skipped += 1  # not finite: the take stays loadable and clean
                return
            except OSError as e:
                self.error = str(e)  # the writer kept the whole frames; nothing more is written
                return
            self.filled += fill
            self._last_frame = frame_number

    def close(self) -> None:
        with self._lock:
            self._closed = True
            try:
                self._writer.close()
            except OSError as e:
                if self.error is None:
                    self.error = str(e)

    def __enter__(self) -> BvhRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def repair_recording(path: str | Path) -> int:
    """Make a recording cut short by a hard kill load again: drop a partial last line and set
    the frame count to the complete lines. Returns the frame count."""
    return repair_bvh(path)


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
    when Ctrl-C ended it). A failed write ends the recording with `OSError` naming the file
    and the frames it keeps."""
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
        while (end is None or time.monotonic() < end) and rec.error is None:
            time.sleep(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))
    except KeyboardInterrupt:
        rec.interrupted = True
    finally:
        sub.unsubscribe()
        rec.close()
    if rec.error is not None:
        raise OSError(f"recording to {rec.path} stopped after {rec.frames} frames: {rec.error}")
    return rec
