"""Capture glitches (issue 13): frames where a joint moves faster than a body can are found
by the core's rule, reported per clip, and cut out of the graph: no edge plays a glitch frame,
so no walk moves a joint faster than the clean source does."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine.cli import main

if TYPE_CHECKING:
    from pathlib import Path


def glitchy_take(tmp: Path) -> tuple[Path, list[int]]:
    """The embedded salsa take with the left arm thrown 120 degrees for two frames at 300
    (a marker swap) and for the first two frames (a capture settling): returns the file and
    the glitch frames."""
    src = pyengine.default_data_dir() / "salsa.bvh"
    m = pyengine.load_bvh(src)
    arm = m.joint_names.index("LeftArm")
    channel = sum(len(c) for c in m.joint_channels[:arm])  # its first rotation channel
    lines = src.read_text().splitlines()
    first = lines.index("MOTION") + 3
    bad = [0, 1, 300, 301]
    for f in bad:
        values = lines[first + f].split()
        values[channel] = repr(float(values[channel]) + 120.0)
        lines[first + f] = " ".join(values)
    out = tmp / "glitchy.bvh"
    out.write_text("\n".join(lines) + "\n")
    return out, bad


def speeds(m: pyengine.Motion) -> np.ndarray:
    """Every joint's speed between consecutive frames, m/s (numpy FK, independent of the
    core's rule)."""
    p = m.global_positions().astype(np.float64)
    return np.linalg.norm(np.diff(p, axis=0), axis=2) / m.frame_time


def test_glitch_frames_are_found_and_reported(tmp_path: Path) -> None:
    path, _ = glitchy_take(tmp_path)
    raw = pyengine.load_bvh(path).scaled(0.01)
    v = speeds(raw)
    assert v.max() > 30  # the glitch as a viewer would see it
    limit, found = raw.glitches()
    assert [(a, b) for a, b, _, _ in found] == [(0, 3), (299, 303)]
    assert {j for _, _, j, _ in found} <= {"LeftArm", "LeftForeArm", "LeftHand"}
    # Every step faster than the limit lies inside a reported glitch, and none outside is.
    fast = set(np.flatnonzero(v.max(axis=1) > limit).tolist())
    inside = {i for a, b, _, _ in found for i in range(a, b - 1)}
    assert fast <= inside
    assert 6.0 <= limit <= 15.0
    clip = pyengine.Database().add(path, unit="cm")
    assert clip.glitches == tuple(found)
    assert any("capture glitches over" in n for n in clip.notes)


@pytest.mark.salsa
def test_salsa_takes_show_the_glitches_of_real_captures(salsa_dir: Path) -> None:
    # Every CMU salsa take settles in its first frames (joints at 22-30 m/s); a few have
    # bursts in the middle (a foot at 39-48 m/s in 60_04 and 60_10).
    for path in sorted(salsa_dir.glob("*.bvh")):
        limit, found = pyengine.load_bvh(path).glitches()
        assert found, path.name
        assert found[0][0] == 0, path.name
        assert all(s > limit for _, _, _, s in found)


def test_the_embedded_takes_have_no_glitches() -> None:
    for clip in pyengine.load_default_database():
        assert clip.glitches == ()


def test_duet_database_lists_the_glitches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = glitchy_take(tmp_path)
    assert main(["database", str(path), "--unit", "cm"]) == 0
    out = capsys.readouterr().out
    assert "capture glitches over" in out
    assert "at frames 0-2 (Left" in out


def test_the_graph_cuts_glitches_out(tmp_path: Path) -> None:
    path, bad = glitchy_take(tmp_path)
    db = pyengine.Database()
    for clip in pyengine.load_default_database():
        if clip.name != "salsa":
            db.add(clip.motion, name=clip.name, unit="m")
    db.add(path, name="glitchy", unit="cm")
    graph = pyengine.build_graph(db, progress=False)
    glitchy = graph.clip_names.index("glitchy")
    k = graph.window_frames
    # No edge plays a glitch frame, as a clip piece, a tail or either side of a blend.
    for e in range(graph.num_edges):
        edge = graph.edge(e)
        played = set(range(*edge.tail)) if edge.clip == glitchy else set()
        if edge.transition is not None:
            t = graph.transition(edge.transition)
            if t.from_clip == glitchy:
                played |= set(range(t.from_frame, t.from_frame + k))
            if t.to_clip == glitchy:
                played |= set(range(t.to_frame + 1 - k, t.to_frame + 1))
        assert not played & set(bad), (e, sorted(played & set(bad)))
    # The take still plays, cut around its glitches.
    assert any(graph.edge(e).clip == glitchy for e in range(graph.num_edges))
    # A long walk never moves a joint faster than the clean source.
    clean = max(
        float(
            np.delete(
                speeds(graph.clip_motion(i)), [0, 1, 2, 298, 299, 300, 301, 302], axis=0
            ).max()
        )
        if i == glitchy
        else float(speeds(graph.clip_motion(i)).max())
        for i in range(len(graph.clip_names))
    )
    sim = pyengine._core.Sim(graph, 1, pyengine._core.DEFAULT_STAGE, (0.0, 0.0, 0.0))
    sim.set_mode("random", [])
    prev = sim.pose()[0].copy()
    fastest = 0.0
    for _ in range(round(120 / graph.frame_time)):
        sim.step(1)
        now = sim.pose()[0].copy()
        fastest = max(fastest, float(np.linalg.norm(now - prev, axis=1).max()) / graph.frame_time)
        prev = now
    assert fastest <= clean * 1.001
