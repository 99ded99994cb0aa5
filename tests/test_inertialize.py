"""Inertialized transitions (issue 13), selected per build: a transition starts exactly on its
source frame, moves on with the source's velocity, and ends exactly on its destination; the
choice survives the graph file."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import TRANSITION_METHODS

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="module")
def graph() -> pyengine.MotionGraph:
    return pyengine.build_graph(
        pyengine.load_default_database(), transition="inertialize", progress=False
    )


def quat_close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return bool(np.all(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0) < tol))


def test_transitions_start_on_the_source_and_end_on_the_destination(
    graph: pyengine.MotionGraph,
) -> None:
    assert graph.transition_method == "inertialize"
    k = graph.window_frames
    table = graph.edge_table()
    checked = 0
    for e in np.flatnonzero(table[:, 3] >= 0)[:60]:
        t = graph.transition(int(table[e, 3]))
        walk = graph.synthesize([int(e)], foot_lock="off")
        src = graph.clip_motion(t.from_clip)
        dst = graph.clip_motion(t.to_clip)
        fa, fb = t.from_frame, t.to_frame + 1 - k
        # Frame 0 is the source's frame (the edge plays in the source clip's coordinates).
        assert np.allclose(walk.global_positions()[0], src.global_positions()[fa], atol=1e-4)
        # Frame 1 carries on with the source's velocity: the offset's slope is the
        # difference of the two velocities (first order; the spring bends it a little).
        v_walk = walk.global_positions()[1] - walk.global_positions()[0]
        v_src = src.global_positions()[fa + 1] - src.global_positions()[fa]
        v_dst = dst.global_positions()[fb + 1] - dst.global_positions()[fb]
        assert np.abs(v_walk - v_src).max() <= 0.25 * np.abs(v_src - v_dst).max() + 2e-3
        # The window's last frame is the destination's own pose (local rotations, all but the
        # root, whose facing the alignment turns).
        last = walk.local_rotations()[k - 1][1:]
        assert quat_close(last, dst.local_rotations()[t.to_frame][1:], 1e-5)
        checked += 1
    assert checked >= 30


def test_the_method_is_kept_by_the_graph_file(graph: pyengine.MotionGraph, tmp_path: Path) -> None:
    pyengine.save_graph(graph, tmp_path / "g.duetgraph")
    back = pyengine.load_graph(tmp_path / "g.duetgraph")
    assert back.transition_method == "inertialize"
    np.testing.assert_array_equal(
        back.synthesize([0, *back.out_edges(back.edge(0).to_node)[:1]]).channels,
        graph.synthesize([0, *graph.out_edges(graph.edge(0).to_node)[:1]]).channels,
    )


def test_methods_and_their_errors() -> None:
    assert TRANSITION_METHODS == ["blend", "inertialize"]
    db = pyengine.load_default_database()
    assert pyengine.build_graph(db, progress=False).transition_method == "blend"
    with pytest.raises(ValueError, match="unknown transition method 'crossfade'"):
        pyengine.build_graph(db, transition="crossfade", progress=False)
