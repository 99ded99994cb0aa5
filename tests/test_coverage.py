"""The coverage rule (issue 13): on a single clip the default percentile keeps only the
transitions of its most self-similar stretch and most of the clip is never played; the rule
picks the lowest threshold whose graph plays at least 90% of the frames. "Lowest" is checked
by building just under it, "plays" by recounting the frames the kept edges play."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import DEFAULT_COVERAGE
from pyengine.library.graph import graph_report, longest_without_choice, playable_share

if TYPE_CHECKING:
    from pathlib import Path


def single(motion: pyengine.Motion, name: str) -> pyengine.Database:
    db = pyengine.Database()
    db.add(motion, name=name, unit="m")
    return db


def frames_played(graph: pyengine.MotionGraph) -> int:
    """Database frames the kept edges play, counted again from the edges."""
    k = graph.window_frames
    played = [np.zeros(graph.clip_motion(i).num_frames, bool) for i in range(len(graph.clip_names))]
    for e in range(graph.num_edges):
        edge = graph.edge(e)
        played[edge.clip][edge.tail[0] : edge.tail[1]] = True
        if edge.transition is not None:
            t = graph.transition(edge.transition)
            played[t.from_clip][t.from_frame : t.from_frame + k] = True
            played[t.to_clip][t.to_frame + 1 - k : t.to_frame + 1] = True
    return int(sum(p.sum() for p in played))


def check_coverage(db: pyengine.Database, floor_share: float) -> None:
    default = pyengine.build_graph(db, progress=False)
    covered = pyengine.build_graph(db, threshold="coverage", progress=False)
    # Before: the default percentile leaves much of the clip unplayed.
    assert playable_share(default) < floor_share
    assert covered.threshold_rule == ("coverage", DEFAULT_COVERAGE)
    share = playable_share(covered)
    assert share >= DEFAULT_COVERAGE
    assert frames_played(covered) == covered.database_frames - covered.pruned.frames
    # The lowest such threshold: just under it, the graph plays less than 90%.
    below = covered.threshold * (1 - 1e-6)
    try:
        under: pyengine.MotionGraph | None = pyengine.build_graph(
            db, threshold=below, progress=False
        )
    except ValueError as e:  # no cycle at all under it
        assert "no cycle survives" in str(e)  # noqa: PT017 (either outcome is fine)
        under = None
    if under is not None:
        assert playable_share(under) < DEFAULT_COVERAGE
    assert any("frames playable" in line for line in graph_report(covered))
    assert longest_without_choice(covered) > 0


def test_a_single_embedded_clip_is_covered() -> None:
    db = pyengine.load_default_database()
    clip = db["waves"]
    check_coverage(single(clip.motion, clip.name), 0.85)


def test_a_single_salsa_take_is_covered(salsa_dir: Path) -> None:
    take = pyengine.Database.load(salsa_dir / "60_02_scaled.bvh")
    # Before: 32% of the take playable.
    check_coverage(take, 0.5)


def test_coverage_rule_syntax() -> None:
    db = single(pyengine.load_default_database()["waves"].motion, "waves")
    g = pyengine.build_graph(db, threshold="coverage:95%", progress=False)
    assert g.threshold_rule == ("coverage", pytest.approx(0.95))
    assert playable_share(g) >= 0.95
    for bad in ("coverage:0%", "coverage:150%", "coverage:lots"):
        with pytest.raises(ValueError, match="coverage must be a share"):
            pyengine.build_graph(db, threshold=bad, progress=False)


def test_the_rule_survives_a_graph_file(tmp_path: Path) -> None:
    db = single(pyengine.load_default_database()["waves"].motion, "waves")
    g = pyengine.build_graph(db, threshold="coverage", progress=False)
    pyengine.save_graph(g, tmp_path / "g.duetgraph")
    back = pyengine.load_graph(tmp_path / "g.duetgraph")
    assert back.threshold_rule == g.threshold_rule
    assert back.threshold == g.threshold
