"""The show's network stance: loopback by default, CURVE keys required beyond it (or an
explicit --insecure), only authorized frontends get snapshots or control."""

from __future__ import annotations

import stat
import time
from typing import TYPE_CHECKING

import pytest

import pyengine
from pyengine.cli import main
from pyengine.show.keys import (
    KeysError,
    is_loopback,
    load_client_keys,
    load_server_keys,
    make_keys,
)
from pyengine.show.remote import EngineUnreachable, RemoteEngine
from pyengine.show.server import Show
from tests.ports import free_tcp_pair

if TYPE_CHECKING:
    from pathlib import Path


def test_keys_are_made_once_with_private_secrets(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    written = make_keys(keys, ("client", "lights"))
    names = sorted(p.relative_to(keys).as_posix() for p in written)
    assert names == sorted(
        [
            "server.key",
            "server.key_secret",
            "client.key",
            "client.key_secret",
            "lights.key",
            "lights.key_secret",
            "authorized/client.key",
            "authorized/lights.key",
        ]
    )
    for p in written:
        if p.name.endswith("_secret"):
            assert stat.S_IMODE(p.stat().st_mode) == 0o600
    s = load_server_keys(keys)
    c = load_client_keys(keys, "lights")
    assert c.server == s.public
    assert len(s.secret) == 40  # Z85 of 32 bytes
    with pytest.raises(KeysError, match="never overwritten"):
        make_keys(keys)
    with pytest.raises(KeysError, match="is missing"):
        load_client_keys(keys, "nobody")


@pytest.mark.parametrize(
    ("address", "local"),
    [
        ("tcp://127.0.0.1:5570", True),
        ("tcp://127.8.0.2:5570", True),
        ("tcp://localhost:5570", True),
        ("tcp://[::1]:5570", True),
        ("ipc:///tmp/duet", True),
        ("tcp://0.0.0.0:5570", False),
        ("tcp://*:5570", False),
        ("tcp://192.168.1.20:5570", False),
        ("tcp://eth0:5570", False),
    ],
)
def test_what_counts_as_loopback(address: str, local: bool) -> None:
    assert is_loopback(address) is local


def test_listening_beyond_loopback_needs_keys_or_insecure(
    graph: pyengine.MotionGraph, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    port = free_tcp_pair()
    engine = pyengine.Engine(graph)
    with pytest.raises(OSError, match=r"refusing to listen on tcp://0\.0\.0\.0"):
        Show(engine, publish=f"tcp://0.0.0.0:{port}")
    # Loopback publishing, control beyond it: refused too.
    with pytest.raises(OSError, match=r"refusing to listen on tcp://0\.0\.0\.0"):
        Show(engine, publish=f"tcp://127.0.0.1:{port}", control=f"tcp://0.0.0.0:{port + 1}")
    argv = ["run", "--publish", f"tcp://0.0.0.0:{port}", "--seconds", "0.2", "-q"]
    assert main(argv) == 1
    assert "duet keys DIR" in capsys.readouterr().err
    assert main([*argv, "--insecure"]) == 0
    keys = tmp_path / "k"
    make_keys(keys)
    assert main([*argv, "--keys", str(keys)]) == 0


def test_with_keys_only_authorized_frontends_see_and_steer(
    graph: pyengine.MotionGraph, tmp_path: Path
) -> None:
    keys, other = tmp_path / "keys", tmp_path / "other"
    make_keys(keys)
    make_keys(other)  # a valid pair the engine never authorized (and another server key)
    port = free_tcp_pair()
    address = f"tcp://127.0.0.1:{port}"
    engine = pyengine.Engine(graph, seed=1)
    with Show(engine, publish=address, keys=keys) as show:
        assert show.secure
        ok = RemoteEngine(address, keys=keys, timeout=2.0)
        plain = RemoteEngine(address, timeout=0.5)
        stranger = RemoteEngine(address, keys=other, timeout=0.5)
        try:
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and ok.received == 0:
                engine.step(5)
                for r in (ok, plain, stranger):
                    r.latest(wait=0.02)
            # Control from the authorized frontend is answered between ticks.
            reply: list[object] = []

            def ask() -> None:
                reply.append(ok.set_mode("avoid"))

            import threading

            t = threading.Thread(target=ask)
            t.start()
            end = time.monotonic() + 5.0
            while t.is_alive() and time.monotonic() < end:
                show._poll()
                time.sleep(0.005)
            t.join()
            assert ok.received > 0
            assert reply
            assert engine.mode == "avoid"
            assert plain.received == 0
            assert stranger.received == 0
            for r in (plain, stranger):
                with pytest.raises(EngineUnreachable):
                    r.set_mode("seek")
            assert engine.mode == "avoid"
        finally:
            for r in (ok, plain, stranger):
                r.close()


def _told(remote: RemoteEngine, engine: pyengine.Engine | None, said: str) -> str:
    """What ``remote`` says of its silence once the connection has shown ``said`` (within
    seconds; the handshakes retry every 100 ms), ``engine`` ticking meanwhile."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        if engine is not None:
            engine.step(2)
        remote.latest(wait=0.02)
        if said in remote.silence():
            break
    return remote.silence()


@pytest.mark.parametrize(
    ("engine_keys", "frontend_keys", "said"),
    [
        ("keys", None, "the engine there wants keys: pass --keys"),
        ("keys", "other", "does not know these keys: is server.key"),
        ("keys", "late", "the engine refused this frontend's key"),
        (None, "keys", "the engine there takes no keys: leave out --keys"),
        (None, None, "an engine let this frontend in and has sent no snapshot"),
    ],
)
def test_a_refused_frontend_is_told_why_not_that_no_engine_publishes(
    graph: pyengine.MotionGraph,
    tmp_path: Path,
    engine_keys: str | None,
    frontend_keys: str | None,
    said: str,
) -> None:
    keys, other = tmp_path / "keys", tmp_path / "other"
    make_keys(keys, clients=("client", "late"))
    (keys / "authorized" / "late.key").unlink()  # a frontend the engine no longer lets in
    make_keys(other)
    port = free_tcp_pair()
    address = f"tcp://127.0.0.1:{port}"
    engine = pyengine.Engine(graph, seed=1)
    folder = {"keys": keys, "other": other, "late": keys, None: None}
    name = "late" if frontend_keys == "late" else "client"
    with (
        Show(engine, publish=address, keys=folder[engine_keys]),
        RemoteEngine(address, keys=folder[frontend_keys], name=name) as remote,
    ):
        if frontend_keys is None and engine_keys is None:
            # Let in, and the engine has not ticked: nothing is published yet.
            assert said in _told(remote, None, said)
            engine.step(2)
            assert remote.latest(wait=5.0) is not None
            return
        assert said in _told(remote, engine, said)
        assert remote.received == 0
    with RemoteEngine(address) as gone:
        assert _told(gone, engine, "nothing").startswith("nothing listens there")


def test_duet_keys_makes_a_folder_the_engine_and_frontends_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "stage-keys"
    assert main(["keys", str(folder), "--client", "monitor", "--client", "lights"]) == 0
    out = capsys.readouterr().out.split()
    assert str(folder / "authorized" / "lights.key") in out
    load_server_keys(folder)
    assert load_client_keys(folder / "monitor.key_secret") == load_client_keys(folder, "monitor")
    assert main(["keys", str(folder), "--client", "monitor"]) == 1
    assert "never overwritten" in capsys.readouterr().err
    # Another frontend joins the folder; the engine's keys stay as they were.
    server = load_server_keys(folder).public
    assert main(["keys", str(folder), "--client", "desk"]) == 0
    assert load_client_keys(folder, "desk").server == server


def test_one_loopback_rule_for_the_show_and_natnet() -> None:
    from pyengine.natnet import NatNetClient
    from pyengine.net import is_loopback_host

    for host, local in (
        ("localhost", True),
        ("127.0.0.1", True),
        ("127.3.2.1", True),
        ("::1", True),
        ("[::1]", True),
        ("10.0.0.5", False),
        ("eth0", False),
        ("*", False),
    ):
        assert is_loopback_host(host) is local, host
        assert is_loopback(f"tcp://{host}:5570") is local, host
    # NatNet's receiving interface follows the same rule (it missed ::1 and localhost forms).
    assert NatNetClient("127.0.0.2").interface == "127.0.0.1"
    assert NatNetClient("10.0.0.5").interface == "0.0.0.0"
