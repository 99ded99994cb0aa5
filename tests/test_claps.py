"""Tempo and first downbeat from claps (issue 14): a generated take whose hands meet on known
beats gives its tempo within 0.5% and its first downbeat within one frame; takes without
claps give none; `duet database --detect-beats` reports them and writes a manifest that a
measure-synchronous build uses directly."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine.cli import main

if TYPE_CHECKING:
    from pathlib import Path


def arm(side: str, x: float) -> str:
    """A shoulder 0.2 m to one side with a 0.5 m arm held forward to its hand."""
    return (
        f"\tJOINT {side}Shoulder\n\t{{\n\t\tOFFSET {x} 0.5 0\n"
        "\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"
        f"\t\tJOINT {side}Hand\n\t\t{{\n\t\t\tOFFSET 0 0 0.5\n"
        "\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"
        "\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 0 0.1\n\t\t\t}\n\t\t}\n\t}\n"
    )


HEADER = (
    "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n"
    "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    + arm("Left", -0.2)
    + arm("Right", 0.2)
    + "}\n"
)


def clapping_take(bpm: float, first: float, claps: int, fps: float, seconds: float) -> str:
    """Arms held forward 0.4 m apart that swing in to meet on every beat from ``first``
    (``claps`` times), then rest: the hands close at a steady speed and touch exactly on the
    beats, as in a clap (they strike, they do not slow down to touch)."""
    period = 60.0 / bpm
    rows = []
    for f in range(round(seconds * fps)):
        t = f / fps
        k = (t - first) / period
        apart = 0.4
        if -0.5 <= k <= claps - 0.5:
            # Beats away from the nearest beat: closing over the last 0.3 beat before it.
            apart = 0.4 * min(1.0, abs(k - round(k)) / 0.3)
        # Each hand swings about its shoulder (0.5 m arm, 0.2 m from the middle).
        swing = math.degrees(math.asin((0.4 - apart) / 1.0))
        rows.append(f"0 1 0 0 0 0 0 0 {swing:.6f} 0 0 0 0 0 {-swing:.6f} 0 0 0")
    return HEADER + f"MOTION\nFrames: {len(rows)}\nFrame Time: {1 / fps:.9f}\n" + "\n".join(rows)


@pytest.mark.parametrize(("bpm", "first", "fps"), [(126.0, 0.731, 120.0), (93.5, 1.25, 100.0)])
def test_claps_give_the_tempo_and_the_first_downbeat(bpm: float, first: float, fps: float) -> None:
    m = pyengine.loads_bvh(clapping_take(bpm, first, 8, fps, 10.0), "clap")
    # The hands really meet (numpy FK of the two hand joints, independent of the rule).
    p = m.global_positions()
    d = np.linalg.norm(p[:, 2] - p[:, 4], axis=1)
    assert d.min() < 0.01
    assert d.max() > 0.39
    found = m.claps()
    assert len(found["times"]) == 8
    assert found["count_in"] == (0, 8)
    assert found["bpm"] == pytest.approx(bpm, rel=0.005)
    assert abs(found["first_downbeat"] - first) <= 1.0 / fps
    # Every clap on its beat within a frame.
    beats = first + np.arange(8) * 60.0 / bpm
    assert np.abs(np.array(found["times"]) - beats).max() <= 1.0 / fps


def test_takes_without_claps_give_none() -> None:
    for clip in pyengine.load_default_database():
        found = clip.motion.claps()
        assert found["bpm"] is None
        assert found["count_in"] is None
    # Three claps are not a count-in.
    m = pyengine.loads_bvh(clapping_take(120.0, 1.0, 3, 100.0, 5.0), "three")
    assert len(m.claps()["times"]) == 3
    assert m.claps()["bpm"] is None


def test_detect_beats_reports_and_writes_a_manifest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "clap.bvh").write_text(clapping_take(126.0, 0.731, 8, 120.0, 12.0))
    assert main(["database", str(tmp_path / "clap.bvh"), "--unit", "m", "--detect-beats"]) == 0
    out = capsys.readouterr().out
    assert "clap: 8 claps at 126.00 BPM, first downbeat 0.73" in out
    manifest = tmp_path / "out" / "manifest.toml"
    manifest.parent.mkdir()
    args = ["database", str(tmp_path / "clap.bvh"), "--unit", "m", "--write-manifest"]
    assert main([*args, str(manifest), "--beats-per-measure", "3"]) == 0
    db = pyengine.Database.from_manifest(manifest)
    music = db["clap"].music
    assert music is not None
    assert music.bpm == pytest.approx(126.0, rel=0.005)
    assert music.beats_per_measure == 3
    assert abs(music.first_downbeat - 0.731) <= 1 / 120
    # A measure-synchronous build reads the claps' music from the manifest.
    graph = pyengine.build_graph(db, measure=True, threshold="100%", progress=False)
    assert graph.measure_frames == round(3 * 60 / music.bpm * 120)
    assert graph.measure_beats == 3
