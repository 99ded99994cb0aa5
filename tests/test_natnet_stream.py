"""NatNet over real loopback sockets: our replay server and client against each other and
against the independent `natnet` 0.3.0 client; a hostile network; recording takes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine.natnet import (
    NatNetClient,
    NatNetTimeout,
    PerformerPose,
    ReplayServer,
    Version,
)
from pyengine.natnet.protocol import (
    DEFAULT_COMMAND_PORT,
    SUPPORTED_VERSIONS,
    FrameOfData,
    Message,
    ModelDefinitions,
    RigidBodyDescription,
    SkeletonData,
    SkeletonDescription,
    decode_model_definitions,
    decode_server_info,
    encode_frame,
    packet,
    response_float,
    skeleton_frame_bones,
    split_header,
)
from pyengine.natnet.record import BvhRecorder, repair_recording
from pyengine.natnet.skeleton import PerformerSkeleton
from tests.natnet_fake import FakeServer
from tests.ports import free_udp_port

if TYPE_CHECKING:
    from pathlib import Path

GROUP = "239.255.42.100"  # not Motive's default group: never meet a real one
SERVER = ("127.0.0.1", DEFAULT_COMMAND_PORT)


@pytest.fixture(scope="module")
def take() -> pyengine.Motion:
    """Two seconds of the embedded salsa take, in meters."""
    m = pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").scaled(0.01)
    return m.slice(0, 200)


def serve(take: pyengine.Motion, **kw: object) -> ReplayServer:
    opts: dict[str, object] = {"command_port": 0, "data_port": 0, "group": GROUP, "unit": "m"}
    opts.update(kw)
    return ReplayServer(take, **opts).start()  # type: ignore[arg-type]


@pytest.mark.parametrize("multicast", [False, True], ids=["unicast", "multicast"])
@pytest.mark.parametrize("version", SUPPORTED_VERSIONS, ids=str)
def test_a_whole_take_arrives_at_120_hz_and_reproduces_the_bvh(
    take: pyengine.Motion, version: Version, multicast: bool
) -> None:
    with serve(take, rate=120.0, version=version, multicast=multicast) as server:
        ref = server.motion.global_positions()
        with NatNetClient(command_port=server.command_port) as client:
            assert client.version == version
            assert client.multicast == multicast
            assert client.frame_rate == 120.0
            client.wait_for_pose(3.0)
            # Start the take over, as a Motive operator would, and take all of it.
            assert client.request("TimelineStop") == 0
            assert client.request("SetPlaybackCurrentFrame,0") == 0
            got: list[PerformerPose] = []
            with client.subscribe(got.append):
                assert client.request("TimelinePlay") == 0
                assert server.finished.wait(10.0)
                time.sleep(0.2)
            stats = client.stats()
    assert client.skeleton is not None
    assert client.skeleton.names == tuple(take.joint_names)
    first = next(i for i, p in enumerate(got) if np.allclose(p.positions, ref[0], atol=1e-6))
    poses = got[first:]
    assert len(poses) == len(ref)  # no frame lost
    numbers = [p.frame_number for p in poses]
    assert numbers == list(range(numbers[0], numbers[0] + len(ref)))
    pos = np.stack([p.positions for p in poses])
    np.testing.assert_allclose(pos, ref, rtol=0, atol=2e-6)  # float32 on the wire
    assert all(p.coordinates == "local" and p.complete for p in poses)
    assert stats.decode_errors == 0
    assert stats.drops == 0


@pytest.mark.parametrize("multicast", [False, True], ids=["unicast", "multicast"])
def test_the_independent_client_reads_our_stream(take: pyengine.Motion, multicast: bool) -> None:
    from natnet import NatNetClient as TheirClient

    frames: list[object] = []
    descriptions: list[object] = []
    data_port = free_udp_port()
    with serve(
        take, loop=True, multicast=multicast, data_port=data_port, version=Version(4, 1)
    ) as s:
        theirs = TheirClient(
            server_ip_address="127.0.0.1",
            local_ip_address="127.0.0.1",
            multicast_address=GROUP,
            command_port=s.command_port,
            data_port=data_port,
            use_multicast=multicast,
        )
        theirs.on_data_frame_received_event.handlers.append(frames.append)
        theirs.on_data_description_received_event.handlers.append(descriptions.append)
        with theirs:
            theirs.request_modeldef()
            theirs.run_async()
            deadline = time.monotonic() + 5.0
            while (len(frames) < 30 or not descriptions) and time.monotonic() < deadline:
                time.sleep(0.05)
            theirs.stop_async()
        bones = s._bones
    assert len(frames) >= 30
    assert descriptions
    (sk,) = descriptions[0].skeletons  # type: ignore[attr-defined]
    assert sk.name == s.name
    parents = take.parents
    for j, b in enumerate(sk.rigid_body_descriptions):
        assert (b.name, b.id_num, b.parent_id) == (take.joint_names[j], j + 1, parents[j] + 1)
    for f in frames:
        (skel,) = f.skeletons  # type: ignore[attr-defined]
        row = bones[f.prefix.frame_number % len(bones), 0]  # type: ignore[attr-defined]
        assert [b.id_num for b in skel.rigid_bodies] == row["id"].tolist()
        assert [b.pos for b in skel.rigid_bodies] == [tuple(p) for p in row["pos"].tolist()]
        assert [b.rot for b in skel.rigid_bodies] == [tuple(q) for q in row["rot"].tolist()]


def ask(s: socket.socket, port: int, data: bytes, expect: int) -> memoryview:
    s.settimeout(2.0)
    s.sendto(data, ("127.0.0.1", port))
    while True:
        msg, payload = split_header(s.recv(1 << 16))
        if msg == expect:
            return payload


def test_the_server_answers_what_clients_ask(take: pyengine.Motion) -> None:
    with (
        serve(take, multicast=False, version=Version(4, 2)) as srv,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger,
    ):
        p = srv.command_port
        c.bind(("127.0.0.1", 0))
        stranger.bind(("127.0.0.1", 0))
        # Before its handshake a client is neither answered nor streamed to.
        stranger.sendto(packet(Message.REQUEST_MODELDEF), ("127.0.0.1", p))
        stranger.sendto(packet(Message.KEEPALIVE), ("127.0.0.1", p))
        stranger.settimeout(0.3)
        with pytest.raises(TimeoutError):
            stranger.recv(1 << 16)
        info = decode_server_info(ask(c, p, packet(Message.CONNECT, b"Ping\0"), Message.SERVERINFO))
        assert info.natnet_version == Version(4, 2)
        assert info.clock_frequency == 10**9
        assert not info.multicast
        assert c.getsockname() in srv.clients
        assert stranger.getsockname() not in srv.clients
        assert srv.refused == 2
        ask(c, p, packet(Message.DISCOVERY, bytes(264)), Message.SERVERINFO)
        rate = ask(c, p, packet(Message.REQUEST, b"FrameRate\0"), Message.RESPONSE)
        assert response_float(int.from_bytes(rate, "little", signed=True)) == take.fps
        ask(c, p, packet(Message.REQUEST, b"TestRequest\0"), Message.UNRECOGNIZED_REQUEST)
        ask(c, p, packet(77), Message.UNRECOGNIZED_REQUEST)
        echo = ask(c, p, packet(Message.ECHOREQUEST, b"12345678"), Message.ECHORESPONSE)
        assert bytes(echo[:8]) == b"12345678"
        assert len(echo) == 16
        defs = decode_model_definitions(
            ask(c, p, packet(Message.REQUEST_MODELDEF), Message.MODELDEF), Version(4, 2)
        )
        (sk,) = defs.skeletons
        assert [b.id for b in sk.bones] == list(range(1, take.num_joints + 1))
        np.testing.assert_allclose([b.offset for b in sk.bones], take.offsets, atol=1e-6)
        # Several clients at once, each at the version it asked for.
        with (
            NatNetClient(command_port=p) as a,
            NatNetClient(command_port=p, version=Version(3, 0)) as b,
        ):
            assert (a.version, b.version) == (Version(4, 2), Version(3, 0))
            pa, pb = a.wait_for_pose(), b.wait_for_pose()
            for cl, q in ((a, pa), (b, pb)):
                cl.wait_for_pose(after=q.frame_number)
            for cl in (a, b):
                assert cl._cmd is not None
                assert cl._cmd.getsockname() in srv.clients


def models_of(take: pyengine.Motion) -> ModelDefinitions:
    bones = tuple(
        RigidBodyDescription(f"Perf_{n}", j + 1, int(take.parents[j]) + 1, tuple(take.offsets[j]))  # type: ignore[arg-type]
        for j, n in enumerate(take.joint_names)
    )
    return ModelDefinitions(skeletons=(SkeletonDescription("Perf", 5, bones),))


def frame(take: pyengine.Motion, n: int, version: Version, world: bool = False) -> bytes:
    i = n % take.num_frames
    if world:
        rot = take.global_rotations()[i]
        pos = take.global_positions()[i]
    else:
        rot = take.local_rotations()[i]
        pos = take.local_translations()[i]
    bones = skeleton_frame_bones(5, pos, rot)
    return encode_frame(
        FrameOfData(n, skeletons=(SkeletonData(5, bones),), timestamp=n / 100), version
    )


def settle(client: NatNetClient, frame_number: int) -> PerformerPose:
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        p = client.pose()
        if p is not None and p.frame_number == frame_number:
            return p
        time.sleep(0.01)
    raise AssertionError(f"frame {frame_number} never became the pose")


def test_a_hostile_network_is_counted_and_never_stops_ingestion(take: pyengine.Motion) -> None:
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    try:
        with NatNetClient(command_port=fake.port) as client:
            assert client.skeleton is None or client.skeleton.name == "Perf"
            for n in (1, 2, 3):
                fake.send(frame(take, n, v))
            assert settle(client, 3).names == tuple(take.joint_names)  # prefix stripped
            fake.send(frame(take, 5, v))  # 4 is lost
            fake.send(frame(take, 4, v))  # ... and arrives late
            fake.send(frame(take, 5, v))  # twice
            good = frame(take, 6, v)
            fake.send(good[: len(good) // 2])  # truncated
            fake.send(b"\x07\x00")  # shorter than a header
            fake.send(bytes(np.random.default_rng(1).integers(0, 256, 300, dtype=np.uint8)))
            fake.send(packet(Message.FRAMEOFDATA, good[4:-4] + b"\x01\x00\x00\x00"))  # bad EOD
            fake.send(b"\x07\x00\xdf\xff" + bytes(65503))  # maximal, all zeros: not a frame
            fake.send(packet(77, b"??"))  # unknown message type
            for n in range(6, 11):
                fake.send(frame(take, n, v))
            pose = settle(client, 10)
            s = client.stats()
        ref = take.global_positions()[10]
        np.testing.assert_allclose(pose.positions, ref, atol=2e-6)
        assert (s.frames, s.drops, s.out_of_order, s.duplicates) == (9, 1, 1, 1)
        assert s.decode_errors == 5
        assert s.unknown_messages == 1
        assert s.last_error is not None
    finally:
        fake.close()


def test_global_skeleton_coordinates_are_converted(take: pyengine.Motion) -> None:
    v = Version(4, 0)
    fake = FakeServer(models_of(take), v)
    try:
        with NatNetClient(command_port=fake.port) as client:
            for n in range(1, 40):
                fake.send(frame(take, n, v, world=True))
            pose = settle(client, 39)
    finally:
        fake.close()
    assert pose.coordinates == "global"
    np.testing.assert_allclose(pose.positions, take.global_positions()[39], atol=2e-6)
    # The local rotations recovered are the take's (up to the quaternion's sign).
    ours = pose.local_rotations.astype(np.float64)
    ref = take.local_rotations()[39].astype(np.float64)
    dots = np.abs(np.sum(ours * ref, axis=1))
    assert dots.min() > 1 - 1e-5
    np.testing.assert_allclose(pose.local_translations[1:], take.offsets[1:], atol=2e-6)
    assert pose.velocity != (0.0, 0.0)


def test_a_server_that_goes_away_and_comes_back(take: pyengine.Motion) -> None:
    port = free_udp_port()
    first = serve(take, command_port=port, multicast=False, loop=True)
    client = NatNetClient(command_port=port, silence=0.3).connect()
    try:
        client.wait_for_pose()
        first.stop()
        time.sleep(0.8)
        assert not client.stats().connected
        with serve(take, command_port=port, multicast=False, loop=True):
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not client.stats().connected:
                time.sleep(0.05)
            p = client.wait_for_pose()
            after = client.wait_for_pose(after=p.frame_number)
            s = client.stats()
        assert s.connected
        assert s.restarts >= 1
        assert after.frame_number != p.frame_number
    finally:
        client.close()
        first.stop()


def test_no_server_is_a_clear_timeout() -> None:
    port = free_udp_port()
    with pytest.raises(NatNetTimeout, match=rf"no NatNet server answered at 127\.0\.0\.1:{port}"):
        NatNetClient(command_port=port, timeout=0.3).connect()


def test_recording_reproduces_the_stream(take: pyengine.Motion, tmp_path: Path) -> None:
    from pyengine.natnet.record import record

    out = tmp_path / "performer.bvh"
    with (
        serve(take, multicast=True, loop=True) as s,
        NatNetClient(command_port=s.command_port) as c,
    ):
        rec = record(c, out, seconds=0.6)
    m = pyengine.load_bvh(out)
    assert m.num_frames == rec.frames > 30
    assert m.fps == pytest.approx(take.fps)
    ref = take.global_positions()
    got = m.global_positions()
    start = int(np.argmin([np.abs(got[0] - r).max() for r in ref]))
    idx = (start + np.arange(len(got))) % len(ref)
    np.testing.assert_allclose(got, ref[idx], atol=1e-5)


def test_lost_frames_are_filled_so_the_take_keeps_time(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    sk = PerformerSkeleton.from_description(models_of(take).skeletons[0])
    out = tmp_path / "gaps.bvh"
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    try:
        with (
            NatNetClient(command_port=fake.port) as client,
            BvhRecorder(out, sk, 0.01) as rec,
            client.subscribe(rec.write),
        ):
            for n in (1, 2, 3, 7, 8):
                fake.send(frame(take, n, v))
            settle(client, 8)
    finally:
        fake.close()
    m = pyengine.load_bvh(out)
    assert m.num_frames == 8
    assert rec.filled == 3
    g = m.global_positions()
    for k, n in enumerate([1, 2, 3, 3, 3, 3, 7, 8]):
        np.testing.assert_allclose(g[k], take.global_positions()[n], atol=1e-5)


def duet(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "pyengine", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_frames(path: Path, n: int) -> None:
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        if path.exists():
            try:
                if pyengine.load_bvh(path).num_frames >= n:
                    return
            except pyengine.BvhError:
                pass
        time.sleep(0.1)
    raise AssertionError(f"{path} never had {n} frames")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "kill"])
def test_an_interrupted_recording_keeps_what_it_had(
    take: pyengine.Motion, tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "take.bvh"
    with serve(take, multicast=False, loop=True) as s:
        proc = duet("record", str(out), "--command-port", str(s.command_port))
        try:
            wait_for_frames(out, 20)
            os.kill(proc.pid, sig)
            _, err = proc.communicate(timeout=60)  # a loaded machine took over 10 s
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()  # reaped and its pipes closed
    if sig == signal.SIGINT:
        assert proc.returncode == 0, err
    try:
        m = pyengine.load_bvh(out)
    except pyengine.BvhError:
        # Killed between a line and its count (a few microseconds): the repair recounts.
        assert sig == signal.SIGKILL
        repair_recording(out)
        m = pyengine.load_bvh(out)
    assert m.num_frames >= 20
    ref = take.global_positions()
    got = m.global_positions()
    start = int(np.argmin([np.abs(got[0] - r).max() for r in ref]))
    idx = (start + np.arange(len(got))) % len(ref)
    np.testing.assert_allclose(got, ref[idx], atol=1e-5)


def test_duet_natnet_serve_streams_a_take_and_ends(take: pyengine.Motion, tmp_path: Path) -> None:
    path = tmp_path / "short.bvh"
    pyengine.save_bvh(take.slice(0, 150), path)
    port = free_udp_port()
    proc = duet("natnet-serve", str(path), "--command-port", str(port), "--unicast", "--unit", "m")
    try:
        with NatNetClient(command_port=port, timeout=10.0) as c:
            p = c.wait_for_pose()
            assert c.skeleton is not None
            assert c.skeleton.name == "short"
            assert p.names == tuple(take.joint_names)
        out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "streaming short: 20 bones, 150 frames at 100 Hz" in out
    assert "streamed 150 frames" in out
    # The port is now taken by nobody; taking it twice is a one-line error.
    with serve(take, command_port=port):
        busy = duet("natnet-serve", str(path), "--command-port", str(port))
        _, err = busy.communicate(timeout=10)
    assert busy.returncode == 1
    assert err.strip().count("\n") == 0
    assert f"127.0.0.1:{port}" in err
    assert "in use" in err


def test_the_engine_follows_the_streamed_performer(take: pyengine.Motion) -> None:
    from pyengine.engine.engine import Engine
    from pyengine.natnet import follow

    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    engine = Engine(graph, seed=3)
    engine.set_mode("avoid")
    with (
        serve(take, multicast=False, loop=True) as s,
        NatNetClient(command_port=s.command_port) as c,
    ):
        c.wait_for_pose()
        with follow(engine, c):
            snap = engine.run(seconds=0.5)
        pose = c.pose()
    assert pose is not None
    assert snap.performer is not None
    assert snap.performer.pose is not None
    # The engine holds a pose the stream delivered: one of the take's frames.
    ref = take.global_positions()
    gaps = np.abs(ref - snap.performer.pose[None]).max(axis=(1, 2))
    assert gaps.min() < 2e-6
    assert snap.performer.position == pytest.approx(
        (float(snap.performer.pose[0, 0]), float(snap.performer.pose[0, 2])), abs=1e-6
    )
    assert not snap.performer.stale


def test_model_definitions_are_asked_again_when_the_stream_says_so(take: pyengine.Motion) -> None:
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    try:
        with NatNetClient(command_port=fake.port) as client:
            fake.send(frame(take, 1, v))
            settle(client, 1)
            asked = fake.model_requests
            changed = FrameOfData(
                2,
                skeletons=(
                    SkeletonData(
                        5,
                        skeleton_frame_bones(
                            5, take.local_translations()[2], take.local_rotations()[2]
                        ),
                    ),
                ),
                params=2,
            )
            fake.send(encode_frame(changed, v))
            unknown = FrameOfData(
                3,
                skeletons=(
                    SkeletonData(
                        9,
                        skeleton_frame_bones(
                            9, take.local_translations()[3], take.local_rotations()[3]
                        ),
                    ),
                ),
            )
            deadline = time.monotonic() + 3.0
            while fake.model_requests < asked + 1 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert fake.model_requests >= asked + 1  # "tracked models changed"
            asked = fake.model_requests
            fake.send(encode_frame(unknown, v))
            deadline = time.monotonic() + 3.0
            while fake.model_requests < asked + 1 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert fake.model_requests >= asked + 1  # a skeleton it has no description for
    finally:
        fake.close()


def test_no_packet_escapes_the_receive_loop(take: pyengine.Motion) -> None:
    """Mutated and random packets fed straight to the client's packet handler: every one is
    decoded or counted, none raises."""
    rng = np.random.default_rng(11)
    v = Version(4, 2)
    client = NatNetClient()
    client.version = v
    client._server_ip = SERVER[0]
    client._on_models(models_of(take))
    good = [frame(take, n, v) for n in range(1, 40)]
    sent = 3000
    for n in range(sent):
        base = bytearray(good[n % len(good)])
        kind = n % 3
        if kind == 0:
            for i in rng.integers(0, len(base), rng.integers(1, 8)):
                base[int(i)] = int(rng.integers(0, 256))
        elif kind == 1:
            base = base[: int(rng.integers(0, len(base)))]
        else:
            base = bytearray(rng.integers(0, 256, rng.integers(0, 600), dtype=np.uint8).tobytes())
        client._handle(memoryview(bytes(base)), time.monotonic(), SERVER)
    s = client.stats()
    counted = s.frames + s.decode_errors + s.unknown_messages + s.duplicates + s.out_of_order
    # A mutated id can turn a packet into another message the client takes quietly (an echo,
    # a response): nearly all, not all, are counted.
    assert 0.9 * sent <= counted <= sent
    assert s.decode_errors > sent // 3
    assert s.frames > 0


def test_a_pose_that_is_not_finite_never_reaches_the_take(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    sk = PerformerSkeleton.from_description(models_of(take).skeletons[0])
    out = tmp_path / "clean.bvh"
    rot, tr = take.local_rotations()[5], take.local_translations()[5]
    with BvhRecorder(out, sk, 0.01) as rec:
        rec.write_frame(1, rot, tr)
        bad = np.array(tr, dtype=np.float64)
        bad[0, 1] = np.nan
        rec.write_frame(2, rot, bad)
        rec.write_frame(3, rot, tr)
    assert (rec.frames, rec.skipped) == (3, 1)  # frame 2 refused, then filled as lost
    m = pyengine.load_bvh(out)
    assert m.num_frames == 3
    assert np.isfinite(m.channels).all()
    np.testing.assert_allclose(m.global_positions()[2], take.global_positions()[5], atol=1e-5)
