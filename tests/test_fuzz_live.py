"""The live show under fire: mutated control requests in any framing, and well-formed but
forged NatNet messages from a foreign address, while the show runs in real time. Every
request is answered, nothing forged reaches the performer, and the engine keeps ticking with
the replayed performer (the soak in `benches/soak.py` measures the rate over minutes)."""

from __future__ import annotations

import itertools
import socket
import threading
import time

import numpy as np
import pytest
import zmq

import pyengine
from pyengine.natnet import NatNetClient, ReplayServer, Version
from pyengine.natnet.protocol import (
    FrameOfData,
    ServerInfo,
    SkeletonData,
    encode_frame,
    encode_model_definitions,
    encode_server_info,
    skeleton_frame_bones,
)
from pyengine.show.control import Resume, SetMode, SetTarget, Status, encode_request
from pyengine.show.server import Show
from tests.ports import free_tcp_pair
from tests.test_natnet_hardening import forged_models

SECONDS = 4.0


@pytest.fixture(scope="module")
def take() -> pyengine.Motion:
    m = pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").scaled(0.01)
    return m.slice(0, 300)


def mutate(rng: np.random.Generator, data: bytes) -> bytes:
    b = bytearray(data)
    kind = int(rng.integers(0, 4))
    if kind == 0 and b:
        for i in rng.integers(0, len(b), int(rng.integers(1, 6))):
            b[int(i)] = int(rng.integers(0, 256))
    elif kind == 1:
        b = b[: int(rng.integers(0, len(b) + 1))]
    elif kind == 2:
        b += rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    else:
        b = bytearray(rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes())
    return bytes(b)


def fuzz_control(address: str, stop: threading.Event, counts: dict[str, int]) -> None:
    rng = np.random.default_rng(5)
    valid = [
        encode_request(SetMode("avoid", {"min_distance": 1.0})),
        encode_request(SetMode("seek", {"horizon": 1e300})),
        encode_request(SetTarget((1.0, 2.0))),
        encode_request(Status()),
        encode_request(Resume()),  # not Pause: the ticks going on is what is tested
    ]
    ctx = zmq.Context()
    try:
        while not stop.is_set():
            req = ctx.socket(zmq.REQ)
            req.setsockopt(zmq.LINGER, 0)
            req.connect(address)
            base = valid[int(rng.integers(0, len(valid)))]
            frames = [mutate(rng, base) for _ in range(int(rng.integers(1, 4)))]
            req.send_multipart(frames)
            counts["sent"] += 1
            if req.poll(2000):
                req.recv()
                counts["answered"] += 1
            req.close(0)
        # A raw DEALER with no envelope at all: the REP socket drops it, and goes on.
        dealer = ctx.socket(zmq.DEALER)
        dealer.setsockopt(zmq.LINGER, 0)
        dealer.connect(address)
        dealer.send_multipart([b"garbage", b"more"])
        dealer.close(0)
    finally:
        ctx.term()


def fuzz_natnet(
    take: pyengine.Motion, target: tuple[str, int], stop: threading.Event, counts: dict[str, int]
) -> None:
    rng = np.random.default_rng(7)
    v = Version(4, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.2", 0))  # another host, as far as the client can tell
        while not stop.is_set():
            n = int(rng.integers(0, 1 << 30))
            pos = rng.normal(0, 3, (take.num_joints, 3)).astype(np.float32)
            rot = take.local_rotations()[int(rng.integers(0, take.num_frames))]
            kind = int(rng.integers(0, 4))
            if kind == 0:
                pkt = encode_frame(
                    FrameOfData(n, skeletons=(SkeletonData(1, skeleton_frame_bones(1, pos, rot)),)),
                    v,
                )
            elif kind == 1:
                info = ServerInfo("Evil", Version(9, 9), Version(3, 0), 1, 1511, False, "239.1.2.3")
                pkt = encode_server_info(info)
            elif kind == 2:
                pkt = encode_model_definitions(forged_models(take, int(rng.integers(0, 2**31))), v)
            else:
                pkt = mutate(rng, encode_frame(FrameOfData(n), v))
            s.sendto(pkt, target)
            counts["forged"] += 1
            time.sleep(0.001)


def test_the_show_keeps_its_ticks_and_its_performer_under_fuzzing(take: pyengine.Motion) -> None:
    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    engine = pyengine.Engine(graph, seed=9)
    engine.set_mode("avoid")
    port = free_tcp_pair()
    with ReplayServer(take, command_port=0, multicast=False, loop=True, unit="m") as server:
        client = NatNetClient(command_port=server.command_port).connect()
        client.wait_for_pose()
        assert client._cmd is not None
        target = client._cmd.getsockname()
        with Show(engine, client=client, publish=f"tcp://127.0.0.1:{port}") as show:
            assert show.control_address is not None
            stop = threading.Event()
            counts = {"sent": 0, "answered": 0, "forged": 0}
            ticks: list[int] = []
            workers = [
                threading.Thread(target=fuzz_control, args=(show.control_address, stop, counts)),
                threading.Thread(target=fuzz_natnet, args=(take, target, stop, counts)),
            ]
            runner = threading.Thread(target=show.run, args=(SECONDS,))
            runner.start()
            for w in workers:
                w.start()
            end = time.monotonic() + SECONDS - 1.0  # the fuzzers stop while the show runs
            while time.monotonic() < end:
                ticks.append(engine.tick)
                time.sleep(0.25)
            stop.set()
            for w in workers:
                w.join(10)
            runner.join()
            snap = engine.snapshot
            stats = client.stats()
    # Every request, whatever its framing or bytes, was answered; the show never stalled.
    assert counts["sent"] > 20
    assert counts["answered"] == counts["sent"]
    assert all(b > a for a, b in itertools.pairwise(ticks[1:])), ticks
    assert snap.tick > 0.5 * SECONDS / graph.frame_time
    # Nothing forged got in: every foreign packet was refused, the performer is the take's.
    assert stats.rejected >= counts["forged"] > 100
    assert client.version == server.version
    assert snap.performer is not None
    assert snap.performer.pose is not None
    assert not snap.performer.stale
    gaps = np.abs(take.global_positions() - snap.performer.pose[None]).max(axis=(1, 2))
    assert gaps.min() < 2e-5
