"""What the graphical frontends share: the display check, the 60 fps window loop, waiting for
the picture to settle, and writing a PNG. The stage view and the 3D view supply only what they
draw and how they answer input."""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

from frontends import is_quit, until, wait_first
from pyengine.system import has_display

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np
    import numpy.typing as npt

    from pyengine.records import Telemetry, TickSnapshot

    Source = Callable[[], tuple[TickSnapshot, Telemetry] | None]

# pygame greets on import; a stage tool's output is for the operator.
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

FPS = 60
"""Frames per second a window draws at, whatever the engine's tick rate."""


class NoDisplay(OSError):
    """No display to open a window on."""


def check_display() -> None:
    """Raise `NoDisplay` when a window cannot open (and no SDL driver is forced)."""
    if os.environ.get("SDL_VIDEODRIVER"):
        return
    if not has_display():
        raise NoDisplay(
            "no display for the stage view (DISPLAY is not set): run it where a screen is, "
            "or make a picture with --screenshot FILE"
        )


def run_window(
    size: tuple[int, int],
    title: str,
    draw: Callable[[Any], None],
    *,
    handle: Callable[[Any], None] | None = None,
    opengl: bool = False,
    resizable: bool = False,
    seconds: float | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> int:
    """A window of ``size`` at `FPS` until it is closed (the close button, Q or Esc),
    ``seconds`` pass or ``should_stop()``: every frame passes each other event to ``handle``,
    calls ``draw(screen)`` and flips. Returns the frames drawn."""
    check_display()
    import pygame

    pygame.display.init()
    try:
        flags = (pygame.OPENGL | pygame.DOUBLEBUF if opengl else 0) | (
            pygame.RESIZABLE if resizable else 0
        )
        screen = pygame.display.set_mode(size, flags)
        pygame.display.set_caption(title)
        clock = pygame.time.Clock()
        frames = 0
        going = until(seconds, should_stop)
        while going():
            for ev in pygame.event.get():
                if is_quit(ev):
                    return frames
                if ev.type == pygame.VIDEORESIZE and resizable:
                    screen = pygame.display.set_mode((ev.w, ev.h), flags)
                if handle is not None:
                    handle(ev)
            draw(screen)
            pygame.display.flip()
            frames += 1
            clock.tick(FPS)
        return frames
    finally:
        pygame.display.quit()


def settled(
    source: Source,
    timeout: float,
    settle: float,
    each: Callable[[TickSnapshot, Telemetry], object] | None = None,
) -> tuple[TickSnapshot, Telemetry]:
    """The snapshot to picture: the newest after ``settle`` seconds from the first (calling
    ``each`` on the way at `FPS`, so trails and interpolation fill in)."""
    got = wait_first(source, timeout)
    end = time.monotonic() + settle
    while time.monotonic() < end:
        got = wait_first(source, timeout)
        if each is not None:
            each(*got)
        time.sleep(1 / FPS)
    return wait_first(source, timeout) if settle > 0 else got


def save_png(rgb: npt.NDArray[np.uint8], path: str) -> None:
    """An (h, w, 3) RGB picture to ``path``."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    h, w, _ = rgb.shape
    pygame.image.save(pygame.image.frombuffer(rgb.tobytes(), (w, h), "RGB"), path)
