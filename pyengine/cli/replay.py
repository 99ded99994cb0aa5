"""``duet replay``: a show run again from its log, checked tick by tick, or asked "what if"."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyengine.cli.args import int_in, param, size
from pyengine.show.control import PLAYBACK_SPEEDS

if TYPE_CHECKING:
    import argparse


def _cmd_replay(args: argparse.Namespace) -> int:
    from pyengine.show.log import open_log
    from pyengine.show.replay import Replayer, settings_of, what_if

    log = open_log(args.log)
    settings = None
    if args.mode or args.param or args.seed is not None or args.graph:
        settings = what_if(
            settings_of(log),
            mode=args.mode,
            params=dict(args.param or []),
            seed=args.seed,
            graph=args.graph,
        )
    if args.frontend != "none" or args.web is not None:
        return _play(args, log, settings)
    started = time.perf_counter()
    replayer = Replayer(log, settings)
    report = replayer.run()
    took = time.perf_counter() - started
    seconds = report.ticks * log.header.frame_time
    out: dict[str, Any] = {
        "log": str(args.log),
        "ticks": report.ticks,
        "seconds": round(seconds, 3),
        "performer_frames": report.frames,
        "commands": report.commands,
        "replies_differ": report.replies_differ,
        "checked": not replayer.what_if,
        "identical": report.mismatch is None and not replayer.what_if,
        "mismatch": None if report.mismatch is None else str(report.mismatch),
        "cut": report.cut,
        "replay_seconds": round(took, 3),
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        speed = seconds / took if took > 0 else float("inf")
        print(
            f"{args.log}: {report.ticks} ticks ({seconds:.1f} s of show), "
            f"{report.frames} performer frames, {report.commands} commands; "
            f"replayed in {took:.2f} s ({speed:.0f}x)"
        )
        if report.cut:
            print(f"  the log was cut short: {report.cut}")
        if replayer.what_if:
            print("  what if: the same inputs with the change asked; nothing to check against")
        elif report.mismatch is not None:
            print(f"  MISMATCH at {report.mismatch}")
        else:
            print("  every tick bit-identical to the show's")
        if report.replies_differ:
            print(f"  {report.replies_differ} commands were answered otherwise than in the show")
    return 1 if report.mismatch is not None else 0


def _play(args: argparse.Namespace, log: Any, settings: Any) -> int:
    """The log played back to frontends, its timeline theirs to steer."""
    import contextlib

    from pyengine.cli.show import _serve, _web_server
    from pyengine.show.playback import Playback

    playback = Playback(log, settings, speed=args.speed, beside=args.beside)
    with contextlib.ExitStack() as stack:
        where = f"replay {args.log.name}"
        if args.web is not None:
            from frontends.web import ShowSource
            from pyengine.show.addresses import web_address
            from pyengine.show.settings import WebSettings

            host, port = web_address(args.web)
            page = stack.enter_context(
                _web_server(ShowSource(playback), WebSettings(host, port))  # type: ignore[arg-type]
            )
            where += "  page " + page.links()[0]
        return _serve(playback, args, where)  # type: ignore[arg-type]


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``duet replay``."""
    r = sub.add_parser(
        "replay",
        help="run a show again from its log (duet run --log), checked tick by tick",
        description="Re-run the engine from a show log's inputs on the same graph and check "
        "that every tick is the one the show made, bit for bit (exit 1 at the first "
        "mismatch, naming the tick, the dancer and the field). With --mode, --param, --seed "
        "or --graph: what the same performer, music and commands would have made instead.",
    )
    r.add_argument("log", type=Path, help="the show log")
    r.add_argument("--mode", help="what if every dancer had danced this mode")
    r.add_argument(
        "--param",
        type=param,
        action="append",
        metavar="NAME=VALUE",
        help="what if the mode had this parameter (repeatable)",
    )
    r.add_argument("--seed", type=int_in(0, 2**63 - 1), help="what if the seed had been this")
    r.add_argument("--graph", type=Path, help="what if the show had danced on this graph")
    r.add_argument("--json", action="store_true", help="the report as JSON")
    r.add_argument(
        "--frontend",
        choices=["monitor", "stage", "view3d", "none"],
        default="none",
        help="play it back to this frontend (its timeline: space pauses, the arrows seek 5 s, "
        "comma and full stop step a tick, [ and ] change speed); none: check it headless",
    )
    r.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help=f"playback speed, {PLAYBACK_SPEEDS[0]:g} to {PLAYBACK_SPEEDS[1]:g} (default 1)",
    )
    r.add_argument("--web", metavar="[HOST:]PORT", help="serve the tablet page of the playback")
    r.add_argument(
        "--beside",
        action="store_true",
        help="in a what-if played back, the show's own dancers too, beside the new ones",
    )
    r.add_argument("--seconds", type=float, help="stop the playback after this long")
    r.add_argument("--screenshot", type=Path, help="with --frontend stage|view3d: one picture")
    r.add_argument("--size", type=size, help="window or picture size, WxH")
    r.set_defaults(func=_cmd_replay)
    add_export(sub)


def _cmd_export(args: argparse.Namespace) -> int:
    from pyengine.show.export import export, parse_when
    from pyengine.show.log import open_log

    log = open_log(args.log)
    started = log.header.started
    start = None if args.start is None else parse_when(args.start, started)
    end = None if args.end is None else parse_when(args.end, started)
    out = args.out or args.log.with_name(args.log.stem + "-export")
    done = export(log, out, start, end)
    seconds = done.ticks * log.header.frame_time
    print(
        f"exported {done.ticks} ticks ({seconds:.1f} s), {done.performer_frames} performer "
        f"frames and {done.beats} beats to {out}:"
    )
    for path in done.paths:
        print(f"  {path}")
    if done.timecode:
        print(f"the performer take starts at Motive's timecode {done.timecode}")
    if done.mismatch is not None:
        print(
            f"duet: warning: the replay differs from the show at {done.mismatch}", file=sys.stderr
        )
    return 0


def add_export(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    e = sub.add_parser(
        "export",
        help="a show log's takes (BVH) and tables (beats, ticks as CSV)",
        description="Run a show log again and write, between --from and --to, each dancer "
        "and the performer as BVH takes (they load back and build into a graph), the beats "
        "of its clock and a row a tick and dancer, as CSV. Times: seconds or +[H:]MM:SS "
        "since the start, or HH:MM[:SS] on the show's clock (local time).",
    )
    e.add_argument("log", type=Path, help="the show log")
    e.add_argument(
        "--from", dest="start", metavar="WHEN", help="from this time (default: the start)"
    )
    e.add_argument("--to", dest="end", metavar="WHEN", help="to this time (default: the end)")
    e.add_argument("--out", type=Path, help="the folder to write (default: LOG-export beside it)")
    e.set_defaults(func=_cmd_export)
