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

[gestures]
recordings = "gestures"      # a folder of recordings (duet gesture record), or one file
refractory = 1.5             # seconds after a gesture in which no other fires

[gestures.actions]           # what each gesture does (pyengine.gestures: the action texts)
arms_up = "mode:echo"
right_up = "target:pointed"
clap = "pause"

[outputs]
osc = ["192.168.0.30:9000"]  # the virtual dancer as OSC (the numbers-only /duet scheme)
vmc = ["192.168.0.31"]       # as VMC, to an avatar receiver (port 39539 unless given)
natnet = "192.168.0.20"      # as a Motive skeleton, served on this address (port 1510)
natnet_unicast = false       # multicast unless true
psn = "236.10.10.10"         # the dancers' positions as PosiStageNet (port 56565)

[outputs.vmc_bones]          # joint = humanoid bone, where the names do not tell ("" leaves out)
Pelvis = "Hips"

[publish]
address = "tcp://127.0.0.1:5570"
control = "tcp://127.0.0.1:5571"   # default: the next port
keys = "keys"                      # from `duet keys keys`: required beyond loopback
```
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    },
    "publish": {"address": str, "control": str, "keys": str},
    "gestures": {"recordings": str, "refractory": (int, float), "actions": dict},
    "outputs": {
        "osc": list,
        "vmc": list,
        "vmc_bones": dict,
        "natnet": str,
        "natnet_unicast": bool,
        "psn": str,
    },
}


class ConfigError(ValueError):
    """A setup file that cannot be used: names the file and the key."""


@dataclass
class Config:
    stage: dict[str, Any] = field(default_factory=dict)
    natnet: dict[str, Any] = field(default_factory=dict)
    engine: dict[str, Any] = field(default_factory=dict)
    modes: dict[str, dict[str, Any]] = field(default_factory=dict)
    publish: dict[str, Any] = field(default_factory=dict)
    gestures: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None

    @classmethod
    def load(cls, path: str | Path) -> Config:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as e:
            raise ConfigError(f"{p}: {e.strerror or e}") from e
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"{p}: not valid TOML: {e}") from e
        cfg = cls(source=p)
        for section, body in data.items():
            if section == "modes":
                if not isinstance(body, dict) or not all(
                    isinstance(v, dict) for v in body.values()
                ):
                    raise ConfigError(f"{p}: [modes.NAME] sections hold one mode's parameters")
                cfg.modes = {k: dict(v) for k, v in body.items()}
                continue
            schema = _SCHEMA.get(section)
            if schema is None or not isinstance(body, dict):
                known = ", ".join([*_SCHEMA, "modes"])
                raise ConfigError(f"{p}: unknown section [{section}] (known: {known})")
            for key, value in body.items():
                want = schema.get(key)
                if want is None:
                    raise ConfigError(
                        f"{p}: unknown key {key!r} in [{section}] (known: {', '.join(schema)})"
                    )
                if not isinstance(value, want) or (want is int and isinstance(value, bool)):
                    raise ConfigError(f"{p}: [{section}] {key} = {value!r} has the wrong type")
            getattr(cfg, section).update(body)
        for key in ("osc", "vmc"):
            if not all(isinstance(x, str) for x in cfg.outputs.get(key, [])):
                raise ConfigError(f'{p}: [outputs] {key} is a list of "HOST:PORT" texts')
        if not all(isinstance(v, str) for v in cfg.outputs.get("vmc_bones", {}).values()):
            raise ConfigError(f"{p}: [outputs.vmc_bones] maps joint names to bone names")
        for key, n in (("start", 3), ("target", 2)):
            v = cfg.engine.get(key)
            if v is not None and (len(v) != n or not all(isinstance(x, (int, float)) for x in v)):
                raise ConfigError(f"{p}: [engine] {key} must be {n} numbers")
        return cfg
