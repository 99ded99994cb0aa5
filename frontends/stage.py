"""The pygame top-down stage view (`duet stage`): what the choreographer looks at and steers.

The stage floor with its one-meter grid and bounds, the performer and every virtual dancer seen
from above (skeletons projected on the floor in each dancer's colour with its name, heading, a
trail of where they have been), the avoid radius around the performer and the targets. A click
sets the target; keys switch modes and pause (H shows them); Tab picks the dancer they steer
(every dancer, then each in turn).
Drawing interpolates between the last two ticks, so motion stays smooth at 60 fps whatever the
tick rate. `--screenshot FILE` renders one frame offscreen (SDL's dummy video driver).
"""

from __future__ import annotations

import collections
import math
import os
import time
from typing import TYPE_CHECKING, Any

from frontends import (
    PICTURE_SIZE,
    SEEK_SECONDS,
    WINDOW_SIZE,
    bones,
    drawable_stage,
    grid_lines,
    timeline_caption,
    timeline_request,
)
from frontends.window import NoDisplay, check_display, run_window, settled
from pyengine.records import DANCER_COLOURS
from pyengine.show.control import GesturesOn, Pause, Resume, SetMode, SetTarget

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np
    import numpy.typing as npt
    import pygame

    from pyengine.records import Telemetry, TickSnapshot

    Source = Callable[[], tuple[TickSnapshot, Telemetry] | None]
    from pyengine.show.control import Request

    Control = Callable[[Request], object]

FLOOR = (24, 26, 32)
GRID = (52, 56, 66)
BOUNDS = (200, 200, 210)
DANCER = DANCER_COLOURS[0]
"""The first dancer's colour unless the setup gives it another."""
PERFORMER = (56, 189, 248)
TARGET = (250, 204, 21)
BAND = (134, 239, 172)
TEXT = (230, 230, 235)
PULSE = (167, 243, 208)
"""The beat pulse around the dancer (brightest on the downbeat)."""
_PERFORMER_TRAIL = " performer"
"""The performer's trail among the dancers' (no dancer's name holds a space)."""
MODE_KEY_COUNT = 9
"""The number keys 1 to 9: the first modes the engine offers (`Telemetry.modes`: its
built-ins in its registry's order, then its plugins), so a view on another machine steers
the modes that engine has."""


def mode_keys(tel: Telemetry | None) -> list[str]:
    """The modes on the number keys, in key order."""
    return [] if tel is None else list(tel.modes[:MODE_KEY_COUNT])


def keys_help(tel: Telemetry | None) -> list[tuple[str, str]]:
    """The help overlay's lines: each key and what it does."""
    timeline = []
    if tel is not None and tel.playback is not None:
        timeline = [
            ("left, right", f"seek {SEEK_SECONDS:g} s back, on"),
            (", .", "step a tick back, on"),
            ("[ ]", "half, double speed"),
        ]
    return [
        ("click", "set the target"),
        ("tab", "steer the next dancer (or all)"),
        *((str(i + 1), f"mode {name}") for i, name in enumerate(mode_keys(tel))),
        ("space", "pause / resume"),
        *timeline,
        ("c", "clear the target"),
        ("g", "gesture actions on / off"),
        ("h", "this help"),
        ("q, esc", "quit (the engine goes on)"),
    ]


_FAR = 100_000
"""Pixels a point is clamped to off the window (SDL's coordinates are C ints)."""


def _pixel(v: float) -> int:
    return round(min(max(v, -_FAR), _FAR)) if math.isfinite(v) else -_FAR


class StageView:
    """Draws snapshots onto a pygame surface of ``size`` pixels."""

    def __init__(self, size: tuple[int, int], stage: tuple[float, float]) -> None:
        """A view of ``size`` pixels fitting ``stage`` (the engine's, from its telemetry)."""
        import pygame

        pygame.font.init()
        self.size, self.stage = size, stage
        w, h = size
        margin = 40
        # A stage no view could fit (a hostile engine's) is drawn as a square meter's.
        fit = stage if drawable_stage(stage) else (1.0, 1.0)
        self.scale = min((w - 2 * margin) / fit[0], (h - 2 * margin - 30) / fit[1])
        self.origin = (w / 2, (h + 30) / 2)
        self.font = pygame.font.Font(None, 22)
        self.big = pygame.font.Font(None, 28)
        self.trails: dict[str, collections.deque[tuple[float, float]]] = collections.defaultdict(
            lambda: collections.deque(maxlen=240)
        )
        self.show_help = False
        self.selected: str | None = None
        """The dancer the keys and clicks steer (None: every dancer)."""
        self._last_tick = -1

    def to_screen(self, x: float, z: float) -> tuple[int, int]:
        """Stage meters to pixels: +X to the right, +Z down, the stage centred."""
        return (_pixel(self.origin[0] + x * self.scale), _pixel(self.origin[1] + z * self.scale))

    def to_stage(self, px: int, py: int) -> tuple[float, float]:
        return ((px - self.origin[0]) / self.scale, (py - self.origin[1]) / self.scale)

    def _skeleton(
        self,
        surf: pygame.Surface,
        pos: npt.NDArray[np.floating],
        parents: tuple[int, ...] | None,
        color: tuple[int, int, int],
        carrier: int = 0,
    ) -> None:
        import pygame

        pts = [self.to_screen(float(p[0]), float(p[2])) for p in pos]
        if parents is not None and len(parents) == len(pts):
            for p, j in bones(parents, carrier):
                pygame.draw.line(surf, color, pts[p], pts[j], 3)
        for q in pts:
            pygame.draw.circle(surf, color, q, 3)

    def _dashed_circle(
        self,
        surf: pygame.Surface,
        centre: tuple[float, float],
        radius: float,
        color: tuple[int, int, int],
    ) -> None:
        import pygame

        steps = max(24, round(radius * self.scale / 6))
        for k in range(0, steps, 2):
            a0, a1 = 2 * math.pi * k / steps, 2 * math.pi * (k + 1) / steps
            p0 = self.to_screen(
                centre[0] + radius * math.sin(a0), centre[1] + radius * math.cos(a0)
            )
            p1 = self.to_screen(
                centre[0] + radius * math.sin(a1), centre[1] + radius * math.cos(a1)
            )
            pygame.draw.line(surf, color, p0, p1, 1)

    def _heading(
        self, surf: pygame.Surface, x: float, z: float, h: float, color: tuple[int, int, int]
    ) -> None:
        import pygame

        tip = self.to_screen(x + 0.45 * math.sin(h), z + 0.45 * math.cos(h))
        pygame.draw.line(surf, color, self.to_screen(x, z), tip, 2)
        pygame.draw.circle(surf, color, tip, 5)

    def _timeline(self, surf: pygame.Surface, snap: TickSnapshot, tel: Telemetry) -> None:
        """A replay's timeline along the bottom: how far, how fast, paused."""
        import pygame

        p = tel.playback
        assert p is not None
        w, h = self.size
        y = h - 52
        pygame.draw.line(surf, GRID, (12, y), (w - 12, y), 4)
        done = 12 + round((w - 24) * min(1.0, p.tick / max(1, p.ticks)))
        pygame.draw.line(surf, TARGET, (12, y), (done, y), 4)
        pygame.draw.circle(surf, TARGET, (done, y), 7)
        surf.blit(self.font.render(timeline_caption(tel), True, TEXT), (12, y - 26))

    def draw(
        self,
        surf: pygame.Surface,
        snap: TickSnapshot,
        tel: Telemetry,
        prev: TickSnapshot | None = None,
        alpha: float = 1.0,
    ) -> None:
        """One frame: ``alpha`` in [0, 1] blends ``prev`` into ``snap`` (render interpolation)."""
        import pygame

        surf.fill(FLOOR)
        w, depth = self.stage
        for gx in grid_lines(w):
            pygame.draw.line(
                surf, GRID, self.to_screen(gx, -depth / 2), self.to_screen(gx, depth / 2)
            )
        for gz in grid_lines(depth):
            pygame.draw.line(surf, GRID, self.to_screen(-w / 2, gz), self.to_screen(w / 2, gz))
        tl, br = self.to_screen(-w / 2, -depth / 2), self.to_screen(w / 2, depth / 2)
        pygame.draw.rect(surf, BOUNDS, pygame.Rect(tl, (br[0] - tl[0], br[1] - tl[1])), 2)

        before = {} if prev is None else {d.dancer: d for d in prev.dancers}
        dancers = []
        for d in snap.dancers:
            p = before.get(d.dancer)
            a = alpha if p is not None and p.positions.shape == d.positions.shape else 1.0
            pos = (
                d.positions
                if a >= 1.0 or p is None
                else p.positions + (d.positions - p.positions) * a
            )
            dancers.append((d, pos, (float(pos[0, 0]), float(pos[0, 2])), tel.colour(d.dancer)))
        if snap.tick != self._last_tick:
            self._last_tick = snap.tick
            for d, _, root, _ in dancers:
                self.trails[d.dancer].append(root)
            if snap.performer is not None:
                self.trails[_PERFORMER_TRAIL].append(snap.performer.position)
        for name, trail_points in self.trails.items():
            color = PERFORMER if name == _PERFORMER_TRAIL else tel.colour(name)
            trail = [self.to_screen(*p) for p in trail_points]
            if len(trail) > 1:
                dim = tuple(c // 2 for c in color)
                pygame.draw.lines(surf, dim, False, trail, 2)

        for d, _, _, color in dancers:
            if d.target is None:
                continue
            t = self.to_screen(*d.target)
            mark = TARGET if len(dancers) == 1 else color
            radius = float(d.mode_params.get("radius", 0.5))
            pygame.draw.circle(surf, mark, t, max(2, round(radius * self.scale)), 2)
            pygame.draw.line(surf, mark, (t[0] - 9, t[1] - 9), (t[0] + 9, t[1] + 9), 3)
            pygame.draw.line(surf, mark, (t[0] - 9, t[1] + 9), (t[0] + 9, t[1] - 9), 3)

        perf = snap.performer
        if perf is not None:
            px, pz = perf.position
            min_d = snap.mode_params.get("min_distance")
            if min_d is not None:
                ring = (150, 40, 40) if perf.stale else (70, 110, 140)
                pygame.draw.circle(
                    surf, ring, self.to_screen(px, pz), round(float(min_d) * self.scale), 1
                )
            # The partner's band, dashed: where the dancer means to be.
            for edge in ("near", "far"):
                r = snap.mode_params.get(edge)
                if r is not None and snap.mode == "partner":
                    self._dashed_circle(surf, (px, pz), float(r), BAND)
            if perf.pose is not None:
                self._skeleton(surf, perf.pose, tel.performer_parents, PERFORMER)
            else:
                pygame.draw.circle(surf, PERFORMER, self.to_screen(px, pz), 9)
            vx, vz = perf.velocity
            if math.hypot(vx, vz) > 0.05:
                self._heading(surf, px, pz, math.atan2(vx, vz), PERFORMER)
        for d, pos, root, color in dancers:
            self._skeleton(surf, pos, tel.parents, color, tel.carrier)
            self._heading(surf, root[0], root[1], d.heading, color)
            if len(dancers) > 1:
                label = self.font.render(d.dancer, True, color)
                at = self.to_screen(root[0], root[1])
                surf.blit(label, (at[0] + 12, at[1] + 10))
                if d.dancer == self.selected:
                    pygame.draw.circle(surf, TEXT, at, round(0.55 * self.scale), 2)
        root = dancers[0][2]
        clock = snap.clock
        if clock is not None:
            # A ring that flares on every beat of the live music and fades until the next.
            fade = (1.0 - clock.beat % 1.0) ** 2
            if fade > 0.05:
                on_downbeat = int(clock.beat) == 0
                shade = 1.0 if on_downbeat else 0.6
                glow = tuple(round(c * (0.4 + 0.6 * fade) * shade) for c in PULSE)
                radius = round(0.45 * self.scale * (1.0 + 0.6 * fade))
                pygame.draw.circle(surf, glow, self.to_screen(*root), radius, 3)

        state = "PAUSED" if tel.paused else f"{tel.actual_rate:.0f}/{tel.target_rate:g} Hz"
        shown = next((x for x in dancers if x[0].dancer == self.selected), dancers[0])
        about = shown[0]
        who = ""
        if len(dancers) > 1:
            who = f"{about.dancer if self.selected else 'all ' + str(len(dancers))}: "
        status = (
            f"{who}{about.mode}  |  tick {snap.tick}  t {snap.time:.1f} s  |  {state}  |  "
            f"{about.clip}"
        )
        if perf is not None:
            status += f"  |  distance {math.dist(shown[2], perf.position):.2f} m"
        if clock is not None:
            status += (
                f"  |  {clock.bpm:.1f} BPM  beat {int(clock.beat) + 1}/{clock.beats_per_measure}"
            )
        surf.blit(self.big.render(status, True, TEXT), (12, 10))
        hint = "H: keys" if not self.show_help else ""
        surf.blit(self.font.render(hint, True, GRID), (self.size[0] - 70, 12))
        if snap.note:
            surf.blit(self.font.render(snap.note, True, (248, 113, 113)), (12, self.size[1] - 24))
        if tel.playback is not None:
            self._timeline(surf, snap, tel)
        if self.show_help:
            keys = keys_help(tel)
            box = pygame.Surface((360, 34 + 24 * len(keys)), pygame.SRCALPHA)
            box.fill((0, 0, 0, 200))
            box.blit(self.big.render("Keys", True, TEXT), (14, 8))
            for i, (k, what) in enumerate(keys):
                box.blit(self.font.render(k, True, TARGET), (14, 36 + 24 * i))
                box.blit(self.font.render(what, True, TEXT), (120, 36 + 24 * i))
            surf.blit(box, (self.size[0] // 2 - 180, self.size[1] // 2 - box.get_height() // 2))


def screenshot(
    source: Source,
    path: str,
    *,
    size: tuple[int, int] = PICTURE_SIZE,
    timeout: float = 10.0,
    settle: float = 0.0,
) -> StageView:
    """Render one frame offscreen to ``path`` (PNG) and return the view that drew it."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    pygame.display.init()
    try:
        views: list[StageView] = []

        def draw(snap: TickSnapshot, tel: Telemetry) -> pygame.Surface:
            if not views:
                views.append(StageView(size, tel.stage))  # the engine's stage
            surf = pygame.Surface(size)
            views[0].draw(surf, snap, tel)
            return surf

        pygame.image.save(draw(*settled(source, timeout, settle, each=draw)), path)
        return views[0]
    finally:
        pygame.display.quit()


def run(
    source: Source,
    control: Control,
    *,
    size: tuple[int, int] = WINDOW_SIZE,
    seconds: float | None = None,
    should_stop: Callable[[], bool] | None = None,
    title: str = "Duet: stage",
) -> int:
    """The interactive window at 60 fps until closed; ``control(request)`` sends the
    choreographer's requests. Returns the frames drawn."""
    import pygame

    view: StageView | None = None
    cur: tuple[TickSnapshot, Telemetry] | None = None
    prev: TickSnapshot | None = None
    arrived = time.monotonic()
    shown = size

    def handle(ev: Any) -> None:
        nonlocal shown, view
        if ev.type == pygame.VIDEORESIZE:
            shown, view = (ev.w, ev.h), None  # refitted to the new size at the next frame
        elif ev.type == pygame.MOUSEBUTTONDOWN and ev.button == 1 and view is not None:
            _send(control, SetTarget(view.to_stage(*ev.pos), view.selected))
        elif ev.type == pygame.KEYDOWN:
            keyed = mode_keys(None if cur is None else cur[1])
            modes = {pygame.K_1 + i: name for i, name in enumerate(keyed)}
            who = None if view is None else view.selected
            if ev.key in modes:
                _send(control, SetMode(modes[ev.key], dancer=who))
            elif ev.key == pygame.K_TAB and view is not None and cur is not None:
                view.selected = next_dancer([d.name for d in cur[1].dancers], view.selected)
            elif ev.key == pygame.K_SPACE:
                paused = cur is not None and cur[1].paused
                _send(control, Resume() if paused else Pause())
            elif ev.key == pygame.K_c:
                _send(control, SetTarget(None, who))
            elif ev.key == pygame.K_g and cur is not None:
                _send(control, GesturesOn(not cur[0].gestures_on))
            elif ev.key == pygame.K_h and view is not None:
                view.show_help = not view.show_help
            elif cur is not None:
                request = timeline_request(pygame.key.name(ev.key), cur[0], cur[1])
                if request is not None:
                    _send(control, request)

    def draw(screen: pygame.Surface) -> None:
        nonlocal view, cur, prev, arrived
        got = source()
        if got is not None and got is not cur:
            # A new tick, or the same tick made again (a paused show's pause, mode, target).
            if cur is None or got[0].tick != cur[0].tick:
                prev = None if cur is None else cur[0]
                arrived = time.monotonic()
            cur = got
        if cur is None:
            return
        snap, tel = cur
        if view is None or view.stage != tel.stage:
            # The engine's stage, as its telemetry says (it may restart with another).
            old = view
            view = StageView(shown, tel.stage)
            if old is not None:
                view.show_help, view.selected = old.show_help, old.selected
        alpha = min(1.0, (time.monotonic() - arrived) * tel.target_rate)
        view.draw(screen, snap, tel, prev, alpha)

    return run_window(
        size,
        title,
        draw,
        handle=handle,
        resizable=True,
        seconds=seconds,
        should_stop=should_stop,
    )


def next_dancer(names: list[str], selected: str | None) -> str | None:
    """The dancer Tab steers after ``selected``: every dancer (None), then each in turn."""
    if len(names) < 2:
        return None
    if selected not in names:
        return names[0]
    i = names.index(selected)
    return None if i + 1 == len(names) else names[i + 1]


def _send(control: Control, request: Request) -> None:
    try:
        control(request)
    except (OSError, ValueError) as e:
        print(f"duet stage: {e}")


__all__ = ["NoDisplay", "StageView", "check_display", "run", "screenshot"]
