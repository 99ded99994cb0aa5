"""``duet modes``: every mode the engine can dance, with its parameters (units, defaults and
ranges from the core's table), as text or ``--json``."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse


def modes_table() -> list[dict[str, Any]]:
    """Every mode as plain data: built-ins with their parameters from the core's table, then
    plugins (whose parameters are their own)."""
    from pyengine.engine.modes import BUILTIN, available_modes
    from pyengine.show.codec import to_plain

    out: list[dict[str, Any]] = []
    for name, doc in available_modes().items():
        spec = BUILTIN.get(name)
        if spec is not None:
            out.append({**to_plain(spec), "builtin": True})
        else:
            out.append({"name": name, "doc": doc, "params": [], "builtin": False})
    return out


def _number(v: float, integer: bool) -> str:
    return str(int(v)) if integer else f"{v:g}"


def _cmd_modes(args: argparse.Namespace) -> int:
    table = modes_table()
    if args.json:
        json.dump({"modes": table}, sys.stdout, indent=2)
        print()
        return 0
    for m in table:
        kind = "" if m["builtin"] else " (plugin)"
        print(f"{m['name']}{kind}: {m['doc']}")
        for p in m["params"]:
            unit = "" if p["unit"] == "count" else f" {p['unit']}"
            span = f"{_number(p['min'], p['integer'])} to {_number(p['max'], p['integer'])}"
            print(
                f"  {p['name']} = {_number(p['default'], p['integer'])}{unit} ({span}): {p['doc']}"
            )
    return 0


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``duet modes``."""
    m = sub.add_parser(
        "modes",
        help="list the modes and their parameters",
        description="Every mode the engine can dance (built in, then installed or registered "
        "plugins), with each built-in parameter's unit, default and range from the core's "
        "table: what --mode and --param NAME=VALUE take.",
    )
    m.add_argument("--json", action="store_true", help="print them as JSON")
    m.set_defaults(func=_cmd_modes)
