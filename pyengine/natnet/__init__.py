"""NatNet (OptiTrack Motive) for Duet: the live performer in, and a replay server out.

- `NatNetClient`: connects to Motive (or `ReplayServer`), follows its skeleton stream and
  gives the performer's pose (`PerformerPose`) with statistics (`NatNetStats`).
- `ReplayServer`: streams a BVH take as a NatNet skeleton (`duet natnet-serve`).
- `BvhRecorder` / `record`: write the performer stream to a BVH take (`duet record`).
- `follow(engine, client)`: the performer of a stream drives an `Engine`'s avoid and seek.
- `protocol`: the wire format, 3.0 to 4.2, both ways.
"""

from pyengine.natnet.client import (
    NatNetClient,
    NatNetTimeout,
    Subscription,
    follow,
)
from pyengine.natnet.protocol import (
    DecodeError,
    FrameOfData,
    ModelDefinitions,
    ServerInfo,
    Version,
)
from pyengine.natnet.server import ReplayServer
from pyengine.natnet.skeleton import PerformerPose, PerformerSkeleton
from pyengine.records import NatNetStats

__all__ = [
    "DecodeError",
    "FrameOfData",
    "ModelDefinitions",
    "NatNetClient",
    "NatNetStats",
    "NatNetTimeout",
    "PerformerPose",
    "PerformerSkeleton",
    "ReplayServer",
    "ServerInfo",
    "Subscription",
    "Version",
    "follow",
]
