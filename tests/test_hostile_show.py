"""The show against hostile input, round two: files changed under it, requests built to hurt,
numbers no stage has. Each case failed before its fix (a crash, a hang, a value stored though
refused); each now gets a clear error and the show goes on."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import _core
from pyengine.engine.ensemble import Ensemble
from pyengine.show.codec import MAX_DEPTH, CodecError, pack, unpack
from pyengine.show.config import Config, ConfigError
from pyengine.show.control import (
    MAX_REQUEST_BYTES,
    ControlError,
    SetMode,
    SetTarget,
    decode_request,
)
from pyengine.show.server import Show

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path


def _nested(depth: int) -> object:
    v: object = []
    for _ in range(depth):
        v = [v]
    return v


# -- S1, S2: graph files ---------------------------------------------------------------------


def test_a_graph_file_changed_in_place_does_not_touch_the_show(
    graph: pyengine.MotionGraph, tmp_path: Path
) -> None:
    # Truncated (`: > file`), then overwritten in place with other bytes of its old length
    # (`cp other file` keeps the inode): a mapped graph died of SIGBUS or read the new bytes.
    # In a child process, so that a regression kills the child, not the suite.
    path = tmp_path / "show.duetgraph"
    pyengine.save_graph(graph, path)
    script = textwrap.dedent(
        f"""
        import os, numpy as np, pyengine
        path = {str(path)!r}
        size = os.path.getsize(path)
        g = pyengine.load_graph(path)
        e = pyengine.Engine(g, seed=3, foot_lock="everywhere")
        first = e.step(200).positions.copy()
        with open(path, "r+b") as f:
            f.truncate(0)
        e.step(500)
        with open(path, "r+b") as f:
            f.write(np.random.default_rng(0).integers(0, 256, size, dtype=np.uint8).tobytes())
        snap = e.step(2000)
        assert np.isfinite(snap.positions).all()
        again = pyengine.Engine(pyengine.loads_graph(pyengine.dumps_graph(g)), seed=3,
                                foot_lock="everywhere")
        assert np.array_equal(again.step(200).positions, first)
        print("danced", snap.tick)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "danced 2700" in out.stdout


def test_anything_but_a_regular_file_is_refused_as_a_graph(tmp_path: Path) -> None:
    fifo = tmp_path / "graph.fifo"
    os.mkfifo(fifo)
    # Opening a FIFO waits for a writer: this returned only when one came (never, here).
    with pytest.raises(OSError, match=r"not a regular file \(a FIFO\)") as info:
        pyengine.load_graph(fifo)
    assert str(fifo) in str(info.value)
    with pytest.raises(OSError, match="a directory"):
        pyengine.load_graph(tmp_path)
    with pytest.raises(OSError, match="a device"):
        pyengine.load_graph("/dev/zero")


@pytest.mark.parametrize("argv", [["info"], ["run", "--no-publish", "--seconds", "0.1", "-q"]])
def test_the_commands_refuse_a_fifo_as_a_graph(tmp_path: Path, argv: list[str]) -> None:
    fifo = tmp_path / "graph.duetgraph"
    os.mkfifo(fifo)
    out = subprocess.run(
        [sys.executable, "-m", "pyengine", argv[0], str(fifo), *argv[1:]],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1, out.stderr
    assert "not a regular file (a FIFO)" in out.stderr
    assert "Traceback" not in out.stderr


# -- S3: the codec's bounds ------------------------------------------------------------------


def test_a_deeply_nested_request_is_an_error_not_a_recursion() -> None:
    # 500 nested lists in a 530-byte request reached a RecursionError in the codec.
    data = pack({"cmd": "mode", "name": "avoid", "params": {"x": _nested(500)}})
    assert len(data) < 600
    with pytest.raises(ControlError, match=f"nested deeper than {MAX_DEPTH} levels"):
        decode_request(data)
    # Deeper than msgpack's own stack: still a CodecError, not a crash.
    with pytest.raises(CodecError):
        unpack(b"\x91" * 5000 + b"\x90")
    # What a record needs still decodes.
    ok = decode_request(pack({"cmd": "mode", "name": "avoid", "params": {"x": _nested(3)}}))
    assert isinstance(ok, SetMode)


def test_requests_are_bounded_in_bytes_and_values() -> None:
    big = pack({"cmd": "gesture", "name": "x" * MAX_REQUEST_BYTES})
    with pytest.raises(ControlError, match=f"at most {MAX_REQUEST_BYTES}"):
        decode_request(big)
    many = pack({"cmd": "mode", "name": "avoid", "params": {str(i): 1 for i in range(5000)}})
    assert len(many) < MAX_REQUEST_BYTES
    with pytest.raises(ControlError, match="more than 1024 values"):
        decode_request(many)


# -- S4: nothing refused is stored -----------------------------------------------------------


@pytest.mark.parametrize("bad", [(float("inf"), 1.0), (float("nan"), 0.0), (1.0, -float("inf"))])
def test_a_refused_target_is_never_stored(graph: pyengine.MotionGraph, bad: tuple) -> None:
    e = pyengine.Engine(graph, seed=1)
    e.set_target((1.0, 0.5))
    with pytest.raises(ValueError, match="finite"):
        e.set_target(bad)
    assert e.target == (1.0, 0.5)
    assert e.step(1).target == (1.0, 0.5)
    ens = Ensemble.create(graph, 3)
    with pytest.raises(ValueError, match="finite"):
        ens.set_target(bad)
    assert all(d.target is None for d in ens.engines)
    # Through the control channel: an error reply, and the published snapshot keeps no target.
    with Show(ens) as show:
        reply = show.handle(SetTarget(bad))
        assert not reply.ok
        assert "finite" in (reply.error or "")
        snap = ens.step(1)
        assert all(d.target is None for d in snap.dancers)


def test_a_refused_gesture_mapping_is_never_stored(graph: pyengine.MotionGraph) -> None:
    from pyengine.engine.gestures import GestureError, GestureRecording

    db = pyengine.load_default_database()
    m = db["party"].motion
    pos = m.global_positions()
    rec = GestureRecording(
        name="arms_up",
        joint_names=tuple(m.joint_names),
        rest=pos[0],
        positions=pos[100:160],
        frame_time=m.frame_time,
    )
    e = pyengine.Engine(graph)
    # Unknown gestures, modes and parameters were stored and failed only when a gesture fired.
    with pytest.raises(ValueError, match="no gesture is called 'nope'; the gestures: none"):
        e.map_gesture("nope", "pause")
    e.set_gestures([rec], {"arms_up": "mode:partner,near=1.5"})
    for action, said in [
        ("mode:no_such_mode", "unknown mode 'no_such_mode'"),
        ("mode:avoid,min_distance=nan", "not finite"),
        ("mode:avoid,min_distance=1e9", "min_distance"),
        ("mode:avoid,min_distanc=1", "min_distanc"),
    ]:
        with pytest.raises(ValueError, match=said):
            e.map_gesture("arms_up", action)
    with pytest.raises(GestureError):
        e.map_gesture("arms_up", "dance:wildly")
    with pytest.raises(ValueError, match="no gesture is called"):
        e.map_gesture("x" * 10_000, "pause")
    assert {k: str(v) for k, v in e.gesture_actions.items()} == {"arms_up": "mode:partner,near=1.5"}
    with pytest.raises(ValueError, match="unknown mode"):
        e.set_gestures([rec], {"arms_up": "mode:nope"})


# -- S7: one bound on the dancers ------------------------------------------------------------


def test_the_ensemble_has_one_bound_for_api_setup_and_command_line(
    graph: pyengine.MotionGraph, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main

    n = _core.MAX_DANCERS
    with pytest.raises(ValueError, match=f"1 to {n} dancers, not 1000000"):
        Ensemble.create(graph, 1_000_000)  # refused before a single engine is made
    with pytest.raises(ValueError, match=f"1 to {n} dancers, not 0"):
        Ensemble.create(graph, 0)
    with pytest.raises(ValueError, match=f"1 to {n}"):
        _core.Commitments(n + 1)
    setup = tmp_path / "setup.toml"
    setup.write_text("[engine]\ndancers = 1000000\n")
    with pytest.raises(ConfigError, match=f"dancers = 1000000: 1 to {n}"):
        Config.load(setup)
    with pytest.raises(SystemExit) as code:
        main(["run", "--dancers", "0", "--no-publish", "-q", "--seconds", "0.1"])
    assert code.value.code == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [
        f"duet run: error: argument --dancers: 0 is outside 1 to {n} (see duet run --help)"
    ]  # one line, not the usage and a list of every choice


def test_a_usage_error_is_one_line_with_a_suggestion(capsys: pytest.CaptureFixture[str]) -> None:
    from pyengine.cli import main

    with pytest.raises(SystemExit) as code:
        main(["run", "--mdoe", "avoid"])
    assert code.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        "duet run: error: unrecognized arguments: --mdoe; did you mean --mode? "
        "(see duet run --help)"
    ]


# -- S8: long native calls stop on Ctrl-C ----------------------------------------------------


def test_a_long_step_stops_on_ctrl_c() -> None:
    script = textwrap.dedent(
        """
        import sys, pyengine
        e = pyengine.Engine(pyengine.build_graph(pyengine.load_default_database(),
                                                  progress=False))
        try:
            # Inside the try: under load the Ctrl-C once landed between the print and the step.
            print("stepping", flush=True)
            e.step(10**12)
        except KeyboardInterrupt:
            print("interrupted at", e.tick, flush=True)
            sys.exit(130)
        """
    )
    p = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert p.stdout is not None
    assert p.stdout.readline().strip() == "stepping"
    p.send_signal(signal.SIGINT)
    try:
        out, err = p.communicate(timeout=60)  # it ran for 628 s, deaf to SIGINT
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()  # reaped and its pipes closed: nothing left to a later test
        pytest.fail("Engine.step(10**12) did not stop on SIGINT")
    assert p.returncode == 130, err
    assert "interrupted at" in out


# -- S11: stages and starts in range ---------------------------------------------------------


@pytest.mark.parametrize(
    ("stage", "start", "said"),
    [
        ((1e308, 1e308), (0.0, 0.0, 0.0), "width is 1e308 m"),
        ((float("inf"), 6.0), (0.0, 0.0, 0.0), "width is inf m"),
        ((8.0, float("nan")), (0.0, 0.0, 0.0), "depth is NaN m"),
        ((0.01, 6.0), (0.0, 0.0, 0.0), "width is 0.01 m"),
        ((8.0, 6.0), (float("nan"), 0.0, 0.0), "must be finite"),
        ((8.0, 6.0), (1e308, 0.0, 0.0), "must be finite"),
        ((8.0, 6.0), (0.0, 0.0, float("inf")), "must be finite"),
    ],
)
def test_stages_and_starts_out_of_range_are_refused_when_the_engine_is_made(
    graph: pyengine.MotionGraph, stage: tuple, start: tuple, said: str
) -> None:
    with pytest.raises(ValueError, match=said):
        pyengine.Engine(graph, stage=stage, start=start)


def test_every_view_draws_any_stage_in_bounded_work(graph: pyengine.MotionGraph) -> None:
    from frontends import GRID_LINES, grid_lines
    from frontends.monitor import stage_map

    snap = pyengine.Engine(graph).step(1)
    lo, hi = _core.STAGE_SIDE_RANGE
    for side in (lo, 8.0, 37.0, hi, 1e308, float("inf"), float("nan"), -3.0):
        lines = grid_lines(side)
        assert len(lines) <= GRID_LINES + 1
        if np.isfinite(side) and side > 0:
            assert lines
            assert max(lines) <= side / 2
            assert min(lines) >= -side / 2
        # The monitor looped over every square metre of a 1e308 m stage; NaN crashed it.
        rows = stage_map(snap, (side, side), 40, 12)
        assert len(rows) == 12
    assert grid_lines(8.0) == [-4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    assert grid_lines(100.0)[:3] == [-50.0, -45.0, -40.0]


# -- S6: outputs that fail, crowds PosiStageNet must split ------------------------------------


def test_posistagenet_splits_a_crowd_into_packets_it_can_say(graph: pyengine.MotionGraph) -> None:
    # Past about 546 dancers one chunk was over 32767 bytes and the output raised (which
    # unsubscribed the show's whole tick handler). Now any crowd is split into packets of at
    # most 1500 bytes, each frame's packets saying how many there are.
    import dataclasses
    import socket

    import pypsn

    from pyengine.show.outputs import PSN_MAX_PACKET, PsnOutput

    base = pyengine.Engine(graph, seed=1)
    base.set_performer((1.0, 2.0), velocity=(0.1, 0.0))
    one = base.step(1)
    crowd = tuple(
        dataclasses.replace(one, dancer=f"d{i}", root=(i * 0.01, 0.9, -1.0)) for i in range(1, 700)
    )
    snap = one.with_others(crowd)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    with PsnOutput("127.0.0.1", sock.getsockname()[1]) as out:
        out.send(snap)
        state = out.state()
    raw = []
    while True:
        try:
            raw.append(sock.recv(65536))
        except TimeoutError:
            break
    sock.close()
    assert state.dropped == 0
    assert raw
    assert all(len(p) <= PSN_MAX_PACKET for p in raw)
    parsed = [pypsn.parse_psn_packet(p) for p in raw]
    data = [p for p in parsed if isinstance(p, pypsn.psn_data_packet)]
    info = [p for p in parsed if isinstance(p, pypsn.psn_info_packet)]
    assert {p.info.packet_count for p in data} == {len(data)}
    assert {p.info.frame_id for p in data + info} == {data[0].info.frame_id}
    ids = sorted(t.id for p in data for t in p.trackers)
    assert ids == list(range(701))  # 700 dancers and the performer, each once
    by_id = {t.id: t for p in data for t in p.trackers}
    np.testing.assert_allclose(tuple(by_id[350].pos), (3.5, 0.9, -1.0), atol=1e-5)
    names = {t.tracker_id: t.tracker_name for p in info for t in p.trackers}
    assert names[0] == b"dancer"
    assert names[699] == b"d699"
    assert names[700] == b"performer"


def test_a_failing_output_is_counted_and_never_takes_the_show_with_it(
    graph: pyengine.MotionGraph,
) -> None:
    from pyengine.records import OutputState

    class Broken:
        def send(self, snap: object) -> None:
            raise RuntimeError("the lighting desk's driver fell over")

        def state(self) -> OutputState:
            return OutputState("broken", "desk", 0.0, 0, 0, 0)

        def close(self) -> None:
            pass

    class Counting(Broken):
        sent = 0

        def send(self, snap: object) -> None:
            self.sent += 1

    good = Counting()
    engine = pyengine.Engine(graph, seed=2)
    with Show(engine, outputs=[Broken(), good]) as show:
        for _ in range(50):
            engine.step(1)
        latest = show.latest()
    assert latest is not None
    snap, tel = latest
    assert snap.tick == 50  # the show's handler saw every tick
    assert good.sent == 50
    broken = tel.outputs[0]
    assert broken.failures == 50
    assert "fell over" in (broken.last_error or "")
    assert tel.outputs[1].failures == 0


# -- Rehearsal 2: NatNet out never talks to Motive's group, never is heard as the performer --


def _output(graph: pyengine.MotionGraph, **kw: object) -> object:
    from pyengine.show.outputs import NatNetOutput

    ref = graph.clip_motion(0)
    parents = [int(p) for p in ref.parents]
    return NatNetOutput("127.0.0.1", 0, graph.joint_names, parents, ref.offsets, 100.0, **kw)  # type: ignore[arg-type]


def test_natnet_out_defaults_are_not_motives(graph: pyengine.MotionGraph) -> None:
    from pyengine.natnet import protocol as p

    with _output(graph) as out:  # type: ignore[attr-defined]
        served = (out.server.group, out.server.data_port)
    assert served == (p.OUTPUT_MULTICAST_GROUP, p.OUTPUT_DATA_PORT)
    assert p.OUTPUT_MULTICAST_GROUP != p.DEFAULT_MULTICAST_GROUP
    assert p.OUTPUT_DATA_PORT not in (p.DEFAULT_DATA_PORT, p.DEFAULT_COMMAND_PORT)


def test_a_natnet_client_never_takes_a_duet_output_for_its_performer(
    graph: pyengine.MotionGraph,
) -> None:
    # --natnet-out multicast on Motive's group and port, and Duet's own client read its own
    # output as the performer (240 fps, 220k drops, 890 restarts). Here a replay server (the
    # stand-in for Motive) and a Duet output share one group and data port on one address:
    # the client follows the replay's frames only.
    import time

    from pyengine.natnet import NatNetClient, ReplayServer
    from tests.ports import free_udp_port

    group, port = "239.255.42.101", free_udp_port()
    take = pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").scaled(0.01)
    with (
        ReplayServer(
            take, command_port=0, data_port=port, group=group, unit="m", multicast=True, rate=100.0
        ).start() as motive,
        _output(graph, group=group, data_port=port, multicast=True) as out,
    ):
        eng = pyengine.Engine(graph, seed=1)
        ref = motive.motion.global_positions()
        with NatNetClient(command_port=motive.command_port) as client:
            client.wait_for_pose(3.0)
            got: list[object] = []
            with client.subscribe(got.append):
                for _ in range(150):  # 1.5 s of the virtual dancer on the same stream
                    out.send(eng.step(1))  # type: ignore[attr-defined]
                    time.sleep(0.01)
            stats = client.stats()
    assert stats.duet_frames > 50  # heard, and dropped
    assert stats.restarts == 0
    assert len(got) > 50
    for pose in got:
        # Every pose is a frame of the replayed take, none the virtual dancer's.
        err = np.abs(ref - pose.positions).max(axis=(1, 2))  # type: ignore[attr-defined]
        assert err.min() < 1e-4


def test_a_natnet_client_refuses_a_duet_output_as_its_server(graph: pyengine.MotionGraph) -> None:
    from pyengine.natnet import NatNetClient

    with _output(graph, multicast=False) as out:  # type: ignore[attr-defined]
        client = NatNetClient(command_port=out.server.command_port, timeout=3.0)
        with pytest.raises(OSError, match=r"is a Duet output .* not Motive"):
            client.connect()


def test_natnet_out_on_the_inputs_stream_is_refused_at_start(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from pyengine.cli import main
    from pyengine.natnet import ReplayServer
    from tests.ports import free_udp_port

    group, port = "239.255.42.101", free_udp_port()
    take = pyengine.default_data_dir() / "wander.bvh"
    with ReplayServer(take, command_port=0, data_port=port, group=group).start() as motive:
        argv = ["run", "--natnet", "127.0.0.1", "--command-port", str(motive.command_port)]
        argv += ["--no-publish", "-q", "--seconds", "0.1", "--frontend", "none"]
        out = ["--natnet-out", f"127.0.0.1:{free_udp_port()}", "--natnet-out-group", group]
        assert main([*argv, *out, "--natnet-out-data-port", str(port)]) == 1
        err = capsys.readouterr().err
        assert f"NatNet out multicast on {group}:{port} collides with the NatNet input" in err
        same_port = ["--natnet-out", f"127.0.0.1:{motive.command_port}"]
        assert main([*argv, *same_port]) == 1
        assert "(the same command port)" in capsys.readouterr().err
        assert main([*argv, *out, "--natnet-out-data-port", str(free_udp_port())]) == 0


# -- S9, S10: distributed builds that cannot reach a scheduler or ask for too many workers --


def _listener(kind: str) -> tuple[Callable[[], None], int]:
    """A loopback TCP server that is not a Dask scheduler: ``silent`` accepts and says
    nothing, ``http`` answers every connection as a web server. Returns a function that
    closes it and every connection it accepted (one left to the collector is a warning
    that fails whichever test happens to be running then)."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            if kind == "http":
                conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nhi")
            held.append(conn)

    def close() -> None:
        with contextlib.suppress(OSError):
            srv.shutdown(socket.SHUT_RDWR)  # wakes the accept (a bare close does not)
        srv.close()
        # The thread may be between an accept and keeping what it accepted: close only once
        # it has stopped, or a connection escapes to the collector (it did, on a loaded run).
        thread.join(timeout=10)
        for conn in held:
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return close, int(srv.getsockname()[1])


@pytest.mark.parametrize("kind", ["silent", "http", "closed", "bad-host"])
def test_a_cluster_that_is_not_a_dask_scheduler_fails_within_seconds(
    kind: str, tmp_path: Path
) -> None:
    import socket
    import time

    pytest.importorskip("distributed")
    from pyengine.cli import main
    from pyengine.library.distributed import CONNECT_TIMEOUT

    close: Callable[[], None] | None = None
    if kind in ("silent", "http"):
        close, port = _listener(kind)
        where = f"tcp://127.0.0.1:{port}"
    elif kind == "closed":
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        where = f"tcp://127.0.0.1:{port}"
    else:
        where = "tcp://no-such-host.invalid:8786"
    start = time.monotonic()
    try:
        code = main(["build", "--cluster", where, "-q", "-o", str(tmp_path / "g.duetgraph")])
    finally:
        if close is not None:
            close()
    assert code == 1
    # It hung past Ctrl-C (a web server, a silent listener) or took 30 s (a closed port).
    assert time.monotonic() - start < CONNECT_TIMEOUT + 20
    assert not (tmp_path / "g.duetgraph").exists()


def test_local_workers_are_bounded_by_the_cores(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main
    from pyengine.library.distributed import max_workers

    # 1000 workers spawned 63 processes and 2.3 GB in 13 s, deaf to Ctrl-C.
    out = tmp_path / "g.duetgraph"
    assert main(["build", "--workers", "1000", "-q", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"1 to {max_workers()} workers (this machine's cores), not 1000" in err
    with pytest.raises(ValueError, match="this machine's cores"):
        pyengine.build_graph(pyengine.load_default_database(), workers=1000, progress=False)


def test_a_build_checks_where_it_writes_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main

    missing = tmp_path / "nonexistent" / "x.duetgraph"
    assert main(["build", "-q", "-o", str(missing)]) == 1
    assert "does not exist" in capsys.readouterr().err
    assert main(["build", "-q", "-o", str(tmp_path)]) == 1
    assert "it is a folder" in capsys.readouterr().err


# -- Smaller defects -------------------------------------------------------------------------


def test_ipv6_hosts_are_split_right() -> None:
    from pyengine.show.outputs import parse_target

    assert parse_target("[::1]:9000") == ("::1", 9000)
    assert parse_target("::1", 39539) == ("::1", 39539)
    assert parse_target("fe80::1%eth0", 7) == ("fe80::1%eth0", 7)
    assert parse_target("10.0.0.5:9000") == ("10.0.0.5", 9000)
    for bad in ("[::1", "[::1]9000", "[::1]:0", "host:99999"):
        with pytest.raises(ValueError, match="expected"):
            parse_target(bad, 9000)


def test_vmc_ports_counted_up_never_pass_65535(capsys: pytest.CaptureFixture[str]) -> None:
    from pyengine.cli import main

    argv = ["run", "--no-publish", "-q", "--seconds", "0.1", "--frontend", "none"]
    assert main([*argv, "--dancers", "3", "--vmc", "127.0.0.1:65534"]) == 1
    assert "3 dancers take ports 65534 to 65536, past 65535" in capsys.readouterr().err


def test_keys_stay_in_their_folder_and_clients_can_be_added(tmp_path: Path) -> None:
    from pyengine.show.keys import KeysError, load_client_keys, load_server_keys, make_keys

    keys = tmp_path / "keys"
    for name in ("../../x", "../server", "a/b", "", "x" * 65):
        with pytest.raises(KeysError, match="client name"):
            make_keys(keys, (name,))
    assert not (tmp_path / "x.key").exists()
    make_keys(keys, ("client",))
    server = load_server_keys(keys)
    # A frontend added later: the engine's keys stay, the new client is authorized.
    written = make_keys(keys, ("lights",))
    assert sorted(p.name for p in written) == ["lights.key", "lights.key", "lights.key_secret"]
    assert load_server_keys(keys).public == server.public
    assert load_client_keys(keys, "lights").server == server.public
    with pytest.raises(KeysError, match="never overwritten"):
        make_keys(keys, ("lights",))


@pytest.mark.parametrize(
    ("setup", "said"),
    [
        ("[natnet]\ncommand_port = 70000\n", "command_port = 70000: 1 to 65535"),
        ("[natnet]\ndata_port = 0\n", "data_port = 0: 1 to 65535"),
        ("[engine]\nseed = -1\n", "seed = -1: 0 to"),
        ("[engine]\nseed = 9223372036854775807\n[stage]\nwidth = 1e308\n", "width is 1e308"),
        ("[modes.avoidd]\nmin_distance = 1.0\n", "[modes.avoidd] is no mode"),
        ("[engine]\nstart = [nan, 0, 0]\n", "must be finite"),
        ("[engine]\nstart = [0, 0, inf]\n", "must be finite"),
        # tomllib recurses once a level: a RecursionError (an internal error) before.
        ("[engine]\nstart = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
        ("[engine]\nx = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n", "nested too deeply"),
    ],
)
def test_setup_files_out_of_range_are_one_line(
    setup: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main

    f = tmp_path / "setup.toml"
    f.write_text(setup)
    argv = ["run", "--config", str(f), "--no-publish", "-q", "--seconds", "0.1"]
    assert main([*argv, "--frontend", "none"]) == 1
    err = capsys.readouterr().err
    assert said in err
    assert "internal error" not in err
    assert len(err.strip().splitlines()) == 1


def test_seeds_out_of_range_are_refused(graph: pyengine.MotionGraph) -> None:
    for bad in (-1, 2**64, 1.5, True):
        with pytest.raises(ValueError, match="the seed is a whole number"):
            pyengine.Engine(graph, seed=bad)  # type: ignore[arg-type]
    assert pyengine.Engine(graph, seed=np.int64(5)).seed == 5


def test_a_show_with_a_performer_keeps_clear_by_default() -> None:
    # `duet run` defaulted to random, which ignores the performer.
    from pyengine.cli import build_parser
    from pyengine.cli.show import _show

    take = str(pyengine.default_data_dir() / "wander.bvh")
    for extra, mode in ((["--replay", take], "avoid"), ([], "random")):
        args = build_parser().parse_args(["run", "--no-publish", "-q", *extra])
        show, _ = _show(args)
        with show:
            assert show.engine.mode == mode, extra


def test_ctrl_c_ends_a_show_with_exit_code_130(tmp_path: Path) -> None:
    import time

    argv = ["run", "--no-publish", "-q", "--frontend", "none", "--record", str(tmp_path / "t.bvh")]
    p = subprocess.Popen(
        [sys.executable, "-m", "pyengine", *argv], stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "t.bvh").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()  # reaped and its pipe closed: nothing left to a later test
    assert p.returncode == 130, err  # it said 0
    assert "recorded" in err


def test_a_wav_clock_refuses_a_fifo_and_a_file_too_short_to_hear(tmp_path: Path) -> None:
    from pyengine.music.audio import MIN_CLOCK_SECONDS, AudioFileClock, write_wav
    from pyengine.music.clock import ClockError, parse_clock

    fifo = tmp_path / "music.wav"
    os.mkfifo(fifo)
    # Opening the FIFO blocked the show's start.
    with pytest.raises(ClockError, match="not a regular file"):
        parse_clock(f"audio:{fifo}")
    one = tmp_path / "one.wav"
    write_wav(one, np.zeros(1), 44100)  # one sample slowed the show to 11 ticks a second
    with pytest.raises(ClockError, match=f"needs at least {MIN_CLOCK_SECONDS:g} s"):
        AudioFileClock(one)


@pytest.mark.parametrize(
    ("manifest", "said"),
    [
        ('[[clip]]\nfile = "F"\nbmp = 120\n', "[[clip]] number 1: unknown key 'bmp'"),
        ('[databse]\nframe_rate = 60\n[[clip]]\nfile = "F"\n', "unknown table [databse]"),
        ('[[clip]]\nfile = "F"\nbpm = "fast"\n', "bpm = 'fast' has the wrong type"),
        ('[[clip]]\nfile = "F"\nbpm = 120\nbeats_per_measure = 3.7\n', "beats_per_measure = 3.7"),
        ("[[clip]]\nfile = 3\n", "file = 3 has the wrong type"),
        ('[database]\nrename = { Hip = "Nowhere" }\n[[clip]]\nfile = "F"\n', "'Nowhere'"),
        ("[[clip]]\nfile = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
    ],
)
def test_manifests_with_a_wrong_key_or_value_name_it(
    manifest: str, said: str, tmp_path: Path
) -> None:
    from pyengine.library.database import DatabaseError

    take = pyengine.default_data_dir() / "wander.bvh"
    f = tmp_path / "manifest.toml"
    f.write_text(manifest.replace('"F"', repr(str(take)).replace("'", '"')))
    with pytest.raises(DatabaseError, match=r"manifest\.toml|Nowhere") as info:
        pyengine.Database.load(f)
    assert said in str(info.value)


@pytest.mark.parametrize(
    ("extra", "said"),
    [
        (["--start", "1", "--end", "2", "--threshold", "-1"], "threshold"),
        (["--start", "1", "--end", "1e308"], "not within the take"),
        (["--start", "nan", "--end", "2"], "not finite"),
    ],
)
def test_a_gesture_that_cannot_be_recorded_writes_nothing(
    extra: list[str], said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main

    take = pyengine.default_data_dir() / "party.bvh"
    out = tmp_path / "gestures"
    argv = ["gesture", "record", "wave", "--bvh", str(take), "--out", str(out), *extra]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert said in err
    assert "internal error" not in err
    assert not out.exists() or not any(out.iterdir())  # it said so and wrote the file anyway


@pytest.mark.parametrize(
    ("argv", "code", "said"),
    [
        # Silently ignored before: the dancer never got there, the run gave no picture.
        (["run", "--target", "20,20"], 1, "the target (20, 20) is off the 8 x 6 m stage"),
        (["run", "--target", "0,3.5", "--stage", "8,6"], 1, "z from -3 to 3"),
        (["run", "--screenshot", "{tmp}/x.png"], 2, "--screenshot needs --frontend stage"),
        # An OverflowError after the database loaded; minutes of refused pairs.
        (["build", "--window", "1e308", "-o", "{tmp}/g.duetgraph"], 1, "not a number of"),
        (["build", "--window", "100", "-o", "{tmp}/g.duetgraph"], 1, "longer than every clip"),
    ],
)
def test_hostile_command_lines_are_one_line(
    argv: list[str],
    code: int,
    said: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from pyengine.cli import main

    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if argv[0] == "run":
        argv += ["--no-publish", "-q", "--seconds", "0.1"]
    if code == 2:
        with pytest.raises(SystemExit) as info:
            main(argv)
        got = info.value.code
    else:
        got = main(argv)
    err = capsys.readouterr().err
    assert got == code, err
    assert said in err
    assert "internal error" not in err
    assert len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_target_off_the_stage_is_refused_and_the_old_one_kept(
    graph: pyengine.MotionGraph,
) -> None:
    eng = pyengine.Engine(graph, stage=(8.0, 6.0))
    eng.set_target((3.9, -2.9))  # inside, near a corner: reachable
    with pytest.raises(ValueError, match=r"off the 8 x 6 m stage"):
        eng.set_target((4.01, 0.0))
    assert eng.step(1).target == pytest.approx((3.9, -2.9))
