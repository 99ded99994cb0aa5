"""Regenerate the pictures of the README (``docs/img/``) from a scripted scene.

Run from the repository root: ``python docs/make_pictures.py`` (offscreen: SDL's dummy
driver and EGL with Mesa). The scene is the same every time: the virtual dancer in ``avoid``
on the embedded graph, the performer a whole pose from a default take standing in its way,
and the choreographer's target; ``tests/test_docs.py`` runs this script and checks that each
picture shows what its caption says.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Runnable from a checkout without installing the frontends package.
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import pyengine  # noqa: E402
from frontends import stage, view3d  # noqa: E402
from pyengine import _core  # noqa: E402
from pyengine.library.data import default_graph  # noqa: E402
from pyengine.records import Telemetry, TickSnapshot  # noqa: E402
from pyengine.show.control import Reply  # noqa: E402

PERFORMER_AT = (1.5, 1.0)
TARGET = (2.5, 1.8)
CAPTIONS = {
    "stage.png": "The stage view: the virtual dancer (pink) keeps its distance from the "
    "performer (blue); the yellow cross is the choreographer's target",
    "view3d.png": "The 3D view of both dancers and the target",
    "ensemble.png": "An ensemble in the stage view: three named dancers, each in its colour, "
    "keep clear of the performer (blue) and of each other",
}
"""The README's caption of each picture (tests check the README uses these)."""
FOOT_LOCK_PICTURE = "footlock.png"
FOOT_LOCK_CAPTION = (
    "One transition of the embedded graph, its legs every third frame seen from the side: "
    "without foot locking the planted ankle slides (red trail), with it the ankle stays put "
    "(green)"
)
"""The caption of the foot-locking picture in docs/motion-quality.md."""
WEB_PICTURE = "web.png"
WEB_CAPTION = (
    "The tablet page on a tablet in landscape (1180 x 820): the stage from above, downstage "
    "marked, with the dancer (pink), the performer (blue) and the target (yellow); the "
    "transport, the modes and the mode's parameters beside it"
)
"""The README's caption of the tablet page's picture (drawn by a real browser)."""
OFF_COLOUR, ON_COLOUR = (230, 60, 60), (60, 200, 90)


class Scene:
    """A deterministic show: each call advances the engine one tick and returns it."""

    def __init__(self) -> None:
        graph = default_graph()
        self.engine = pyengine.Engine(graph, seed=5, start=(-2.0, -1.0, 0.0))
        self.engine.set_mode("avoid")
        self.engine.set_target(TARGET)
        motion = graph.clip_motion(1)
        pose = motion.global_positions()[40].copy()
        pose[:, 0] += PERFORMER_AT[0] - pose[0, 0]
        pose[:, 2] += PERFORMER_AT[1] - pose[0, 2]
        self.pose = pose
        parents = tuple(int(p) for p in motion.parents)
        self.telemetry = Telemetry(
            target_rate=1.0 / graph.frame_time,
            actual_rate=1.0 / graph.frame_time,
            paused=False,
            stage=self.engine.stage,
            beats_per_measure=graph.measure_beats,
            parents=parents,
            performer_parents=parents,
            natnet=None,
            source="docs/make_pictures.py",
            downstage=tuple(_core.DOWNSTAGE),
        )
        for _ in range(60):
            self()

    def __call__(self) -> tuple[TickSnapshot, Telemetry]:
        self.engine.set_performer(pose=self.pose)
        return self.engine.step(1), self.telemetry


class EnsembleScene:
    """Three dancers in ``avoid`` round the performer of `Scene` at the stage's centre, one
    tick a call."""

    def __init__(self) -> None:
        from pyengine.engine.ensemble import Ensemble
        from pyengine.records import DancerInfo

        graph = default_graph()
        base = Scene()
        # The performer at the centre, the dancers starting round it.
        self.pose = base.pose.copy()
        self.pose[:, [0, 2]] -= base.pose[0, [0, 2]]
        self.ensemble = Ensemble.create(graph, 3, seed=2)
        self.ensemble.set_mode("avoid")
        self.telemetry = dataclasses.replace(
            base.telemetry,
            dancers=tuple(DancerInfo(d.name, d.colour) for d in self.ensemble.dancers),
        )
        for _ in range(300):
            self()

    def __call__(self) -> tuple[TickSnapshot, Telemetry]:
        self.ensemble.set_performer(pose=self.pose)
        return self.ensemble.step(1), self.telemetry


def longest_run(on: np.ndarray) -> np.ndarray:
    """The longest run of True in ``on``, as a mask."""
    best, start, out = 0, None, np.zeros_like(on)
    for i, v in enumerate([*on.tolist(), False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best:
                best, out = i - start, np.zeros_like(on)
                out[start:i] = True
            start = None
    return out


def sliding_transition(graph: pyengine.MotionGraph) -> tuple[int, int]:
    """The transition edge and leg whose planted ankle slides furthest in its blend."""
    best = (0.0, 0, 0)
    names = graph.joint_names
    for e in np.flatnonzero(graph.edge_table()[:, 3] >= 0):
        blend, planted = graph.edge_contacts(int(e))
        pos = graph.synthesize([int(e)], foot_lock="off").global_positions()
        for leg, (_, _, ankle) in enumerate(graph.legs):
            on = longest_run(blend & planted[:, leg])
            if on.sum() < 10:
                continue
            xz = pos[on, names.index(ankle)][:, [0, 2]]
            travel = float(np.linalg.norm(xz[-1] - xz[0]))
            best = max(best, (travel, int(e), leg))
    return best[1], best[2]


def foot_lock_picture(path: Path, size: tuple[int, int] = (960, 480)) -> dict[str, float]:
    """Draw the sliding transition without and with foot locking, side by side; returns the
    planted ankle's travel over the blend in each, meters."""
    import pygame

    graph = default_graph()
    edge, leg = sliding_transition(graph)
    names = graph.joint_names
    chain = [names.index(j) for j in graph.legs[leg]]
    other = [names.index(j) for j in graph.legs[1 - leg]] if len(graph.legs) > 1 else []
    blend, planted = graph.edge_contacts(edge)
    on = longest_run(blend & planted[:, leg])
    pygame.font.init()
    surface = pygame.Surface(size)
    surface.fill((24, 24, 30))
    font = pygame.font.Font(None, 26)
    w, h = size[0] // 2, size[1]
    travel = {}
    # Both panels seen from the side of the unlocked slide: its direction across, height up.
    loose = graph.synthesize([edge], foot_lock="off").global_positions()[:, chain[2]]
    d = (loose[on][-1] - loose[on][0])[[0, 2]].astype(float)
    axis = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([1.0, 0.0])
    centre = loose[on][0, [0, 2]].astype(float)
    for panel, (lock, colour) in enumerate((("off", OFF_COLOUR), ("blends", ON_COLOUR))):
        pos = graph.synthesize([edge], foot_lock=lock).global_positions().astype(float)
        ankle = pos[:, chain[2]]
        travel[lock] = float(np.linalg.norm(ankle[on][-1, [0, 2]] - ankle[on][0, [0, 2]]))
        scale = 0.8 * h / max(float(pos[:, chain[0], 1].max()), 0.5)

        def screen(p: np.ndarray, panel: int = panel, scale: float = scale) -> tuple[int, int]:
            u = float(np.dot(p[[0, 2]] - centre, axis))
            return (panel * w + w // 2 + round(u * scale), h - 40 - round(p[1] * scale))

        pygame.draw.line(
            surface, (90, 90, 100), (panel * w + 20, h - 40), (panel * w + w - 20, h - 40)
        )
        for f in range(0, len(pos), 3):
            shade = (110, 110, 130) if not on[f] else (170, 170, 190)
            for joints in (other, chain):
                pts = [screen(pos[f, j]) for j in joints]
                if len(pts) > 1:
                    pygame.draw.lines(surface, shade, False, pts, 1)
        trail = [screen(p) for p in ankle[on]]
        pygame.draw.lines(surface, colour, False, trail, 5)
        for p in trail[:: max(1, len(trail) // 8)]:
            pygame.draw.circle(surface, colour, p, 5)
        label = f"foot lock {lock}: the planted ankle travels {travel[lock] * 100:.1f} cm"
        surface.blit(font.render(label, True, (230, 230, 230)), (panel * w + 20, 16))
    pygame.image.save(surface, str(path))
    return travel


class SceneSource:
    """The scene as the tablet page's source: one tick, standing still (so the picture is
    the same every time); it takes no commands."""

    def __init__(self, scene: Scene) -> None:
        from pyengine.engine.modes import BUILTIN

        snap, tel = scene()
        self.frame = (snap, dataclasses.replace(tel, modes=tuple(BUILTIN)))

    def latest(self) -> tuple[TickSnapshot, Telemetry]:
        return self.frame

    def request(self, request: object) -> Reply:
        from pyengine.engine.modes import BUILTIN
        from pyengine.show.control import Modes

        if isinstance(request, Modes):
            return Reply(ok=True, modes=tuple(BUILTIN.values()))
        return Reply(ok=False, error="a picture takes no commands")


def web_picture(path: Path) -> Path:
    """The tablet page in headless Chromium at a tablet's size, showing `Scene`."""
    import time

    from frontends.web import WebServer
    from tests import browser

    driver = browser.chrome()
    try:
        with WebServer(SceneSource(Scene()), 0) as server:
            browser.viewport(driver, browser.TABLET)
            driver.get(f"http://127.0.0.1:{server.port}/")
            browser.wait(lambda: browser.js(driver, "window.duet && window.duet.frames > 0"))
            time.sleep(0.3)  # a few animation frames: everything drawn
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(driver.get_screenshot_as_png())
    finally:
        driver.quit()
    return path


def make(out: Path) -> list[Path]:
    """Write every picture into ``out``; returns their paths."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    out.mkdir(parents=True, exist_ok=True)
    stage.screenshot(Scene(), str(out / "stage.png"), size=(960, 720), settle=1.0)
    view3d.screenshot(Scene(), str(out / "view3d.png"), size=(960, 640))
    stage.screenshot(EnsembleScene(), str(out / "ensemble.png"), size=(960, 720), settle=1.0)
    foot_lock_picture(out / FOOT_LOCK_PICTURE)
    return [out / name for name in CAPTIONS]


def make_all(out: Path) -> list[Path]:
    """`make`, and the tablet page's picture (which needs Chromium)."""
    return [*make(out), web_picture(out / WEB_PICTURE)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="folder to write")
    for path in make_all(p.parse_args().out):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
