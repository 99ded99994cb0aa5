"""``duet gesture record|list|test``: the performer's key movements."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine.cli.args import add_natnet_client

if TYPE_CHECKING:
    import argparse

    from pyengine.engine.gestures import GestureRecording


def _from_natnet(args: argparse.Namespace) -> GestureRecording:
    """Count down, record the stream for ``--seconds``, keep what lies between the first and
    the last movement."""
    from pyengine._core import carrier_joint, load_bvh
    from pyengine.engine.gestures import GestureError, GestureRecording, rest_positions, trim_still
    from pyengine.natnet import NatNetClient
    from pyengine.natnet.record import record

    multicast = None if args.multicast is None else args.multicast == "multicast"
    client = NatNetClient(
        args.natnet,
        command_port=args.command_port,
        data_port=args.data_port,
        multicast=multicast,
        interface=args.interface,
        skeleton=args.skeleton,
        timeout=args.timeout,
    )
    with tempfile.TemporaryDirectory() as tmp, client:
        client.wait_for_pose(args.timeout)
        for k in range(round(args.countdown), 0, -1):
            print(f"{k}...", flush=True)
            time.sleep(1.0)
        print(f"go: {args.seconds:g} s", flush=True)
        take = Path(tmp) / "gesture.bvh"
        record(client, take, seconds=args.seconds, timeout=args.timeout)
        m = load_bvh(take)
    positions = m.global_positions()
    rest = rest_positions(m)
    a, b = trim_still(positions, rest, m.frame_time)
    if b - a < 2:
        raise GestureError(f"gesture {args.name!r}: the performer did not move while recording")

    rec = GestureRecording(
        args.name,
        tuple(m.joint_names),
        rest,
        positions[a:b].copy(),
        m.frame_time,
        f"natnet {args.natnet} {a * m.frame_time:.2f}-{b * m.frame_time:.2f} s of the recording",
        args.threshold,
        carrier_joint([m]),
    )
    rec.template()
    return rec


def _cmd_record(args: argparse.Namespace) -> int:
    from pyengine._core import load_bvh
    from pyengine.engine.gestures import GestureError, free_path, record_from_motion

    if (args.bvh is None) == (args.natnet is None):
        raise GestureError("record from one source: --bvh FILE --start S --end E, or --natnet HOST")
    if args.bvh is not None:
        if args.start is None or args.end is None:
            raise GestureError("--bvh needs --start and --end (seconds of the take)")
        m = load_bvh(args.bvh)
        rec = record_from_motion(m, args.name, args.start, args.end, str(args.bvh))
        if args.threshold is not None:
            from dataclasses import replace

            rec = replace(rec, threshold=args.threshold)
    else:
        rec = _from_natnet(args)
    t = rec.template()  # a threshold the core refuses is refused before anything is written
    args.out.mkdir(parents=True, exist_ok=True)
    path = rec.save(free_path(args.out, args.name))
    print(
        f"{path}: gesture {rec.name!r}, {t.duration:.2f} s of {len(rec.joint_names)} joints, "
        f"threshold {t.threshold:.3f} ({rec.source})"
    )
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from pyengine.engine.gestures import load_recordings, recordings_info

    for row in recordings_info(load_recordings(args.recordings)):
        print(
            f"{row['name']:<16} {row['seconds']:5.2f} s  threshold {row['threshold']:.3f}  "
            f"{row['joints']} joints  {row['source']}"
        )
    return 0


def _cmd_test(args: argparse.Namespace) -> int:
    """Run the spotter over a take: what it would recognise, and how near each gesture came."""
    from pyengine._core import GestureSpotter, carrier_joint, load_bvh
    from pyengine.engine.gestures import load_recordings, rest_positions

    recs = load_recordings(args.recordings)
    m = load_bvh(args.take)
    templates = [r.template() for r in recs]
    spotter = GestureSpotter(
        m.joint_names, rest_positions(m), templates, args.refractory, carrier_joint([m])
    )
    found = 0
    nearest = [float("inf")] * len(templates)
    for f, pose in enumerate(m.global_positions()):
        d = spotter.observe(f * m.frame_time, pose)
        nearest = [min(a, b) for a, b in zip(nearest, spotter.scores, strict=True)]
        if d is not None:
            found += 1
            print(
                f"{d['time']:8.2f} s  {d['name']:<16} confidence {d['confidence']:.2f}  "
                f"({d['start']:.2f}-{d['end']:.2f} s)"
            )
    print(f"{found} gestures in {m.duration:.1f} s of {args.take}")
    for t, near in zip(templates, nearest, strict=True):
        print(f"  {t.name:<16} nearest score {near:.3f} (threshold {t.threshold:.3f})")
    return 0


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``duet gesture``."""
    from pyengine._core import GESTURE_REFRACTORY

    g = sub.add_parser(
        "gesture",
        help="record and check the performer's gestures",
        description="Gestures are short key movements the engine recognises in the performer's "
        "stream (`duet run --gestures DIR --gesture NAME=ACTION`).",
    )
    gsub = g.add_subparsers(dest="gesture_command", required=True, metavar="ACTION")
    r = gsub.add_parser(
        "record",
        help="record a gesture from a BVH take's seconds or from the NatNet stream",
        description="Record one gesture as NAME.npz in --out (NAME-2.npz and on for more "
        "recordings of it: several, made from different stances, recognise it better).",
    )
    r.add_argument("name", help="the gesture's name (what actions are mapped to)")
    r.add_argument("--out", type=Path, default=Path("gestures"), help="folder (./gestures)")
    r.add_argument("--bvh", type=Path, help="a take holding the gesture")
    r.add_argument("--start", type=float, help="its first second in the take")
    r.add_argument("--end", type=float, help="its last second in the take")
    r.add_argument("--natnet", metavar="HOST", help="record from this NatNet (Motive) server")
    add_natnet_client(r, defaults=True)
    r.add_argument("--skeleton", help="skeleton to record (default: the first)")
    r.add_argument("--seconds", type=float, default=3.0, help="seconds recorded (default 3)")
    r.add_argument("--countdown", type=float, default=3.0, help="seconds counted down first")
    r.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the server")
    r.add_argument(
        "--threshold", type=float, help="the score under which it matches (default: the core's)"
    )
    r.set_defaults(func=_cmd_record)
    ls = gsub.add_parser("list", help="the recordings of a folder")
    ls.add_argument("recordings", type=Path, nargs="?", default=Path("gestures"))
    ls.set_defaults(func=_cmd_list)
    t = gsub.add_parser(
        "test", help="what the recordings recognise in a take (for checking thresholds)"
    )
    t.add_argument("recordings", type=Path, help="a folder of recordings or one")
    t.add_argument("take", type=Path, help="a BVH take to read")
    t.add_argument(
        "--refractory", type=float, default=GESTURE_REFRACTORY, help="seconds between gestures"
    )
    t.set_defaults(func=_cmd_test)
