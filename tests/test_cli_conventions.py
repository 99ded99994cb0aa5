"""The command line's conventions (issue 31): `--version`, `duet modes` read from the core's
table and the registry, `--json` for scripts."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import pytest

import pyengine
from pyengine import _core
from pyengine.cli import main
from pyengine.engine.modes import register_mode, unregister_mode

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from pyengine.engine.modes import Candidate, Context


def test_version_is_the_packages(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"duet {_core.__version__}"


def test_duet_modes_lists_the_cores_table_and_the_plugins(
    capsys: pytest.CaptureFixture[str],
) -> None:
    @register_mode("listed-plugin")
    class Listed:
        """A plugin the list names."""

        def choose(self, candidates: Sequence[Candidate], context: Context) -> int:
            return 0

    try:
        assert main(["modes", "--json"]) == 0
        listed = json.loads(capsys.readouterr().out)["modes"]
        assert main(["modes"]) == 0
        text = capsys.readouterr().out
    finally:
        unregister_mode("listed-plugin")
    core = _core.builtin_modes()  # the table itself, through the binding
    builtin = [m for m in listed if m["builtin"]]
    assert [m["name"] for m in builtin] == [m["name"] for m in core]
    for got, want in zip(builtin, core, strict=True):
        assert got["doc"] == want["doc"]
        assert [p["name"] for p in got["params"]] == [p["name"] for p in want["params"]]
        for gp, wp in zip(got["params"], want["params"], strict=True):
            assert (gp["default"], gp["min"], gp["max"], gp["unit"]) == (
                wp["default"],
                wp["min"],
                wp["max"],
                wp["unit"],
            )
    plugin = next(m for m in listed if m["name"] == "listed-plugin")
    assert plugin == {
        "name": "listed-plugin",
        "doc": "A plugin the list names.",
        "params": [],
        "builtin": False,
    }
    assert "listed-plugin (plugin): A plugin the list names." in text
    avoid = next(m for m in core if m["name"] == "avoid")
    md = next(p for p in avoid["params"] if p["name"] == "min_distance")
    assert f"  min_distance = {md['default']:g} m ({md['min']:g} to {md['max']:g}): " in text


def test_info_and_database_speak_json(
    graph: pyengine.MotionGraph, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "g.duetgraph"
    pyengine.save_graph(graph, path)
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["nodes"], info["edges"], info["transitions"]) == (
        graph.num_nodes,
        graph.num_edges,
        graph.num_transitions,
    )
    assert info["clips"] == list(graph.clip_names)
    assert info["frame_rate"] == pytest.approx(1 / graph.frame_time)
    assert info["pruned"]["frames"] == graph.pruned.frames
    # The text says the same figures.
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert f"{info['nodes']} nodes, {info['edges']} edges" in text
    db = pyengine.load_default_database()
    assert main(["database", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in listed["clips"]] == [c.name for c in db]
    assert [c["frames"] for c in listed["clips"]] == [c.num_frames for c in db]
    assert listed["frames"] == db.total_frames
    assert listed["joints"] == list(db.joint_names)
    assert {c["unit"] for c in listed["clips"]} == {c.unit for c in db}


def test_a_reader_that_goes_away_is_not_an_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import os
    import sys

    # `duet modes | head -1`: the reader closes the pipe while the command still writes.
    read, write = os.pipe()
    os.close(read)
    out = os.fdopen(write, "w", buffering=1)
    monkeypatch.setattr(sys, "stdout", out)
    try:
        assert main(["modes"]) == 141
    finally:
        monkeypatch.undo()
        out.close()
    assert "error" not in capsys.readouterr().err


def test_natnet_commands_have_one_grammar_and_keep_their_old_names() -> None:
    from pyengine.cli import build_parser
    from pyengine.cli.natnet import _cmd_natnet_serve, _cmd_record

    p = build_parser()
    for argv, func in (
        (["natnet", "serve", "take.bvh", "--loop"], _cmd_natnet_serve),
        (["natnet-serve", "take.bvh", "--loop"], _cmd_natnet_serve),
        (["natnet", "record", "out.bvh", "--seconds", "2"], _cmd_record),
        (["record", "out.bvh", "--seconds", "2"], _cmd_record),
    ):
        args = p.parse_args(argv)
        assert args.func is func
    assert p.parse_args(["natnet", "serve", "t.bvh", "--loop"]).loop
