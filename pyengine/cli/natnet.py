"""``duet natnet serve`` and ``duet natnet record`` (and their old names ``natnet-serve`` and
``record``): NatNet out of a take, and a take out of NatNet."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine.cli.args import add_natnet_client
from pyengine.natnet.protocol import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
)
from pyengine.natnet.server import DEFAULT_VERSION
from pyengine.net import LOOPBACK

if TYPE_CHECKING:
    import argparse

    Commands = argparse._SubParsersAction[argparse.ArgumentParser]


def _cmd_natnet_serve(args: argparse.Namespace) -> int:
    from pyengine.natnet import ReplayServer, Version

    server = ReplayServer(
        args.take,
        rate=args.rate,
        loop=args.loop,
        version=Version.parse(args.natnet_version),
        multicast=not args.unicast,
        group=args.group,
        bind=args.bind,
        command_port=args.command_port,
        data_port=args.data_port,
        unit=args.unit,
        name=args.name,
    )
    with server:
        how = (
            f"multicast {server.group}:{server.data_port}"
            if server.multicast
            else "unicast to each client"
        )
        print(
            f"streaming {server.name}: {server.motion.num_joints} bones, "
            f"{server.motion.num_frames} frames at {server.rate:g} Hz (unit {server.unit}), "
            f"NatNet {server.version}, {how}; commands on {server.bind}:{server.command_port}"
            + ("; looping" if server.loop else ""),
            flush=True,
        )
        try:
            while not server.finished.wait(0.2):
                pass
        except KeyboardInterrupt:
            print(f"stopped after {server.frames_sent} frames", file=sys.stderr)
            return 0
        # Let the last frames reach slow clients before the sockets close.
        server.finished.wait(0.2)
    print(f"streamed {server.frames_sent} frames")
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from pyengine.natnet import NatNetClient
    from pyengine.natnet.record import record, repair_recording

    if args.repair:
        frames = repair_recording(args.output)
        print(f"{args.output}: {frames} frames")
        return 0
    multicast = None if args.multicast is None else args.multicast == "multicast"
    client = NatNetClient(
        args.server,
        command_port=args.command_port,
        data_port=args.data_port,
        multicast=multicast,
        group=args.group,
        interface=args.interface,
        skeleton=args.skeleton,
        timeout=args.timeout,
    )
    with client:
        print(
            f"connected to {client.info.application if client.info else '?'} at "
            f"{args.server}:{args.command_port} (NatNet {client.version}, "
            f"{'multicast' if client.multicast else 'unicast'}); recording to {args.output}"
            + ("" if args.seconds is None else f" for {args.seconds:g} s")
            + " (Ctrl-C stops)",
            flush=True,
        )
        rec = record(client, args.output, seconds=args.seconds, timeout=args.timeout)
        stats = client.stats()
    why = "stopped by Ctrl-C: " if rec.interrupted else ""
    refused = [
        f"{n} {what}"
        for n, what in (
            (rec.skipped + stats.non_finite, "with NaN skipped"),
            (rec.foreign, "of another skeleton skipped"),
            (stats.rejected, "packets from other senders refused"),
        )
        if n
    ]
    print(
        f"{why}{rec.frames} frames ({rec.frames * rec.frame_time:.2f} s, {rec.filled} filled "
        f"from {stats.drops} dropped) of skeleton {rec.skeleton.name} in {args.output}"
        + (f"; {', '.join(refused)}" if refused else "")
    )
    return 0


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``duet natnet serve|record`` (and the older ``natnet-serve`` and ``record``,
    the same commands)."""
    n = sub.add_parser(
        "natnet",
        help="NatNet (Motive): serve a take as a skeleton stream, or record a stream",
        description="NatNet, OptiTrack Motive's protocol: `serve` replays a BVH take as a "
        "Motive skeleton stream, `record` writes a stream to a BVH take.",
    )
    nsub = n.add_subparsers(dest="natnet_command", required=True, metavar="SUBCOMMAND")
    _serve_parser(nsub, "serve", SERVE_HELP)
    _record_parser(nsub, "record", RECORD_HELP)
    _serve_parser(sub, "natnet-serve", "the same as duet natnet serve")
    _record_parser(sub, "record", "the same as duet natnet record")


SERVE_HELP = "stream a BVH take as a NatNet (Motive) skeleton"
RECORD_HELP = "record the performer from a NatNet stream to a BVH take"


def _serve_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, what: str
) -> None:
    s = sub.add_parser(
        name,
        help=what,
        description="Replay a BVH take as a NatNet server, paced by an absolute clock: one "
        "skeleton named after the file, one bone per joint (id = index + 1), local "
        "coordinates, meters. Serves several clients; Ctrl-C stops it.",
    )
    s.add_argument("take", type=Path, help="the BVH take to stream")
    s.add_argument("--rate", type=float, help="frames per second (resamples; default: the take's)")
    s.add_argument("--loop", action="store_true", help="start again at the end")
    s.add_argument(
        "--natnet-version",
        default=str(DEFAULT_VERSION),
        help=f"bitstream version 3.0, 3.1, 4.0, 4.1 or 4.2 (default {DEFAULT_VERSION})",
    )
    s.add_argument(
        "--unicast", action="store_true", help="send frames to each client (default: multicast)"
    )
    s.add_argument("--group", default=DEFAULT_MULTICAST_GROUP, help="multicast group")
    s.add_argument("--bind", default=LOOPBACK, help=f"address to serve on (default {LOOPBACK})")
    s.add_argument(
        "--command-port",
        type=int,
        default=DEFAULT_COMMAND_PORT,
        help=f"command port ({DEFAULT_COMMAND_PORT})",
    )
    s.add_argument(
        "--data-port",
        type=int,
        default=DEFAULT_DATA_PORT,
        help=f"multicast data port ({DEFAULT_DATA_PORT})",
    )
    s.add_argument("--unit", help="the take's unit (m, cm, mm, in); detected if omitted")
    s.add_argument("--name", help="skeleton name (default: the file name)")
    s.set_defaults(func=_cmd_natnet_serve)


def _record_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, what: str
) -> None:
    r = sub.add_parser(
        name,
        help=what,
        description="Connect to Motive (or duet natnet serve) and write the skeleton stream "
        "to a BVH take, flushed frame by frame: Ctrl-C or a crash keeps what was recorded.",
    )
    r.add_argument("output", type=Path, help="BVH file to write")
    r.add_argument("--server", default=LOOPBACK, help=f"NatNet server address ({LOOPBACK})")
    add_natnet_client(r, defaults=True)
    r.add_argument("--group", default=None, help="multicast group (default: as announced)")
    r.add_argument("--skeleton", help="skeleton to record (default: the first)")
    r.add_argument("--seconds", type=float, help="stop after this long (default: Ctrl-C)")
    r.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the server")
    r.add_argument(
        "--repair",
        action="store_true",
        help="instead of recording, fix the frame count of a recording cut by a hard kill",
    )
    r.set_defaults(func=_cmd_record)
