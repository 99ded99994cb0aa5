"""The live path under ordinary stage events and hostile senders: a Motive restart (same or
another skeleton), forged packets from other addresses, non-finite performer data."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

import pyengine
from pyengine.natnet import NatNetClient, PerformerPose, ReplayServer, Version
from pyengine.natnet.protocol import (
    FrameOfData,
    ModelDefinitions,
    RigidBodyDescription,
    ServerInfo,
    SkeletonData,
    SkeletonDescription,
    encode_frame,
    encode_model_definitions,
    encode_server_info,
    skeleton_frame_bones,
)
from pyengine.natnet.skeleton import PerformerSkeleton
from tests.natnet_fake import FakeServer
from tests.ports import free_udp_port
from tests.test_natnet_stream import GROUP, frame, models_of, settle


@pytest.fixture(scope="module")
def take() -> pyengine.Motion:
    m = pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").scaled(0.01)
    return m.slice(0, 200)


class Poses:
    """Every pose a client delivers to its subscribers, with the time it was delivered."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.got: list[tuple[float, PerformerPose]] = []

    def __call__(self, pose: PerformerPose) -> None:
        with self.lock:
            self.got.append((time.monotonic(), pose))

    def since(self, t: float) -> list[tuple[float, PerformerPose]]:
        with self.lock:
            return [(at, p) for at, p in self.got if at >= t]


@pytest.mark.parametrize("multicast", [False, True], ids=["unicast", "multicast"])
@pytest.mark.parametrize("scale", [1.0, 1.25], ids=["same-skeleton", "longer-bones"])
def test_a_restarted_server_is_followed_at_once_with_every_frame(
    take: pyengine.Motion, multicast: bool, scale: float
) -> None:
    cmd, data = free_udp_port(), free_udp_port()
    ports = {"command_port": cmd, "data_port": data, "group": GROUP, "unit": "m"}
    before = ReplayServer(take, loop=True, multicast=multicast, name="Perf", **ports).start()  # type: ignore[arg-type]
    client = NatNetClient(command_port=cmd).connect()
    poses = Poses()
    client.subscribe(poses)
    after_take = take.scaled(scale)
    try:
        client.wait_for_pose()
        time.sleep(0.3)
        before.stop()
        time.sleep(0.05)
        restarted = time.monotonic()
        after = ReplayServer(after_take, loop=True, multicast=multicast, name="Perf", **ports)  # type: ignore[arg-type]
        with after.start():
            time.sleep(1.5)
            sent = after.frames_sent
        s = client.stats()
    finally:
        client.close()
        before.stop()
    new = poses.since(restarted)
    assert new, "no pose from the restarted server"
    # Followed within a second, and from then on no frame is missing.
    assert new[0][0] - restarted < 1.0
    numbers = np.array([p.frame_number for _, p in new])
    assert (np.diff(numbers) == 1).all(), numbers[:20]
    assert numbers[-1] >= sent - 5
    if multicast:
        assert numbers[0] == 0  # frames sent before the definitions came were held, not lost
    assert s.out_of_order == 0
    # The new skeleton, read in the right coordinates: every pose is the new take's frame.
    ref = after_take.global_positions()
    for _, p in new:
        np.testing.assert_allclose(p.positions, ref[p.frame_number % len(ref)], atol=2e-5)
        assert p.coordinates == "local"
    head = after_take.joint_names.index("Head")
    assert float(new[-1][1].positions[head, 1]) == pytest.approx(
        float(ref[numbers[-1] % len(ref), head, 1]), abs=1e-5
    )


def test_skeletons_with_the_same_bones_are_equal_and_others_are_not(
    take: pyengine.Motion,
) -> None:
    desc = models_of(take).skeletons[0]
    a = PerformerSkeleton.from_description(desc)
    b = PerformerSkeleton.from_description(desc)
    longer = PerformerSkeleton.from_description(models_of(take.scaled(1.1)).skeletons[0])
    assert a == b
    assert hash(a) == hash(b)
    assert a != longer
    assert a != "Perf"


def forged_models(take: pyengine.Motion, bone_id: int) -> ModelDefinitions:
    """The take's skeleton with its fourth bone's id replaced by ``bone_id``."""
    ids = [bone_id if j == 3 else j + 1 for j in range(take.num_joints)]
    bones = tuple(
        RigidBodyDescription(f"Perf_{n}", ids[j], int(take.parents[j]) + 1, tuple(take.offsets[j]))  # type: ignore[arg-type]
        for j, n in enumerate(take.joint_names)
    )
    return ModelDefinitions(skeletons=(SkeletonDescription("Perf", 5, bones),))


def test_forged_packets_from_other_senders_are_refused_and_counted(
    take: pyengine.Motion,
) -> None:
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    strangers = []
    for host in ("127.0.0.2", "127.0.0.1"):  # another address; the server's address, another port
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((host, 0))
        strangers.append(s)
    try:
        with NatNetClient(command_port=fake.port) as client:
            for n in (1, 2, 3):
                fake.send(frame(take, n, v))
            settle(client, 3)
            skeleton = client.skeleton
            assert fake.client is not None
            wrong = take.local_translations()[7] + 5.0
            forged_frame = encode_frame(
                FrameOfData(
                    4,
                    skeletons=(
                        SkeletonData(5, skeleton_frame_bones(5, wrong, take.local_rotations()[7])),
                    ),
                ),
                v,
            )
            forged = [
                encode_server_info(
                    ServerInfo("Evil", Version(1, 0), Version(3, 0), 1, 1511, False, GROUP)
                ),
                encode_model_definitions(forged_models(take, 2**31 - 1), v),
                encode_model_definitions(models_of(take.scaled(2.0)), v),
                forged_frame,
            ]
            # Another host may send nothing; the server's host, only from the server's ports
            # (frames from its data port, of which a restart picks another).
            refused = [*forged, *forged[:3]]
            for pkt in forged:
                strangers[0].sendto(pkt, fake.client)
            for pkt in forged[:3]:
                strangers[1].sendto(pkt, fake.client)
            time.sleep(0.3)
            fake.send(frame(take, 5, v))
            pose = settle(client, 5)
            st = client.stats()
            assert client.version == v
            assert client.skeleton == skeleton
        np.testing.assert_allclose(pose.positions, take.global_positions()[5], atol=2e-6)
        assert st.rejected == len(refused)
        assert st.frames == 4
        assert st.decode_errors == 0
    finally:
        fake.close()
        for s in strangers:
            s.close()


def test_an_absurd_bone_id_from_the_server_is_refused_without_allocating(
    take: pyengine.Motion,
) -> None:
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    try:
        with NatNetClient(command_port=fake.port) as client:
            fake.send(frame(take, 1, v))
            settle(client, 1)
            skeleton = client.skeleton
            fake.send(encode_model_definitions(forged_models(take, 2**31 - 1), v))
            deadline = time.monotonic() + 2.0
            while client.stats().decode_errors == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            st = client.stats()
            assert client.skeleton == skeleton
            fake.send(frame(take, 2, v))
            settle(client, 2)
        assert st.decode_errors == 1
        assert st.last_error is not None
        assert "2147483647" in st.last_error
    finally:
        fake.close()
    with pytest.raises(ValueError, match="outside 0 to 65535"):
        PerformerSkeleton.from_description(forged_models(take, 70000).skeletons[0])


def nan_frame(take: pyengine.Motion, n: int, v: Version) -> bytes:
    tr = take.local_translations()[n].copy()
    tr[4, 1] = np.nan
    bones = skeleton_frame_bones(5, tr, take.local_rotations()[n])
    return encode_frame(FrameOfData(n, skeletons=(SkeletonData(5, bones),), timestamp=n / 100), v)


def test_non_finite_frames_are_counted_and_skipped_and_following_goes_on(
    take: pyengine.Motion,
) -> None:
    from pyengine.engine.engine import Engine
    from pyengine.natnet import follow

    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    engine = Engine(graph, seed=3)
    engine.set_mode("avoid")
    v = Version(4, 1)
    fake = FakeServer(models_of(take), v)
    poses = Poses()
    try:
        with NatNetClient(command_port=fake.port) as client, follow(engine, client):
            client.subscribe(poses)
            fake.send(frame(take, 1, v))
            settle(client, 1)
            engine.step(2)
            for n in range(2, 12):
                fake.send(nan_frame(take, n, v) if n % 3 == 0 else frame(take, n, v))
                time.sleep(0.01)
                engine.step(2)
            settle(client, 11)
            engine.step(2)
            st = client.stats()
            snap = engine.snapshot
    finally:
        fake.close()
    got = [p.frame_number for _, p in poses.got]
    assert got == [n for n in range(1, 12) if n % 3]
    assert st.non_finite == 3
    assert snap.performer is not None
    assert snap.performer.pose is not None
    np.testing.assert_allclose(snap.performer.pose, take.global_positions()[11], atol=2e-6)
    assert all(np.isfinite(p.positions).all() for _, p in poses.got)
