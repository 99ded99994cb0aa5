"""Frontends that subscribe to the engine's ticks (terminal monitor, stage view, 3D view).

They ship in the same wheel as ``pyengine``; their rendering dependencies are optional extras
(``duet[monitor]``, ``duet[stage]``, ``duet[view3d]``).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from pyengine.records import Telemetry, TickSnapshot
    from pyengine.show.control import Request


WINDOW_SIZE = (1280, 860)
"""A graphical view's window unless told (``--size``)."""
PICTURE_SIZE = (960, 720)
"""A graphical view's picture (``--screenshot``) unless told."""

GRID_LINES = 24
"""Most grid lines a view draws across a side: past it the spacing grows (1, 2, 5, 10 m...)."""


def grid_lines(side: float) -> list[float]:
    """Where a floor grid's lines cross a side of ``side`` meters centred at 0: every meter on
    a stage, coarser on a big one, at most `GRID_LINES` of them (none for a side that is not
    a positive finite number), so any stage is drawn in bounded time."""
    if not (math.isfinite(side) and side > 0):
        return []
    step, k = 1.0, 0
    while side / step > GRID_LINES:
        step *= (2.0, 2.5, 2.0)[k % 3]  # 1, 2, 5, 10, 20, 50 ... m
        k += 1
    half = int(side / 2 // step)
    return [k * step for k in range(-half, half + 1)]


def bones(parents: Sequence[int], carrier: int = 0) -> list[tuple[int, int]]:
    """The bones a view draws, ``(parent, joint)``: every joint's link to its parent but those
    of a dummy root above the ``carrier`` joint (it never moves, so drawn it is a line from the
    stage's origin to the hips, metres long)."""
    above = set()
    j = parents[carrier] if 0 <= carrier < len(parents) else -1
    while j >= 0 and j not in above:
        above.add(j)
        j = parents[j]
    return [(p, j) for j, p in enumerate(parents) if p >= 0 and p not in above]


SEEK_SECONDS = 5.0
"""How far an arrow key seeks a replay."""


def timeline_request(key: str, snap: TickSnapshot, tel: Telemetry) -> Request | None:
    """What a key (pygame's name for it) asks of a replay's timeline, in every view (None:
    nothing, or not a replay): the arrows seek `SEEK_SECONDS`, comma and full stop step a
    tick, the brackets halve and double the speed within `PLAYBACK_SPEEDS`."""
    from pyengine.show.control import PLAYBACK_SPEEDS, Seek, Speed, Step

    p = tel.playback
    if p is None:
        return None
    now = snap.tick / tel.target_rate
    lo, hi = PLAYBACK_SPEEDS
    match key:
        case "left":
            return Seek(max(0.0, now - SEEK_SECONDS))
        case "right":
            return Seek(now + SEEK_SECONDS)
        case ",":
            return Step(-1)
        case ".":
            return Step(1)
        case "[":
            return Speed(max(lo, p.speed / 2))
        case "]":
            return Speed(min(hi, p.speed * 2))
    return None


def timeline_caption(tel: Telemetry) -> str:
    """A replay's timeline in words: ``REPLAY 1:23 / 20:00 x1``, or empty in a live show."""
    p = tel.playback
    if p is None:
        return ""
    rate = tel.target_rate
    state = "paused" if p.paused else f"x{p.speed:g}"
    what = "WHAT IF" if p.what_if else "REPLAY"
    return f"{what}  {clock_text(p.tick / rate)} / {clock_text(p.ticks / rate)}  {state}"


def clock_text(seconds: float) -> str:
    """``M:SS``, or ``H:MM:SS`` from an hour."""
    m, s = divmod(int(seconds), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def drawable_stage(stage: tuple[float, float]) -> bool:
    """Whether a view can place things on ``stage``: both sides positive and finite."""
    return all(math.isfinite(v) and v > 0 for v in stage)


def wait_first(
    source: Callable[[], tuple[TickSnapshot, Telemetry] | None], timeout: float
) -> tuple[TickSnapshot, Telemetry]:
    """The first snapshot ``source`` gives, or TimeoutError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        got = source()
        if got is not None:
            return got
        if time.monotonic() > deadline:
            raise TimeoutError(f"no snapshot from the engine within {timeout:g} s")
        time.sleep(0.01)


def until(seconds: float | None, should_stop: Callable[[], bool] | None) -> Callable[[], bool]:
    """A frontend loop's condition: True until ``seconds`` pass or ``should_stop()``."""
    end = None if seconds is None else time.monotonic() + seconds

    def going() -> bool:
        if should_stop is not None and should_stop():
            return False
        return end is None or time.monotonic() < end

    return going


def is_quit(event: Any) -> bool:
    """A pygame event that closes a window: the close button, Q or Esc."""
    import pygame

    return bool(
        event.type == pygame.QUIT
        or (event.type == pygame.KEYDOWN and event.key in (pygame.K_q, pygame.K_ESCAPE))
    )
