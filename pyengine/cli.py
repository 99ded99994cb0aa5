"""The ``duet`` command line.

Errors are one line on stderr and a non-zero exit code: 1 for a runtime failure, 2 for usage
(argparse), 130 for Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine._core import BvhError
from pyengine.data import default_data_dir
from pyengine.database import Database, DatabaseError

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
    d.add_argument("sources", nargs="*", type=Path, help="BVH files, folders or a manifest")
    d.add_argument("--unit", help="unit of every file (m, cm, mm, in); detected if omitted")
    d.set_defaults(func=_cmd_database)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``duet``."""
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except (BvhError, DatabaseError, FileNotFoundError, OSError) as e:
        print(f"duet: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("duet: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
