"""Settings resolved once (issue 31): each default from its owner, the setup file over it,
the options over that, into one record that `duet run`, `duet demo` and the API share."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import pytest

import pyengine
from pyengine import _core
from pyengine.cli import main
from pyengine.engine.engine import DEFAULT_PLUGIN_BUDGET
from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT
from pyengine.show.config import Config
from pyengine.show.settings import DEMO_START, resolve

if TYPE_CHECKING:
    from pathlib import Path


def test_defaults_come_from_their_owners() -> None:
    s = resolve(Config(), {})
    assert s.stage == tuple(_core.DEFAULT_STAGE)
    assert s.foot_lock == _core.FOOT_LOCK_MODES[0]
    assert s.warp_band == _core.PHASE_LOCK["band"]
    assert s.plugin_budget == DEFAULT_PLUGIN_BUDGET
    assert s.publish == "tcp://127.0.0.1:5570"
    assert s.natnet is None
    assert s.replay is None
    assert [(d.name, d.mode, d.seed, d.start) for d in s.dancers] == [
        ("dancer", "random", 0, (0.0, 0.0, 0.0))  # one dancer is "dancer"
    ]
    demo = resolve(Config(), {}, demo=True)
    assert demo.replay == pyengine.default_data_dir() / "wander.bvh"
    assert demo.publish is None  # the demo publishes only when asked
    assert demo.dancers[0].mode == "avoid"  # a performer: keep clear of them
    assert demo.dancers[0].start == DEMO_START


def test_the_file_overrides_defaults_and_options_override_the_file(tmp_path: Path) -> None:
    setup = tmp_path / "stage.toml"
    setup.write_text(
        "[stage]\nwidth = 10\n"
        '[engine]\nmode = "seek"\nseed = 7\nplugin_budget_ms = 20\ngraph = "g.duetgraph"\n'
        "target = [1.0, 2.0]\n"
        "[modes.seek]\nradius = 0.8\n"
        '[natnet]\nserver = "10.0.0.5"\n'
        '[publish]\nkeys = "keys"\n'
        '[outputs]\nosc = ["127.0.0.1:9000"]\n'
        '[[dancers]]\nname = "ada"\nparams = { lookahead = 3.0 }\n'
        '[[dancers]]\nname = "bo"\nseed = 40\n'
    )
    cfg = Config.load(setup)
    s = resolve(cfg, {})
    assert s.stage == (10.0, _core.DEFAULT_STAGE[1])  # one side from the file
    assert s.graph == tmp_path / "g.duetgraph"  # relative to the file
    assert s.keys == tmp_path / "keys"
    assert s.plugin_budget == pytest.approx(0.02)
    assert s.natnet is not None
    assert (s.natnet.server, s.natnet.command_port) == ("10.0.0.5", DEFAULT_COMMAND_PORT)
    assert [d.name for d in s.dancers] == ["ada", "bo"]
    assert [d.seed for d in s.dancers] == [7, 40]
    assert s.dancers[0].mode == "seek"
    assert dict(s.dancers[0].params) == {"radius": 0.8, "lookahead": 3.0}
    assert s.dancers[1].target == (1.0, 2.0)
    assert s.outputs.osc == ("127.0.0.1:9000",)
    options = {
        "stage": (6.0, 4.0),
        "seed": 3,
        "mode": "avoid",
        "param": [("min_distance", 1.5)],
        "natnet": "10.0.0.9",
        "command_port": 1600,
        "osc": ["127.0.0.1:9001"],
        "plugin_budget": 50.0,
        "dancers": 3,
    }
    o = resolve(cfg, options)
    assert o.stage == (6.0, 4.0)
    assert o.plugin_budget == pytest.approx(0.05)
    assert o.natnet is not None
    assert (o.natnet.server, o.natnet.command_port) == ("10.0.0.9", 1600)
    assert [d.name for d in o.dancers] == ["ada", "bo", "dancer3"]
    assert [d.seed for d in o.dancers] == [3, 40, 5]  # bo's own seed stays
    assert {d.mode for d in o.dancers} == {"avoid"}
    assert dict(o.dancers[0].params) == {"lookahead": 3.0, "min_distance": 1.5}
    assert o.outputs.osc == ("127.0.0.1:9000", "127.0.0.1:9001")  # the file's, then these


def test_duet_run_prints_its_settings(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--settings", "--mode", "seek", "--target", "1,1", "--no-publish"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["publish"] is None
    assert got["dancers"][0]["mode"] == "seek"
    assert got["dancers"][0]["target"] == [1.0, 1.0]
    assert got["stage"] == list(_core.DEFAULT_STAGE)


def test_the_command_line_and_the_resolver_name_the_same_settings() -> None:
    from pyengine.cli import build_parser
    from pyengine.show.settings import OPTIONS

    for command, lacks in (("run", []), ("demo", ["graph"])):  # the demo plays its own
        args = build_parser().parse_args([command])
        missing = [name for name in OPTIONS if not hasattr(args, name)]
        assert missing == lacks, command
    with pytest.raises(ValueError, match="no setting 'mdoe'"):
        resolve(Config(), {"mdoe": "seek"})


def test_one_interface_option_names_the_capture_card(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # NatNet in is received on it and PosiStageNet sent from it, unless the setup file names
    # another card for PosiStageNet.
    args = ["run", "--settings", "--natnet", "10.0.0.9", "--interface", "10.0.0.20", "--psn"]
    assert main([*args, "--no-publish"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["natnet"]["interface"] == "10.0.0.20"
    assert got["outputs"]["psn_interface"] == "10.0.0.20"
    setup = tmp_path / "stage.toml"
    setup.write_text('[natnet]\ninterface = "10.0.0.21"\n[outputs]\npsn_interface = "10.1.0.5"\n')
    assert main(["run", "--settings", "--config", str(setup), "--natnet", "10.0.0.9"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["natnet"]["interface"] == "10.0.0.21"
    assert got["outputs"]["psn_interface"] == "10.1.0.5"
