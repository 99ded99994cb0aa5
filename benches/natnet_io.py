"""Benchmark: NatNet decoding and loopback latency.

Run by hand (not a test): ``python benches/natnet_io.py [--seconds 30]``. Measures:

- decode time per frame of a 21-bone skeleton with markers (a 41-marker set and 41 labeled
  markers, as Motive streams a Baseline skeleton), NatNet 3.0 and 4.1: ours against the
  independent `natnet` 0.3.0 decoding the same packets (ratio printed), and our whole client
  path (decode, pose in local and global coordinates, FK);
- loopback latency from send to updated performer pose: `duet natnet-serve` in another process
  streaming at 360 Hz (unicast) for ``--seconds``, our client here; percentiles and drops.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time
import timeit

import numpy as np

import pyengine
from pyengine.natnet import NatNetClient, PerformerPose, Version
from pyengine.natnet.protocol import (
    MARKER,
    FrameOfData,
    RigidBodyDescription,
    SkeletonData,
    SkeletonDescription,
    decode_frame,
    encode_frame,
    skeleton_frame_bones,
    split_header,
)
from pyengine.natnet.skeleton import PerformerSkeleton, PoseSolver, VelocityEstimator, make_pose

BONES = [
    "Hip", "Ab", "Chest", "Neck", "Head", "LShoulder", "LUArm", "LFArm", "LHand", "RShoulder",
    "RUArm", "RFArm", "RHand", "LThigh", "LShin", "LFoot", "LToe", "RThigh", "RShin", "RFoot",
    "RToe",
]  # fmt: skip
PARENTS = [0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 1, 14, 15, 16, 1, 18, 19, 20]


def offset(rng: np.random.Generator) -> tuple[float, float, float]:
    x, y, z = rng.normal(0, 0.2, 3)
    return (float(x), float(y), float(z))


def skeleton_packet(version: Version) -> tuple[bytes, SkeletonDescription]:
    rng = np.random.default_rng(0)
    desc = SkeletonDescription(
        "Performer",
        1,
        tuple(
            RigidBodyDescription(f"Performer_{n}", i + 1, PARENTS[i], offset(rng))
            for i, n in enumerate(BONES)
        ),
    )
    q = rng.normal(size=(21, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pos = np.array([b.offset for b in desc.bones])
    markers = np.zeros(41, MARKER)
    markers["id"] = (1 << 16) | np.arange(1, 42)
    markers["pos"] = rng.normal(size=(41, 3))
    markers["size"] = 0.014
    frame = FrameOfData(
        frame_number=123456,
        marker_sets=(("Performer", rng.normal(size=(41, 3)).astype(np.float32)),),
        skeletons=(SkeletonData(1, skeleton_frame_bones(1, pos, q)),),
        labeled_markers=markers,
        timestamp=1234.5,
        stamp_camera_mid_exposure=10**12,
        stamp_data_received=10**12 + 3000,
        stamp_transmit=10**12 + 5000,
    )
    return encode_frame(frame, version), desc


def best_of(fn: object, number: int, repeat: int = 7) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number  # type: ignore[arg-type]


def bench_decode() -> None:
    from natnet.data_frame import DataFrame
    from natnet.packet_buffer import PacketBuffer
    from natnet.version import Version as TheirVersion

    for v in (Version(3, 0), Version(4, 1)):
        pkt, desc = skeleton_packet(v)
        _, payload = split_header(pkt)
        their_v = TheirVersion(*v)

        def theirs(pkt: bytes = pkt, tv: object = their_v) -> None:
            buf = PacketBuffer(pkt)
            buf.read_uint16()
            buf.read_uint16()
            DataFrame.read_from_buffer(buf, tv)

        solver = PoseSolver(PerformerSkeleton.from_description(desc))
        vel = VelocityEstimator()

        def client_path(
            payload: memoryview = payload,
            v: Version = v,
            solver: PoseSolver = solver,
            vel: VelocityEstimator = vel,
        ) -> PerformerPose:
            f = decode_frame(payload, v)
            return make_pose(solver, f.skeletons[0].bones, f.frame_number, f.timestamp, 0.0, vel)

        # Interleaved rounds, best of each: the machine is shared and noisy.
        ours_t, theirs_t, path_t = [], [], []
        for _ in range(3):
            ours_t.append(best_of(lambda p=payload, vv=v: decode_frame(p, vv), 2000))
            theirs_t.append(best_of(theirs, 300))
            path_t.append(best_of(client_path, 1000))
        o, t, c = min(ours_t), min(theirs_t), min(path_t)
        print(
            f"NatNet {v.major}.{v.minor}, {len(pkt)} B: decode {o * 1e6:6.1f} us (target < 30), "
            f"natnet 0.3.0 {t * 1e6:7.1f} us, ratio {t / o:5.1f}x; "
            f"decode + pose + FK {c * 1e6:6.1f} us"
        )


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


def bench_latency(seconds: float, rate: float) -> None:
    take = pyengine.default_data_dir() / "salsa.bvh"
    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pyengine",
            "natnet-serve",
            str(take),
            "--rate",
            str(rate),
            "--loop",
            "--unicast",
            "--command-port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
    )
    samples: list[float] = []
    try:
        with NatNetClient(command_port=port, timeout=10.0) as client:
            client.wait_for_pose()
            time.sleep(1.5)  # a few echoes settle the clock offset

            def on_pose(p: PerformerPose) -> None:
                if p.transit is not None:
                    samples.append(p.transit + (time.monotonic() - p.received))

            first = client.stats()
            with client.subscribe(on_pose):
                time.sleep(seconds)
            last = client.stats()
    finally:
        server.terminate()
        server.wait()
    ms = np.array(samples) * 1000.0
    frames = last.frames - first.frames
    print(
        f"loopback {rate:g} Hz for {seconds:g} s: {frames} frames ({frames / seconds:.1f}/s), "
        f"drops {last.drops - first.drops}, decode errors {last.decode_errors}; send -> pose "
        f"latency median {statistics.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms "
        f"(target < 2), max {ms.max():.3f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=360.0)
    args = ap.parse_args()
    bench_decode()
    bench_latency(args.seconds, args.rate)


if __name__ == "__main__":
    main()
