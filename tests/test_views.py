"""The graphical frontends, offscreen: the pictures show both dancers where the engine says."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from frontends import stage, view3d
from pyengine.engine.engine import Engine, TickSnapshot
from pyengine.show.control import Pause, Request, SetMode, SetTarget
from tests.conftest import telemetry
from tests.ports import free_tcp_pair

if TYPE_CHECKING:
    from pathlib import Path

    from pyengine.records import Telemetry

pygame = pytest.importorskip("pygame")
pytest.importorskip("moderngl")


@pytest.fixture(scope="module")
def scene() -> tuple[TickSnapshot, Telemetry]:
    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    e = Engine(graph, seed=5, start=(-2.0, -1.0, 0.0))
    e.set_mode("avoid")
    e.set_target((2.5, 1.8))
    motion = graph.clip_motion(1)
    pose = motion.global_positions()[40].copy()
    pose[:, 0] += 1.5 - pose[0, 0]
    pose[:, 2] += 1.0 - pose[0, 2]
    for _ in range(120):
        e.set_performer(pose=pose)
        e.step(1)
    parents = tuple(int(p) for p in motion.parents)
    from pyengine.engine.modes import available_modes

    tel = telemetry(
        actual_rate=100.0,
        parents=parents,
        performer_parents=parents,
        source="test",
        modes=tuple(available_modes()),  # what a show's telemetry offers the views
    )
    return e.snapshot, tel


def load(path: Path) -> np.ndarray:
    img = pygame.image.load(str(path))
    return np.transpose(pygame.surfarray.array3d(img), (1, 0, 2)).astype(int)  # (h, w, rgb)


def centroid(mask: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(mask)
    assert len(xs) > 20, "nothing of that colour in the picture"
    return float(xs.mean()), float(ys.mean())


def near(color: tuple[int, int, int], img: np.ndarray, tol: int = 40) -> np.ndarray:
    return np.abs(img - np.array(color)).sum(axis=2) < tol


def test_the_stage_view_draws_both_dancers_where_they_are(
    scene: tuple[TickSnapshot, Telemetry], tmp_path: Path
) -> None:
    snap, _ = scene
    out = tmp_path / "stage.png"
    view = stage.screenshot(lambda: scene, str(out), size=(960, 720))
    img = load(out)
    assert img.shape == (720, 960, 3)
    # The bounds are where the stage's corners map to (the transform the test then trusts).
    for cx, cz in ((-4, -3), (4, -3), (4, 3), (-4, 3)):
        x, y = view.to_screen(cx, cz)
        patch = img[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3]
        assert near(stage.BOUNDS, patch).any()
    dancer = np.array([view.to_screen(float(p[0]), float(p[2])) for p in snap.positions])
    assert snap.performer is not None
    assert snap.performer.pose is not None
    performer = np.array([view.to_screen(float(p[0]), float(p[2])) for p in snap.performer.pose])
    dx, dy = centroid(near(stage.DANCER, img))
    px, py = centroid(near(stage.PERFORMER, img))
    # Bones and joints are drawn between the projected joints: the blob's centre sits among
    # them, far from the other dancer.
    assert np.hypot(dx - dancer[:, 0].mean(), dy - dancer[:, 1].mean()) < 25
    assert np.hypot(px - performer[:, 0].mean(), py - performer[:, 1].mean()) < 25
    tx, ty = view.to_screen(*snap.target)  # type: ignore[misc]
    assert near(stage.TARGET, img[ty - 3 : ty + 4, tx - 3 : tx + 4]).any()


def test_the_stage_view_draws_the_partners_band(scene: tuple[TickSnapshot, Telemetry]) -> None:
    import dataclasses
    from types import MappingProxyType

    snap, tel = scene
    assert snap.performer is not None
    view = stage.StageView((960, 720), tel.stage)
    surf = pygame.Surface((960, 720))
    params = MappingProxyType({"near": 1.2, "far": 2.5, "min_distance": 1.0})
    view.draw(surf, dataclasses.replace(snap, mode="partner", mode_params=params), tel)
    img = np.transpose(pygame.surfarray.array3d(surf), (1, 0, 2)).astype(int)
    ys, xs = np.nonzero(near(stage.BAND, img, tol=10))
    assert len(xs) > 100
    # Every band pixel lies on one of the two circles round the performer.
    px, py = view.to_screen(*snap.performer.position)
    r = np.hypot(xs - px, ys - py) / view.scale
    on = (np.abs(r - 1.2) < 0.05) | (np.abs(r - 2.5) < 0.05)
    assert on.mean() > 0.95, r
    assert (np.abs(r - 1.2) < 0.05).any()
    assert (np.abs(r - 2.5) < 0.05).any()
    # Not in other modes.
    surf.fill((0, 0, 0))
    view.draw(surf, dataclasses.replace(snap, mode="avoid", mode_params=params), tel)
    img = np.transpose(pygame.surfarray.array3d(surf), (1, 0, 2)).astype(int)
    assert near(stage.BAND, img, tol=10).sum() < 20


def test_the_stage_view_pulses_on_the_beat(scene: tuple[TickSnapshot, Telemetry]) -> None:
    import dataclasses

    from pyengine.records import ClockState

    snap, tel = scene
    view = stage.StageView((960, 720), tel.stage)
    surf = pygame.Surface((960, 720))

    def pulse(beat: float | None) -> int:
        clock = None
        if beat is not None:
            clock = ClockState("fixed", 120.0, 4, beat / 4, 0.0, 1.0, snap.time)
        view.draw(surf, dataclasses.replace(snap, clock=clock), tel)
        img = np.transpose(pygame.surfarray.array3d(surf), (1, 0, 2)).astype(int)
        # The ring in any of its shades: PULSE's hue, some brightness.
        rgb = img.astype(float)
        unit = np.array(stage.PULSE, float) / np.linalg.norm(stage.PULSE)
        norm = np.linalg.norm(rgb, axis=2)
        cos = (rgb @ unit) / np.maximum(norm, 1e-9)
        return int(((cos > 0.995) & (norm > 60)).sum())

    on_the_beat, later, none = pulse(0.0), pulse(0.9), pulse(None)
    # On the beat the ring flares; late in the beat it has faded; without a clock, no ring.
    assert on_the_beat > 200
    assert later < on_the_beat / 4
    assert none < 20


def test_the_3d_view_draws_both_dancers_where_they_are(
    scene: tuple[TickSnapshot, Telemetry], tmp_path: Path
) -> None:
    out = tmp_path / "view3d.png"
    size = (960, 720)
    mvp, drawn = view3d.screenshot(lambda: scene, str(out), size=size)
    img = load(out)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    pink = (r > 90) & (r > 1.4 * g) & (r > b)  # shaded dancer
    blue = (b > 90) & (b > 1.4 * r) & (b > g)  # shaded performer
    assert drawn.performer is not None
    assert drawn.performer.pose is not None
    for mask, pos in ((pink, drawn.positions), (blue, drawn.performer.pose)):
        pts = np.array([view3d.project(mvp, tuple(map(float, p)), size) for p in pos])
        cx, cy = centroid(mask)
        assert np.hypot(cx - pts[:, 0].mean(), cy - pts[:, 1].mean()) < 30
        # Every joint lands inside the picture and on a coloured pixel or next to one.
        hits = 0
        for x, y in pts.astype(int):
            win = mask[max(0, y - 4) : y + 5, max(0, x - 4) : x + 5]
            hits += bool(win.any())
        assert hits >= 0.9 * len(pts)


def test_a_graphical_frontend_without_a_display_is_one_line(tmp_path: Path) -> None:
    hidden = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")
    env = {k: v for k, v in os.environ.items() if k not in hidden}
    p = subprocess.run(
        [sys.executable, "-m", "pyengine", "stage", "--connect", "127.0.0.1:1", "--timeout", "0.2"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert p.returncode == 1
    assert p.stderr.count("\n") == 1
    assert "no display for the stage view" in p.stderr


@pytest.mark.parametrize("kind", ["stage", "view3d"])
def test_duet_run_with_a_graphical_frontend_makes_a_picture(kind: str, tmp_path: Path) -> None:
    out = tmp_path / f"{kind}.png"
    p = subprocess.run(
        [sys.executable, "-m", "pyengine", "demo", "--frontend", kind, "--screenshot", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    img = load(out)
    assert img.shape == (720, 960, 3)
    pink = (img[..., 0] > 150) & (img[..., 1] < 120)
    blue = (img[..., 2] > 150) & (img[..., 0] < 120)
    assert pink.sum() > 20
    assert blue.sum() > 20


def test_the_stage_view_turns_clicks_and_keys_into_requests(
    scene: tuple[TickSnapshot, Telemetry], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The window's event loop, on SDL's dummy driver: a click sets the target where the
    view's transform says, keys switch modes and pause, and the view draws at its pace."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    sent: list[Request] = []
    size = (800, 600)
    probe = stage.StageView(size, (8.0, 6.0))
    click = probe.to_screen(1.25, -0.75)
    calls = [0]

    def source() -> tuple[TickSnapshot, Telemetry]:
        calls[0] += 1
        if calls[0] == 2:  # the window is open now: queue what the choreographer does
            for ev in (
                pygame.event.Event(pygame.MOUSEBUTTONDOWN, button=1, pos=click),
                pygame.event.Event(pygame.KEYDOWN, key=pygame.K_3),
                pygame.event.Event(pygame.KEYDOWN, key=pygame.K_7),
                pygame.event.Event(pygame.KEYDOWN, key=pygame.K_SPACE),
                pygame.event.Event(pygame.KEYDOWN, key=pygame.K_h),
                pygame.event.Event(pygame.KEYDOWN, key=pygame.K_c),
            ):
                pygame.event.post(ev)
        return scene

    # Ten frames, however long a busy machine takes to draw them (the events are queued at
    # the second and handled at the third).
    frames = stage.run(source, sent.append, size=size, should_stop=lambda: calls[0] >= 10)
    assert frames >= 3
    target = next(r for r in sent if isinstance(r, SetTarget) and r.target is not None)
    assert target.target == pytest.approx((1.25, -0.75), abs=8.0 / 800)
    assert SetMode("seek") in sent
    assert SetMode("partner") in sent
    assert Pause() in sent
    assert SetTarget(None) in sent


@pytest.mark.parametrize("kind", ["stage", "view3d"])
def test_a_graphical_frontend_attaches_to_duet_run(kind: str, tmp_path: Path) -> None:
    port = free_tcp_pair()
    take = pyengine.default_data_dir() / "wander.bvh"
    run = subprocess.Popen(
        [sys.executable, "-m", "pyengine", "run", "--replay", str(take), "--seconds", "20",
         "--publish", f"tcp://127.0.0.1:{port}", "-q"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        out = tmp_path / "attached.png"
        p = subprocess.run(
            [sys.executable, "-m", "pyengine", kind, "--connect", f"127.0.0.1:{port}",
             "--screenshot", str(out), "--timeout", "30"],
            capture_output=True, text=True, timeout=90,
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
        img = load(out)
        assert ((img[..., 0] > 150) & (img[..., 1] < 120)).sum() > 20  # the dancer
        assert ((img[..., 2] > 150) & (img[..., 0] < 120)).sum() > 20  # the performer
        assert run.poll() is None  # the engine goes on after the frontend leaves
    finally:
        run.kill()
        run.communicate()
