"""The ``duet`` command line: `library` (database, build, info), `natnet` (natnet-serve,
record) and `show` (run, demo, monitor, stage, view3d) each register their commands; value
parsers and shared options are in `args`.

Errors are one line on stderr and a non-zero exit code: 1 for a runtime failure (whatever
raised it, a panic in the core included), 2 for usage (argparse), 130 for Ctrl-C. Set
``DUET_TRACEBACK=1`` to see the traceback of an unexpected one.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import TYPE_CHECKING

from pyengine._core import BvhError, GraphFileError
from pyengine.cli import library, natnet, show
from pyengine.database import DatabaseError

if TYPE_CHECKING:
    from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``duet``."""
    p = argparse.ArgumentParser(
        prog="duet", description="Duet: a virtual dance partner for live performance."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for part in (library, natnet, show):
        part.add_commands(sub)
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
    except SystemExit:
        raise  # argparse's usage errors, and an explicit exit
    except BaseException as e:
        if os.environ.get("DUET_TRACEBACK"):
            traceback.print_exc()
        what = type(e).__name__
        print(
            f"duet: error: {what}: {e} (an internal error; DUET_TRACEBACK=1 shows where)",
            file=sys.stderr,
        )
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
