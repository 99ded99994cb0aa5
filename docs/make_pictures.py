"""Regenerate the pictures of the README (``docs/img/``) from a scripted scene.

Run from the repository root: ``python docs/make_pictures.py`` (offscreen: SDL's dummy
driver and EGL with Mesa). The scene is the same every time: the virtual dancer in ``avoid``
on the embedded graph, the performer a whole pose from a default take standing in its way,
and the choreographer's target; ``tests/test_docs.py`` runs this script and checks that each
picture shows what its caption says.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Runnable from a checkout without installing the frontends package.
sys.path.insert(0, str(ROOT))

import pyengine  # noqa: E402
from frontends import stage, view3d  # noqa: E402
from pyengine.data import default_graph  # noqa: E402
from pyengine.records import Telemetry, TickSnapshot  # noqa: E402

PERFORMER_AT = (1.5, 1.0)
TARGET = (2.5, 1.8)
CAPTIONS = {
    "stage.png": "The stage view: the virtual dancer (pink) keeps its distance from the "
    "performer (blue); the yellow cross is the choreographer's target",
    "view3d.png": "The 3D view of both dancers and the target",
}
"""The README's caption of each picture (tests check the README uses these)."""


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
        )
        for _ in range(60):
            self()

    def __call__(self) -> tuple[TickSnapshot, Telemetry]:
        self.engine.set_performer(pose=self.pose)
        return self.engine.step(1), self.telemetry


def make(out: Path) -> list[Path]:
    """Write every picture into ``out``; returns their paths."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    out.mkdir(parents=True, exist_ok=True)
    stage.screenshot(Scene(), str(out / "stage.png"), size=(960, 720), settle=1.0)
    view3d.screenshot(Scene(), str(out / "view3d.png"), size=(960, 640))
    return [out / name for name in CAPTIONS]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="folder to write")
    for path in make(p.parse_args().out):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
