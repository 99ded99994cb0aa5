"""Parsers of option values and the options several commands share."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT

if TYPE_CHECKING:
    from collections.abc import Callable


def threshold(text: str) -> float | str:
    """A threshold on the command line, in the library's one grammar (`parse_threshold`):
    ``0.8`` (absolute), ``0.5%`` (percentile) or ``coverage[:90%]``."""
    from pyengine.library.graph import parse_threshold

    try:
        rule = parse_threshold(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return rule.value if rule.kind == "absolute" else text.strip()


def positive_int(text: str) -> int:
    """A whole number above zero."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a whole number above 0, got {text!r}")
    return v


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """A parser of whole numbers from ``lo`` to ``hi``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside {lo} to {hi}")
        return v

    return parse


def positive(text: str) -> float:
    """A finite number above zero."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def weight(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected JOINT=WEIGHT") from None


def value(text: str) -> object:
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def param(text: str) -> tuple[str, object]:
    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value(raw)


def pair(text: str) -> tuple[float, float]:
    try:
        x, z = (float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Z in meters, got {text!r}") from None
    return (x, z)


def size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT pixels, got {text!r}") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"a window of {w}x{h} is too small")
    return (w, h)


def add_sources(p: argparse.ArgumentParser) -> None:
    """BVH files, folders or a manifest, and their unit."""
    p.add_argument("sources", nargs="*", type=Path, help="BVH files, folders or a manifest")
    p.add_argument("--unit", help="unit of every file (m, cm, mm, in); detected if omitted")


def add_natnet_client(p: argparse.ArgumentParser, defaults: bool) -> None:
    """Where a NatNet server is and how to receive from it (``defaults``: with the protocol's
    ports filled in; otherwise None, so a setup file can say)."""
    p.add_argument(
        "--command-port",
        type=int,
        default=DEFAULT_COMMAND_PORT if defaults else None,
        help=f"NatNet command port ({DEFAULT_COMMAND_PORT})",
    )
    p.add_argument("--data-port", type=int, help="NatNet data port (default: as announced)")
    p.add_argument(
        "--multicast",
        dest="multicast",
        action="store_const",
        const="multicast",
        default=None,
        help="receive by multicast (default: as the server announces)",
    )
    p.add_argument(
        "--unicast", dest="multicast", action="store_const", const="unicast", help="by unicast"
    )
    p.add_argument(
        "--interface",
        metavar="ADDRESS",
        help="this machine's address on the capture network, to receive NatNet on (and send "
        "PosiStageNet from); default: loopback for a loopback server, else the system's choice",
    )
