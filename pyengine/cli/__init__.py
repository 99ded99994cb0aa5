"""The ``duet`` command line: `library` (database, build, info), `natnet` (natnet serve,
natnet record), `show` (run, demo, monitor, stage, view3d, keys), `gesture` and `modes` each
register their commands; value parsers and shared options are in `args`.

Warnings (a plugin late or failing, a subscriber dropped) are one line each, printed once per
kind and counted when they repeat, so a live monitor is not buried under them (it shows the
latest itself). Errors are one line on stderr and a non-zero exit code: 1 for a runtime
failure (whatever raised it, a panic in the core included), 2 for usage (argparse), 130 for
Ctrl-C. Set ``DUET_TRACEBACK=1`` to see the traceback of an unexpected one.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
import traceback
import warnings
from typing import TYPE_CHECKING, NoReturn, TextIO

from pyengine._core import BvhError, GraphFileError
from pyengine.cli import doctor, gesture, library, modes, natnet, replay, show
from pyengine.library.database import DatabaseError

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors in one line, a near option suggested for a misspelt one."""

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            # Said by the command's own parser, so its options are the ones suggested.
            parser: argparse.ArgumentParser = self
            for a in self._actions:
                if isinstance(a, argparse._SubParsersAction):
                    parser = a.choices.get(str(getattr(ns, "command", "")), self)
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns

    def error(self, message: str) -> NoReturn:
        import difflib
        import re

        hint = ""
        m = re.search(r"unrecognized arguments: (\S+)", message)
        if m is not None and m.group(1).startswith("-"):
            options = [o for a in self._actions for o in a.option_strings]
            near = difflib.get_close_matches(m.group(1).split("=")[0], options, n=1)
            if near:
                hint = f"; did you mean {near[0]}?"
        self.exit(2, f"{self.prog}: error: {message}{hint} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``duet``."""
    from pyengine._core import __version__

    p = _Parser(prog="duet", description="Duet: a virtual dance partner for live performance.")
    p.add_argument("--version", action="version", version=f"duet {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for part in (library, natnet, show, replay, gesture, modes, doctor):
        part.add_commands(sub)
    return p


OPTIONAL_EXTRAS = ("monitor", "stage", "view3d", "cluster", "web")
"""The optional installs a missing module may come from (pyproject.toml lists what each
holds; the installed metadata is read, so the two cannot disagree)."""


def extra_requirements() -> list[tuple[str, str]]:
    """``(extra, distribution)`` for every optional install, from the installed metadata
    (pyproject.toml's lists)."""
    import importlib.metadata
    import re

    try:
        requires = importlib.metadata.requires("duet") or []
    except importlib.metadata.PackageNotFoundError:
        requires = []
    out = []
    for req in requires:
        m = re.match(r"\s*([A-Za-z0-9_.-]+).*extra\s*==\s*['\"]([^'\"]+)['\"]", req)
        if m is not None:
            out.append((m.group(2), m.group(1)))
    return out


def missing_module_hint(module: str, wanted: str | None = None) -> str:
    """What to install for ``module``: the extra of this package that requires it (``wanted``
    first, e.g. the frontend asked for), else the module itself."""
    top = module.split(".")[0].lower()
    extras = []
    for extra, dist in extra_requirements():
        dist = dist.lower().replace("_", "-")
        if extra in OPTIONAL_EXTRAS and (dist == top or dist.startswith(top + "-")):
            extras.append(extra)
    if not extras:
        return f"pip install {top}"
    extra = wanted if wanted in extras else extras[0]
    return f"pip install 'duet[{extra}]'"


@contextlib.contextmanager
def one_line_warnings(stream: TextIO | None = None) -> Iterator[dict[str, int]]:
    """Print each warning as ``duet: warning: ...``, the first of each kind only (a kind is
    the text with its numbers taken out: "late by 41 ms" and "late by 52 ms" are one), and
    at the end how many of each kind were not printed. Yields the counts by kind."""
    seen: dict[str, int] = {}
    first: dict[str, str] = {}
    previous = warnings.showwarning

    def out() -> TextIO:
        return stream or sys.stderr  # read when printing: a live monitor redirects it

    def show(message: Warning | str, *_: object, **__: object) -> None:
        text = str(message)
        kind = re.sub(r"\d+(\.\d+)?(e[-+]?\d+)?", "#", text)
        seen[kind] = seen.get(kind, 0) + 1
        if seen[kind] == 1:
            first[kind] = text
            print(f"duet: warning: {text}", file=out(), flush=True)

    # Only how a warning is shown changes: which are shown (and which are errors, in tests)
    # stays the interpreter's filters.
    warnings.showwarning = show
    try:
        yield seen
    finally:
        warnings.showwarning = previous
        for kind, n in seen.items():
            if n > 1:
                print(f"duet: warning: {n - 1} more like {first[kind]!r}", file=out())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``duet``."""
    args = build_parser().parse_args(argv)
    try:
        with one_line_warnings():
            code: int = args.func(args)
    except BrokenPipeError:
        # The reader went away (`duet modes | head`): stop quietly, as Unix tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except DatabaseError as e:
        print(f"duet: error: {e.command_line}", file=sys.stderr)
        return 1
    except (BvhError, GraphFileError, ValueError, OSError) as e:
        print(f"duet: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("duet: interrupted", file=sys.stderr)
        return 130
    except SystemExit:
        raise  # argparse's usage errors, and an explicit exit
    except ModuleNotFoundError as e:
        # An optional part that is not installed (a frontend's pygame or moderngl).
        name = e.name or str(e)
        wanted = getattr(args, "frontend", None) or args.command
        hint = missing_module_hint(name, wanted)
        print(
            f"duet: error: {args.command} needs {name}, which is not installed: {hint}",
            file=sys.stderr,
        )
        return 1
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
