"""Adding takes to a graph: exactly the graph a full build gives, from the Python API, the
command line and a saved file; refusals that say why."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import Database, MotionGraph, build_graph, extend_graph, takes_for
from pyengine.cli import main
from pyengine.library.graph import STAGES, dumps_graph, load_graph, save_graph
from pyengine.paths import default_data_dir

if TYPE_CHECKING:
    from pathlib import Path


def part(db: Database, names: list[str]) -> Database:
    """The clips ``names`` of ``db`` as a database of their own (already in meters)."""
    out = Database(db.frame_time, reference=db.reference)
    for c in db:
        if c.name in names:
            out.add(c.motion, name=c.name, unit="m", style=c.style)
    return out


def assert_same_graph(a: MotionGraph, b: MotionGraph) -> None:
    """Edge by edge (kind, ends, frames, clip), transition by transition, then every byte of
    the graph file (annotations, candidates, the resolved threshold)."""
    assert a.clip_names == b.clip_names
    assert np.array_equal(a.edge_table(), b.edge_table())
    assert a.num_transitions == b.num_transitions
    for e in range(a.num_edges):
        ea, eb = a.edge(e), b.edge(e)
        for f in dataclasses.fields(ea):
            va, vb = getattr(ea, f.name), getattr(eb, f.name)
            same = np.array_equal(va, vb) if isinstance(va, np.ndarray) else va == vb
            assert same, f"edge {e}'s {f.name}: {va} vs {vb}"
    assert a.threshold == b.threshold
    assert (a.pairs, a.candidates, a.transitions_before_pruning) == (
        b.pairs,
        b.candidates,
        b.transitions_before_pruning,
    )
    assert dumps_graph(a) == dumps_graph(b)


@pytest.fixture(scope="module")
def default_db() -> Database:
    return pyengine.load_default_database()


def test_adding_takes_gives_the_full_build_through_a_saved_file(
    default_db: Database, tmp_path: Path
) -> None:
    names = [c.name for c in default_db]
    assert len(names) >= 5
    full = build_graph(default_db, progress=False)
    first = build_graph(part(default_db, names[:3]), progress=False)
    assert first.extendable
    assert full.extendable
    save_graph(first, tmp_path / "first.duetgraph")
    g = load_graph(tmp_path / "first.duetgraph")
    # One take, then the rest together, with a progress callback (polled: it sees the last
    # stage at least).
    stages: set[str] = set()
    g = extend_graph(g, part(default_db, names[3:4]), progress=lambda d, t, s: stages.add(s))
    assert "annotations" in stages
    assert stages <= set(STAGES)
    g = extend_graph(g, part(default_db, names[4:]), progress=False)
    assert g.num_transitions > 20
    assert_same_graph(full, g)
    # The extension is not the graph it started from: the new takes made transitions.
    assert first.num_transitions != full.num_transitions


def test_duet_build_add_matches_a_full_build(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = default_data_dir()
    takes = [data / f"{n}.bvh" for n in ("steps_and_turns", "waves", "travel", "party")]
    full, part_ = tmp_path / "full.duetgraph", tmp_path / "part.duetgraph"
    assert main(["build", "-q", "--unit", "cm", *map(str, takes), "-o", str(full)]) == 0
    assert main(["build", "-q", "--unit", "cm", *map(str, takes[:2]), "-o", str(part_)]) == 0
    capsys.readouterr()
    add = ["build", "-q", "--unit", "cm", "--add", *map(str, takes[2:]), "--to", str(part_)]
    assert main(add) == 0
    out = capsys.readouterr().out
    assert "2 takes added (travel, party)" in out
    assert full.read_bytes() == part_.read_bytes()
    # A take the graph has already, and a build parameter with --add, are refused.
    assert main(["build", "-q", "--unit", "cm", "--add", str(takes[0]), "--to", str(part_)]) == 1
    err = capsys.readouterr().err
    assert "already has clips named 'steps_and_turns'" in err
    assert main([*add[:-2], "--threshold", "1%", "--to", str(part_)]) == 1
    assert "--threshold cannot be given" in capsys.readouterr().err
    assert main(["build", "-q", "--add", str(takes[0])]) == 1
    assert "go together" in capsys.readouterr().err


def test_takes_for_fits_new_takes_to_the_graph(default_db: Database, tmp_path: Path) -> None:
    # A take at another rate is resampled to the graph's.
    g = build_graph(part(default_db, [default_db[0].name, default_db[1].name]), progress=False)
    source = default_db[2].motion.resampled(1 / 50)
    path = tmp_path / "slow.bvh"
    pyengine.save_bvh(source, path)
    db = takes_for(g, path, unit="m")
    assert db.frame_time == g.frame_time
    assert db[0].num_frames == pytest.approx(source.num_frames * 2, abs=2)
    extended = extend_graph(g, db, progress=False)
    assert extended.clip_names == [*g.clip_names, "slow"]


def test_what_cannot_be_extended_says_why(default_db: Database) -> None:
    measured = build_graph(default_db, measure=True, progress=False)
    assert not measured.extendable
    with pytest.raises(ValueError, match="measure-synchronous"):
        extend_graph(measured, part(default_db, [default_db[0].name]), progress=False)
    g = build_graph(part(default_db, [default_db[0].name, default_db[1].name]), progress=False)
    with pytest.raises(ValueError, match="no takes"):
        extend_graph(g, Database(g.frame_time), progress=False)
    other_rate = Database(g.frame_time * 2, reference=default_db.reference)
    other_rate.add(default_db[3].motion, name="x", unit="m")
    with pytest.raises(ValueError, match="fps"):
        extend_graph(g, other_rate, progress=False)


def test_adding_a_salsa_take_gives_the_full_salsa_graph(
    salsa_graph: MotionGraph, salsa_dir: Path
) -> None:
    db = Database.load(salsa_dir)
    names = [c.name for c in db]
    first = build_graph(part(db, names[:-1]), progress=False)
    extended = extend_graph(first, part(db, names[-1:]), progress=False)
    assert_same_graph(salsa_graph, extended)
