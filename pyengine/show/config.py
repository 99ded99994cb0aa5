"""The stage setup file (TOML): stage size, NatNet source, engine and mode parameters,
publishing. Command-line options override what it says.

```toml
[stage]
width = 8.0                  # meters, centred at the origin
depth = 6.0

[natnet]
server = "192.168.0.10"      # Motive
command_port = 1510
data_port = 1511             # default: as the server announces
multicast = true             # default: as the server announces
interface = "192.168.0.20"   # the local address to receive on
skeleton = "Performer"       # default: the first

[engine]
graph = "salsa.duetgraph"    # default: the embedded data
mode = "avoid"
seed = 0
start = [2.0, 0.0, 0.0]      # x, z, heading
target = [1.0, -1.5]
plugin_budget_ms = 5          # a plugin mode's time per decision
foot_lock = "blends"          # where planted feet are held: blends, everywhere, off
clock = "fixed:126/4"         # the beat clock: fixed:BPM[/BEATS], tap[:BEATS], performer,
                              # audio[:FILE.wav], live[:DEVICE], link[:BEATS]
warp_band = 0.12              # the phase lock's playback-rate band (measure graphs)

[modes.avoid]
min_distance = 1.2

[[dancers]]                  # an ensemble: one table per dancer, in the order they decide
name = "ada"                 # default: dancer1, dancer2, ... (dancer alone)
colour = "#60a5fa"           # how the frontends draw it
mode = "seek"                # default: [engine] mode; its [modes.NAME] parameters, then:
params = { radius = 0.5 }
start = [-2.0, 0.0, 1.57]    # default: evenly round the stage
target = [2.0, 1.0]
seed = 7                     # default: [engine] seed plus its place in the ensemble
graph = "follow.duetgraph"   # default: [engine] graph (one rate and skeleton for all)

[gestures]
recordings = "gestures"      # a folder of recordings (duet gesture record), or one file
refractory = 1.5             # seconds after a gesture in which no other fires

[gestures.actions]           # what each gesture does (pyengine.engine.gestures: the action texts)
arms_up = "mode:echo"
right_up = "target:pointed"
clap = "pause"

[outputs]
osc = ["192.168.0.30:9000"]  # the virtual dancer as OSC (the numbers-only /duet scheme)
vmc = ["192.168.0.31"]       # as VMC, to an avatar receiver (port 39539 unless given)
natnet = "192.168.0.20"      # as a Motive skeleton, served on this address (port 1510)
natnet_unicast = false       # multicast unless true
natnet_group = "239.255.42.100"  # its multicast group and data port: Duet's own by
natnet_data_port = 1512          # default, never Motive's (239.255.42.99:1511)
psn = "236.10.10.10"         # the dancers' positions as PosiStageNet (port 56565)
psn_interface = "10.0.0.20"   # the card it is sent from (default: --interface, [natnet] interface)

[outputs.vmc_bones]          # joint = humanoid bone, where the names do not tell ("" leaves out)
Pelvis = "Hips"

[web]                        # the choreographer's tablet page (duet[web])
address = "0.0.0.0:8765"     # [HOST:]PORT; beyond loopback the page needs the show's token
rate = 30                    # frames a second a page gets unless it asks (?rate=60)
token = "..."                # default: one kept in the cache folder (web.token)

[log]
file = "rehearsal.duetlog"   # the show log: every input, for duet replay (never overwritten)
motive_record = true         # Motive records its own take under the log's name meanwhile

[publish]
address = "tcp://127.0.0.1:5570"
control = "tcp://127.0.0.1:5571"   # default: the next port
keys = "keys"                      # from `duet keys keys`: required beyond loopback
```
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pyengine.tomlfile import TomlFileError, read_toml

_DANCER: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "colour": str,
    "mode": str,
    "params": dict,
    "start": list,
    "target": list,
    "seed": int,
    "graph": str,
}
"""The keys of a ``[[dancers]]`` table."""

_SCHEMA: dict[str, dict[str, type | tuple[type, ...]]] = {
    "stage": {"width": (int, float), "depth": (int, float)},
    "natnet": {
        "server": str,
        "command_port": int,
        "data_port": int,
        "multicast": bool,
        "interface": str,
        "skeleton": str,
    },
    "engine": {
        "graph": str,
        "mode": str,
        "seed": int,
        "start": list,
        "target": list,
        "plugin_budget_ms": (int, float),
        "foot_lock": str,
        "clock": str,
        "warp_band": (int, float),
        "dancers": int,
    },
    "publish": {"address": str, "control": str, "keys": str},
    "web": {"address": (str, int), "rate": int, "token": str},
    "log": {"file": str, "motive_record": bool},
    "gestures": {"recordings": str, "refractory": (int, float), "actions": dict},
    "outputs": {
        "osc": list,
        "vmc": list,
        "vmc_bones": dict,
        "natnet": str,
        "natnet_unicast": bool,
        "natnet_group": str,
        "natnet_data_port": int,
        "psn": str,
        "psn_interface": str,
    },
}


_RANGES: dict[str, tuple[int, int]] = {
    "command_port": (1, 65535),
    "data_port": (1, 65535),
    "natnet_data_port": (1, 65535),
    "seed": (0, 2**63 - 1),
}
"""Whole-number keys (in any table) and the values they may take."""


class ConfigError(ValueError):
    """A setup file that cannot be used: names the file and the key."""


@dataclass
class Config:
    stage: dict[str, Any] = field(default_factory=dict)
    natnet: dict[str, Any] = field(default_factory=dict)
    engine: dict[str, Any] = field(default_factory=dict)
    modes: dict[str, dict[str, Any]] = field(default_factory=dict)
    publish: dict[str, Any] = field(default_factory=dict)
    web: dict[str, Any] = field(default_factory=dict)
    log: dict[str, Any] = field(default_factory=dict)
    gestures: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    dancers: list[dict[str, Any]] = field(default_factory=list)
    source: Path | None = None

    @classmethod
    def load(cls, path: str | Path) -> Config:
        p = Path(path)
        try:
            data = read_toml(p)
        except TomlFileError as e:
            raise ConfigError(str(e)) from e
        cfg = cls(source=p)
        for section, body in data.items():
            if section == "dancers":
                cfg.dancers = _dancers(p, body)
                continue
            if section == "modes":
                if not isinstance(body, dict) or not all(
                    isinstance(v, dict) for v in body.values()
                ):
                    raise ConfigError(f"{p}: [modes.NAME] sections hold one mode's parameters")
                cfg.modes = {k: dict(v) for k, v in body.items()}
                continue
            schema = _SCHEMA.get(section)
            if schema is None or not isinstance(body, dict):
                known = ", ".join([*_SCHEMA, "modes", "dancers"])
                raise ConfigError(f"{p}: unknown section [{section}] (known: {known})")
            _check(p, f"[{section}]", body, schema)
            getattr(cfg, section).update(body)
        for key in ("osc", "vmc"):
            if not all(isinstance(x, str) for x in cfg.outputs.get(key, [])):
                raise ConfigError(f'{p}: [outputs] {key} is a list of "HOST:PORT" texts')
        if not all(isinstance(v, str) for v in cfg.outputs.get("vmc_bones", {}).values()):
            raise ConfigError(f"{p}: [outputs.vmc_bones] maps joint names to bone names")
        for key, n in (("start", 3), ("target", 2)):
            _numbers(p, "[engine]", key, cfg.engine.get(key), n)
        from pyengine._core import MAX_DANCERS

        if not 1 <= cfg.engine.get("dancers", 1) <= MAX_DANCERS:
            raise ConfigError(
                f"{p}: [engine] dancers = {cfg.engine['dancers']}: 1 to {MAX_DANCERS}"
            )
        if len(cfg.dancers) > MAX_DANCERS:
            raise ConfigError(f"{p}: {len(cfg.dancers)} [[dancers]]; at most {MAX_DANCERS}")
        return cfg


def _check(
    p: Path, where: str, body: dict[str, Any], schema: dict[str, type | tuple[type, ...]]
) -> None:
    """Every key of a table known and of its type."""
    for key, value in body.items():
        want = schema.get(key)
        if want is None:
            raise ConfigError(f"{p}: unknown key {key!r} in {where} (known: {', '.join(schema)})")
        if not isinstance(value, want) or (want is int and isinstance(value, bool)):
            raise ConfigError(f"{p}: {where} {key} = {value!r} has the wrong type")
        lo, hi = _RANGES.get(key, (0, -1))
        if isinstance(value, int) and lo <= hi and not lo <= value <= hi:
            raise ConfigError(f"{p}: {where} {key} = {value}: {lo} to {hi}")


def _numbers(p: Path, where: str, key: str, v: Any, n: int) -> None:
    if v is not None and (len(v) != n or not all(isinstance(x, (int, float)) for x in v)):
        raise ConfigError(f"{p}: {where} {key} must be {n} numbers")


def parse_colour(text: str) -> tuple[int, int, int]:
    """``#rrggbb`` as sRGB numbers, or ValueError."""
    t = text.strip()
    if len(t) != 7 or t[0] != "#":
        raise ValueError(f"colour {text!r}: write it as #rrggbb")
    try:
        return int(t[1:3], 16), int(t[3:5], 16), int(t[5:7], 16)
    except ValueError:
        raise ValueError(f"colour {text!r}: write it as #rrggbb") from None


def _dancers(p: Path, body: Any) -> list[dict[str, Any]]:
    """The ``[[dancers]]`` tables, checked."""
    if not isinstance(body, list) or not all(isinstance(d, dict) for d in body):
        raise ConfigError(f"{p}: dancers are [[dancers]] tables, one per dancer")
    for i, d in enumerate(body):
        where = f"[[dancers]] {i + 1}"
        _check(p, where, d, _DANCER)
        _numbers(p, where, "start", d.get("start"), 3)
        _numbers(p, where, "target", d.get("target"), 2)
        if "colour" in d:
            try:
                parse_colour(d["colour"])
            except ValueError as e:
                raise ConfigError(f"{p}: {where}: {e}") from None
    return [dict(d) for d in body]
