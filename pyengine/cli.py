"""The ``duet`` command line.

Errors are one line on stderr and a non-zero exit code: 1 for a runtime failure, 2 for usage
(argparse), 130 for Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine._core import BvhError, GraphFileError
from pyengine.data import default_data_dir
from pyengine.database import Database, DatabaseError
from pyengine.graph import build_graph, graph_report, load_graph

if TYPE_CHECKING:
    from collections.abc import Sequence


def _cmd_database(args: argparse.Namespace) -> int:
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    where = ", ".join(str(s) for s in sources)
    print(f"motion database from {where}")
    print(
        f"{len(db)} clips, {db.total_frames} frames ({db.total_frames * db.frame_time:.1f} s) "
        f"at {db.frame_rate:.6g} fps, {len(db.joint_names)} joints, meters"
    )
    for line in db.report():
        print(f"  {line}")
    return 0


def _threshold(text: str) -> float | str:
    """A threshold on the command line: ``0.8`` (absolute) or ``0.5%`` (percentile)."""
    if text.strip().endswith("%"):
        return text.strip()
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither a distance nor a percentile like 0.5%"
        ) from None


def _weight(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected JOINT=WEIGHT") from None


def _cmd_build(args: argparse.Namespace) -> int:
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    graph = build_graph(
        db,
        window=args.window,
        threshold=args.threshold,
        weights=dict(args.weight) if args.weight else None,
        measure=True if args.measure else None,
        progress=not args.quiet,
    )
    graph.save(args.output)
    print(f"wrote {args.output}")
    for line in graph_report(graph):
        print(f"  {line}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    graph = load_graph(args.graph)
    print(f"{args.graph}")
    for line in graph_report(graph):
        print(f"  {line}")
    return 0


def _add_sources(p: argparse.ArgumentParser) -> None:
    p.add_argument("sources", nargs="*", type=Path, help="BVH files, folders or a manifest")
    p.add_argument("--unit", help="unit of every file (m, cm, mm, in); detected if omitted")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``duet``."""
    p = argparse.ArgumentParser(
        prog="duet", description="Duet: a virtual dance partner for live performance."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    d = sub.add_parser(
        "database",
        help="load a motion database and report its clips",
        description="Load BVH files, folders or a manifest.toml (default: the embedded data), "
        "convert them to meters and one frame rate, and report every clip.",
    )
    _add_sources(d)
    d.set_defaults(func=_cmd_database)
    b = sub.add_parser(
        "build",
        help="build a motion graph file from BVH files, folders or a manifest",
        description="Build the motion graph of a database (default: the embedded data) and "
        "save it. Shows a progress bar; Ctrl-C stops it and writes nothing.",
    )
    _add_sources(b)
    b.add_argument(
        "-o", "--output", type=Path, default=Path("motion.duetgraph"), help="graph file to write"
    )
    b.add_argument("--window", type=float, default=1 / 3, help="window and blend length, seconds")
    b.add_argument(
        "--threshold",
        type=_threshold,
        help="absolute distance (0.8) or percentile of all pair distances (0.5%%)",
    )
    b.add_argument(
        "--weight",
        type=_weight,
        action="append",
        metavar="JOINT=W",
        help="override one joint's distance weight (repeatable)",
    )
    b.add_argument(
        "--measure",
        action="store_true",
        help="measure-synchronous graph from each clip's tempo (bpm in the manifest)",
    )
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_build)
    i = sub.add_parser("info", help="report a graph file's statistics")
    i.add_argument("graph", type=Path, help="a graph file written by duet build")
    i.set_defaults(func=_cmd_info)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``duet``."""
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except (BvhError, DatabaseError, GraphFileError, ValueError, OSError) as e:
        print(f"duet: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("duet: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
