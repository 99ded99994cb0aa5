"""The `music` mode (issue 14): moves whose energy matches the music's. On a drum track that
alternates quiet passages (a soft kick alone) with loud ones (the whole kit), the moves the
dancer plays are more energetic in the loud passages than in the quiet ones, by more than a
random walk's are on the same music; without audio the clock's confidence is the energy; the
mode keeps clear of the performer and on the stage as avoid does."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine.engine.modes import BUILTIN
from pyengine.music.audio import AudioFileClock, write_wav
from pyengine.music.clock import FixedClock
from tests.conftest import music

if TYPE_CHECKING:
    from pathlib import Path

PASSAGE = 20.0


@pytest.fixture(scope="module")
def alternating(tmp_path_factory: pytest.TempPathFactory) -> Path:
    parts = []
    for k in range(6):
        quiet = k % 2 == 0
        x, _, _ = music.drum_track(
            120.0, PASSAGE, 16000, sparse=quiet, peak=0.02 if quiet else 0.8, seed=k
        )
        parts.append(x)
    path = tmp_path_factory.mktemp("music") / "alternating.wav"
    write_wav(path, np.concatenate(parts), 16000)
    return path


def loud_minus_quiet(graph: pyengine.MotionGraph, track: Path, mode: str, seed: int) -> float:
    """Mean energy of the moves played in loud passages minus quiet ones (the first five
    seconds of each passage left out: the music's energy is smoothed, moves take time)."""
    energy = np.array([graph.edge(i).energy for i in range(graph.num_edges)])
    eng = pyengine.Engine(graph, seed=seed, clock=AudioFileClock(track, loop=False))
    eng.set_mode(mode, **({"smoothing": 1.0} if mode == "music" else {}))
    eng.set_performer((3.5, -2.5))
    played = []
    for _ in range(round(6 * PASSAGE / graph.frame_time)):
        played.append(energy[eng.step(1).edge])
    per_second = np.array(played).reshape(-1, round(1 / graph.frame_time)).mean(axis=1)
    second = np.arange(len(per_second))
    loud = (second // PASSAGE).astype(int) % 2 == 1
    settled = second % PASSAGE >= 5
    return float(per_second[loud & settled].mean() - per_second[~loud & settled].mean())


def test_the_music_mode_is_a_builtin_with_the_cores_parameters() -> None:
    spec = BUILTIN["music"]
    assert [p.name for p in spec.params] == [
        "smoothing",
        "min_distance",
        "horizon",
        "stale_after",
        "steer",
    ]
    assert spec.defaults["smoothing"] == 4.0


def test_moves_follow_the_musics_energy(alternating: Path) -> None:
    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    follows = [loud_minus_quiet(graph, alternating, "music", s) for s in range(3)]
    random = [loud_minus_quiet(graph, alternating, "random", s) for s in range(3)]
    assert min(follows) > 0.15, follows
    assert np.mean(follows) > np.mean(random) + 0.2, (follows, random)


def test_without_audio_the_clocks_confidence_is_the_energy(
    measure_graph: pyengine.MotionGraph,
) -> None:
    eng = pyengine.Engine(measure_graph, seed=1, clock=FixedClock(118.0))
    eng.set_mode("music", smoothing=0.0)
    eng.step(10)
    assert eng._sim.music_energy == 1.0
    d = eng.step(400).decision
    assert d is not None
    assert d.reason.startswith("music energy 1.00")
    plain = pyengine.Engine(measure_graph, seed=1)
    plain.set_mode("music")
    d = plain.step(400).decision
    assert d is not None
    assert d.reason.startswith("no music heard")


def test_the_music_mode_keeps_clear_and_on_stage(measure_graph: pyengine.MotionGraph) -> None:
    eng = pyengine.Engine(measure_graph, seed=2, start=(2.0, 1.0, 0.0), clock=FixedClock(118.0))
    eng.set_mode("music")
    eng.set_performer((0.0, 0.0))
    roots = np.array([eng.step(10).root[::2] for _ in range(1800)])  # 3 minutes
    assert np.all(np.abs(roots) <= np.array(eng.stage) / 2)
    d = np.linalg.norm(roots, axis=1)
    assert (d < eng.mode_params["min_distance"]).mean() < 0.02
