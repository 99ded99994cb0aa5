"""`duet doctor` on each case it must tell apart: Motive streaming (the replay server on
loopback), a silent port, a wrong interface, a missing extra, a busy port, keys missing beyond
loopback, a bad setup file; and its JSON record."""

from __future__ import annotations

import json
import socket
from typing import TYPE_CHECKING, Any

import pyengine
from pyengine.cli import doctor as doctor_module
from pyengine.cli import main
from pyengine.natnet import ReplayServer
from tests.ports import free_udp_port

if TYPE_CHECKING:
    from pathlib import Path

    import pytest


def doctor(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    """Run ``duet doctor --json ARGS``: its exit code and its record."""
    code = main(["doctor", "--json", "--seconds", "1", *args])
    return code, json.loads(capsys.readouterr().out)


def lines(record: dict[str, Any], area: str) -> list[dict[str, Any]]:
    return [c for c in record["checks"] if c["area"] == area]


def test_motive_streaming_on_loopback_is_ok(capsys: pytest.CaptureFixture[str]) -> None:
    take = pyengine.default_data_dir() / "wander.bvh"
    with ReplayServer(take, command_port=0, multicast=False, loop=True) as motive:
        motive.start()
        code, got = doctor(
            capsys, "--natnet", "127.0.0.1", "--command-port", str(motive.command_port)
        )
    natnet = lines(got, "natnet")
    assert len(natnet) == 1, natnet
    assert natnet[0]["status"] == "OK", natnet
    found = natnet[0]["found"]
    # The replay server's own figures: its version, its rate (100 fps), its skeleton's name.
    assert "NatNet 4.1" in found or "NatNet 3" in found or "NatNet 4" in found
    assert "unicast on 127.0.0.1" in found
    assert "skeletons wander" in found
    fps = float(found.split(" frames/s")[0].rsplit(" ", 1)[1])
    assert 50 <= fps <= 150
    assert lines(got, "network")[-1]["found"].endswith("is reached through 127.0.0.1")
    assert code == (0 if got["ok"] else 1)


def test_a_silent_port_names_motive_and_the_firewall(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))  # bound, never answering
        port = silent.getsockname()[1]
        code, got = doctor(capsys, "--natnet", "127.0.0.1", "--command-port", str(port))
    assert code == 1
    assert not got["ok"]
    (natnet,) = lines(got, "natnet")
    assert natnet["status"] == "FAIL"
    assert f"no NatNet server answered at 127.0.0.1:{port}" in natnet["found"]
    assert "firewall" in natnet["fix"]


def test_a_wrong_interface_is_refused_before_listening(capsys: pytest.CaptureFixture[str]) -> None:
    code, got = doctor(capsys, "--natnet", "127.0.0.1", "--interface", "198.51.100.77")
    assert code == 1
    failed = [c for c in lines(got, "network") if c["status"] == "FAIL"]
    assert failed
    assert "198.51.100.77 is not an address of this machine" in failed[0]["found"]
    assert "127.0.0.1" in failed[0]["fix"]  # it names the machine's own addresses
    assert lines(got, "natnet") == []  # nothing is listened for on a card it does not have


def test_a_missing_extra_says_what_it_costs_and_how_to_install_it(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real = doctor_module.installed
    monkeypatch.setattr(doctor_module, "installed", lambda d: None if d == "moderngl" else real(d))
    _, got = doctor(capsys)
    (view3d,) = [c for c in lines(got, "extras") if c["found"].startswith("view3d")]
    assert view3d["status"] == "WARN"
    assert "moderngl" in view3d["found"]
    assert "3D view" in view3d["found"]
    assert view3d["fix"] == "pip install 'duet[view3d]'"
    stage = [c for c in lines(got, "extras") if c["found"].startswith("stage")]
    assert stage[0]["status"] == "OK"


def test_a_busy_port_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        code, got = doctor(capsys, "--publish", f"tcp://127.0.0.1:{port}")
    assert code == 1
    ports = lines(got, "ports")
    publishing = [c for c in ports if c["found"].startswith("publishing")]
    assert publishing[0]["status"] == "FAIL"
    assert f"127.0.0.1:{port} cannot be bound" in publishing[0]["found"]
    assert "another duet run" in publishing[0]["fix"]
    control = [c for c in ports if c["found"].startswith("control")]
    assert control[0]["found"].startswith(f"control: TCP 127.0.0.1:{port + 1}")


def test_beyond_loopback_the_keys_are_checked(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    where = f"tcp://0.0.0.0:{free_udp_port()}"
    code, got = doctor(capsys, "--publish", where)
    (keys,) = lines(got, "keys")
    assert (code, keys["status"]) == (1, "FAIL")
    assert "duet keys DIR" in keys["fix"]
    assert main(["keys", str(tmp_path / "k")]) == 0
    capsys.readouterr()
    code, got = doctor(capsys, "--publish", where, "--keys", str(tmp_path / "k"))
    (keys,) = lines(got, "keys")
    assert keys["status"] == "OK", keys


def test_a_bad_setup_file_is_named_with_its_key(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    setup = tmp_path / "stage.toml"
    setup.write_text("[stage]\nwidht = 8.0\n")
    code, got = doctor(capsys, "--config", str(setup))
    (check,) = lines(got, "setup")
    assert (code, check["status"]) == (1, "FAIL")
    assert "widht" in check["found"]
    assert str(setup) in check["found"]


def test_the_page_is_one_line_a_check(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["doctor", "--seconds", "0.2"])
    out = capsys.readouterr().out.splitlines()
    statuses = [line.split()[0] for line in out if not line.startswith(" ")][:-1]
    assert set(statuses) <= {"OK", "WARN", "FAIL"}
    assert out[-1].endswith("checks")
    assert code == (1 if "FAIL" in statuses else 0)
