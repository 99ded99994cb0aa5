"""A skeleton with a dummy root that never moves (issue 13): the embedded takes re-exported
under a static `Root` joint (turned a quarter about Y, as axis-converting exporters do) with
the hips below it carrying the translation and facing. The graph must behave exactly like the
original's: the same transitions, the same edge annotations (which were all zero, blinding
stage keeping, avoid and seek), and walks whose hips move on the stage as the original's
root does (blends used to spin the whole body)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import DEFAULT_STAGE, Sim

if TYPE_CHECKING:
    from pathlib import Path


def wrapped(text: str, turn: float, jitter: float = 0.0) -> str:
    """A BVH take with a static root above its old one (all its channels fixed)."""
    head, motion = text.split("MOTION\n", 1)
    body = head.split("HIERARCHY\n", 1)[1].replace("ROOT ", "JOINT ", 1)
    body = "\n".join("\t" + line if line else line for line in body.split("\n"))
    lines = motion.split("\n")
    frames = [
        f"0 0 0 0 0 {turn + jitter * (-1) ** i:g} {line}"
        for i, line in enumerate(lines[2:])
        if line.strip()
    ]
    return (
        "HIERARCHY\nROOT Root\n{\n\tOFFSET 0 0 0\n"
        "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f"{body.rstrip()}\n}}\nMOTION\n{lines[0]}\n{lines[1]}\n" + "\n".join(frames) + "\n"
    )


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> pyengine.MotionGraph:
    """The embedded takes as written to BVH text (the same rounding as the wrapped ones)."""
    folder: Path = tmp_path_factory.mktemp("original")
    for clip in pyengine.load_default_database():
        (folder / f"{clip.name}.bvh").write_text(pyengine.dumps_bvh(clip.motion))
    return pyengine.build_graph(pyengine.Database.load(folder, unit="m"), progress=False)


def dummy_root_graph(folder: Path, turn: float) -> pyengine.MotionGraph:
    db = pyengine.load_default_database()
    for clip in db:
        (folder / f"{clip.name}.bvh").write_text(wrapped(pyengine.dumps_bvh(clip.motion), turn))
    dummy = pyengine.Database.load(folder, unit="m")
    assert dummy.joint_names[:2] == ["Root", "Hips"]
    assert dummy.carrier == "Hips"
    assert any("'Hips'" in line and "never moves" in line for line in dummy.report())
    return pyengine.build_graph(dummy, progress=False)


@pytest.fixture(scope="module")
def still(tmp_path_factory: pytest.TempPathFactory) -> pyengine.MotionGraph:
    """A dummy root at the origin with all channels zero: the same figure, bit for bit."""
    return dummy_root_graph(tmp_path_factory.mktemp("still-root"), 0.0)


@pytest.fixture(scope="module")
def turned(tmp_path_factory: pytest.TempPathFactory) -> pyengine.MotionGraph:
    """A dummy root turned a quarter about Y: the same figure, rotated in the world."""
    return dummy_root_graph(tmp_path_factory.mktemp("turned-root"), 90.0)


def test_the_graph_is_the_original_graph(
    original: pyengine.MotionGraph, still: pyengine.MotionGraph
) -> None:
    dummy = still
    assert dummy.carrier == "Hips"
    assert original.carrier == "Hips"
    assert np.array_equal(original.edge_table(), dummy.edge_table())
    assert original.num_transitions == dummy.num_transitions
    moved = 0
    for e in range(original.num_edges):
        a, b = original.edge(e), dummy.edge(e)
        assert np.allclose(a.displacement, b.displacement, atol=2e-3), e
        assert np.allclose(a.trajectory, b.trajectory, atol=2e-3), e
        assert a.speed_max == pytest.approx(b.speed_max, rel=1e-3, abs=1e-3)
        moved += abs(b.displacement[0]) + abs(b.displacement[1]) > 0.05
    # Before, every edge of the dummy-root graph had zero displacement.
    assert moved > original.num_edges / 4


def transition_key(graph: pyengine.MotionGraph, e: int) -> tuple[int, ...]:
    frm, to, frames, t = (int(v) for v in graph.edge_table()[e])
    nodes = graph.nodes()
    key = (*nodes[frm], *nodes[to], frames)
    if t < 0:
        return tuple(int(v) for v in key)
    tr = graph.transition(t)
    return (*tuple(int(v) for v in key), tr.from_clip, tr.from_frame, tr.to_clip, tr.to_frame)


def test_a_turned_dummy_root_gives_the_same_moves(
    original: pyengine.MotionGraph, turned: pyengine.MotionGraph
) -> None:
    # Distances of the rotated figure differ in the last bits, so a few borderline
    # candidates may differ (measured: 97.0% of the blends are in both graphs); every edge
    # both graphs have is annotated alike.
    mine = {transition_key(original, e): e for e in range(original.num_edges)}
    theirs = {transition_key(turned, e): e for e in range(turned.num_edges)}
    common = mine.keys() & theirs.keys()
    blends = [k for k in mine if len(k) > 5]
    assert len([k for k in blends if k in theirs]) >= 0.95 * len(blends)
    for key in common:
        a, b = original.edge(mine[key]), turned.edge(theirs[key])
        assert np.allclose(a.displacement, b.displacement, atol=2e-3), key
        assert np.allclose(a.trajectory, b.trajectory, atol=2e-3), key


@pytest.mark.parametrize("which", ["still", "turned"])
def test_walks_move_the_hips_like_the_original_root(
    original: pyengine.MotionGraph, which: str, request: pytest.FixtureRequest
) -> None:
    dummy = request.getfixturevalue(which)
    hips = dummy.joint_names.index("Hips")
    runs = []
    for graph, joint in ((original, 0), (dummy, hips)):
        sim = Sim(graph, 7, DEFAULT_STAGE, (1.0, 0.5, 0.3))
        sim.set_mode("random", [])
        roots, headings, joints = [], [], []
        for _ in range(6000):
            pos, _rot, root, heading = sim.pose()
            roots.append(root.copy())
            headings.append(heading)
            joints.append(pos[joint].copy())
            sim.step(1)
        runs.append((np.array(roots), np.array(headings), np.array(joints)))
    (r0, h0, _), (r1, h1, j1) = runs
    # The snapshot's root is the hips, placed where asked.
    assert np.allclose(r1, j1, atol=1e-5)
    assert np.allclose(r1[0, [0, 2]], (1.0, 0.5), atol=1e-5)
    assert h1[0] == pytest.approx(0.3, abs=1e-5)
    if which == "still":
        # The same graph: the same walk.
        assert np.abs(r0 - r1).max() < 5e-3
        assert np.abs(np.angle(np.exp(1j * (h0 - h1)))).max() < 1e-3
    # It travels the stage (a blind walk stood still on the dummy's origin) and stays on it.
    assert np.ptp(r1[:, 0]) > 1.0 or np.ptp(r1[:, 2]) > 1.0
    assert np.abs(r1[:, 0]).max() < DEFAULT_STAGE[0] / 2 + 0.3

    # No spin: the hips never turn faster than the original's root.
    def turn_rate(h: np.ndarray) -> float:
        return float(np.abs(np.angle(np.exp(1j * np.diff(h)))).max())

    assert turn_rate(h1) <= turn_rate(h0) + 0.02


def test_the_quality_report_sees_no_jumps(turned: pyengine.MotionGraph) -> None:
    from pyengine.library.quality import quality_report

    report = quality_report(turned, seconds=60.0)
    assert report.rotation_jumps == 0
    assert report.off_stage_max <= 0.3


def test_a_dummy_root_that_jitters_can_be_named(tmp_path: Path) -> None:
    # An exporter's dummy that is not quite still (a hundredth of a degree) is not detected;
    # the database names the hips instead, and the graph places them.
    for clip in pyengine.load_default_database():
        text = wrapped(pyengine.dumps_bvh(clip.motion), 0.0, jitter=0.01)
        (tmp_path / f"{clip.name}.bvh").write_text(text)
    (tmp_path / "manifest.toml").write_text(
        '[database]\nroot = "Hips"\n'
        + "".join(
            f'[[clip]]\nfile = "{c.name}.bvh"\nunit = "m"\n'
            for c in pyengine.load_default_database()
        )
    )
    loose = pyengine.Database.load(*sorted(tmp_path.glob("*.bvh")), unit="m")
    assert loose.carrier == "Root"
    named = pyengine.Database.from_manifest(tmp_path / "manifest.toml")
    assert named.carrier == "Hips"
    graph = pyengine.build_graph(named, progress=False)
    assert graph.carrier == "Hips"
    moved = sum(
        abs(graph.edge(e).displacement[0]) + abs(graph.edge(e).displacement[1]) > 0.05
        for e in range(graph.num_edges)
    )
    assert moved > graph.num_edges / 4
    with_file = tmp_path / "g.duetgraph"
    pyengine.save_graph(graph, with_file)
    assert pyengine.load_graph(with_file).carrier == "Hips"


def test_a_named_root_must_have_still_joints_above(tmp_path: Path) -> None:
    db = pyengine.Database(root="Spine1")
    for clip in pyengine.load_default_database():
        db.add(clip.motion, name=clip.name, unit="m")
    with pytest.raises(ValueError, match="'Spine1' cannot carry the body: 'Hips' above it moves"):
        pyengine.build_graph(db, progress=False)
    db.root = "Nose"
    with pytest.raises(pyengine.DatabaseError, match="'Nose' as its root"):
        pyengine.build_graph(db, progress=False)


def test_no_view_draws_the_dummy_root_as_a_bone(still: pyengine.MotionGraph) -> None:
    # The dummy root never moves: drawn, it would be a line from the stage's origin to the
    # hips, metres long once the dancer walks. The views draw the bones below the carrier.
    from frontends import bones
    from pyengine.engine.engine import Engine
    from pyengine.show.server import Show

    parents = [int(p) for p in still.clip_motion(0).parents]
    assert still.joint_names[:2] == ["Root", "Hips"]
    with Show(Engine(still, seed=1)) as show:
        tel = show.telemetry()
    assert tel.carrier == 1
    drawn = bones(tel.parents, tel.carrier)
    assert (0, 1) not in drawn
    # Every other bone is drawn: all the joints' links but the root's own.
    assert sorted(drawn) == sorted((p, j) for j, p in enumerate(parents) if p > 0)
    # A chain of two dummies above the carrier, and a skeleton without one.
    assert bones([-1, 0, 1, 2, 3], carrier=2) == [(2, 3), (3, 4)]
    assert bones([-1, 0, 1, 1], carrier=0) == [(0, 1), (1, 2), (1, 3)]
