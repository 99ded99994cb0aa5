"""Frontends that subscribe to the engine's ticks (terminal monitor, stage view, 3D view).

They ship in the same wheel as ``pyengine``; their rendering dependencies are optional extras
(``duet[monitor]``, ``duet[stage]``, ``duet[view3d]``).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Callable

    from pyengine.records import Telemetry, TickSnapshot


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
