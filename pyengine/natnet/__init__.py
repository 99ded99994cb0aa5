"""NatNet (OptiTrack Motive) for Duet: the live performer in, and a replay server out.

- `NatNetClient`: connects to Motive (or `ReplayServer`), follows its skeleton stream and
  gives the performer's pose (`PerformerPose`) with statistics (`NatNetStats`).
- `ReplayServer`: streams a BVH take as a NatNet skeleton (`duet natnet-serve`).
- `BvhRecorder` / `record`: write the performer stream to a BVH take (`duet record`).
- `follow(engine, client)`: the performer of a stream drives an `Engine`'s avoid and seek.
- `protocol`: the wire format, 3.0 to 4.2, both ways.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pyengine.natnet.client import NatNetClient as NatNetClient
    from pyengine.natnet.client import NatNetTimeout as NatNetTimeout
    from pyengine.natnet.client import Subscription as Subscription
    from pyengine.natnet.client import follow as follow
    from pyengine.natnet.protocol import DecodeError as DecodeError
    from pyengine.natnet.protocol import FrameOfData as FrameOfData
    from pyengine.natnet.protocol import ModelDefinitions as ModelDefinitions
    from pyengine.natnet.protocol import ServerInfo as ServerInfo
    from pyengine.natnet.protocol import Version as Version
    from pyengine.natnet.server import ReplayServer as ReplayServer
    from pyengine.natnet.skeleton import PerformerPose as PerformerPose
    from pyengine.natnet.skeleton import PerformerSkeleton as PerformerSkeleton
    from pyengine.records import NatNetStats as NatNetStats

# Loaded on first use, so importing one part (the protocol's constants, say) loads only it.
_EXPORTS = {
    "DecodeError": "pyengine.natnet.protocol",
    "FrameOfData": "pyengine.natnet.protocol",
    "ModelDefinitions": "pyengine.natnet.protocol",
    "NatNetClient": "pyengine.natnet.client",
    "NatNetStats": "pyengine.records",
    "NatNetTimeout": "pyengine.natnet.client",
    "PerformerPose": "pyengine.natnet.skeleton",
    "PerformerSkeleton": "pyengine.natnet.skeleton",
    "ReplayServer": "pyengine.natnet.server",
    "ServerInfo": "pyengine.natnet.protocol",
    "Subscription": "pyengine.natnet.client",
    "Version": "pyengine.natnet.protocol",
    "follow": "pyengine.natnet.client",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pyengine.natnet' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = sorted(_EXPORTS)
