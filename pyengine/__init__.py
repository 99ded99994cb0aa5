"""Duet: a virtual dance partner driven by a motion graph of recorded dance.

The public API. BVH in and out (`load_bvh`, `save_bvh`, `loads_bvh`, `dumps_bvh`), forward
kinematics on `Motion`, the motion database (`Database`), the motion graph built from it
(`build_graph`, `MotionGraph` with its `Edge` and `Transition` records, `load_graph`,
`save_graph`, `loads_graph`, `dumps_graph`; new takes added with `takes_for` and
`extend_graph`) with Kovar's frame distance (`frame_distance`,
`distance_matrix`), and the virtual dancer walking it (`Engine`, its `TickSnapshot` per tick
with the `Decision` taken, and the mode plugin API: `register_mode`, `Candidate`, `Context`).

Each name is loaded from its room when first used, so ``import pyengine`` costs nothing and
a frontend on another machine loads only the client side it imports.

Conventions: Y up, meters in the database, quaternions xyzw, rotations applied intrinsically
in each joint's channel order (see ARCHITECTURE.md).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    # What the names below are, for type checkers; at run time `__getattr__` loads them.
    from pyengine._core import BvhError as BvhError
    from pyengine._core import Motion as Motion
    from pyengine._core import SkeletonError as SkeletonError
    from pyengine._core import __version__ as __version__
    from pyengine._core import dumps_bvh as dumps_bvh
    from pyengine._core import forward_kinematics as forward_kinematics
    from pyengine._core import load_bvh as load_bvh
    from pyengine._core import load_bvh_many as load_bvh_many
    from pyengine._core import loads_bvh as loads_bvh
    from pyengine._core import save_bvh as save_bvh
    from pyengine.engine.engine import Engine as Engine
    from pyengine.engine.modes import Candidate as Candidate
    from pyengine.engine.modes import Context as Context
    from pyengine.engine.modes import available_modes as available_modes
    from pyengine.engine.modes import register_mode as register_mode
    from pyengine.library.data import load_default_database as load_default_database
    from pyengine.library.database import Clip as Clip
    from pyengine.library.database import Database as Database
    from pyengine.library.database import DatabaseError as DatabaseError
    from pyengine.library.database import Music as Music
    from pyengine.library.graph import FrameDistance as FrameDistance
    from pyengine.library.graph import GraphFileError as GraphFileError
    from pyengine.library.graph import MotionGraph as MotionGraph
    from pyengine.library.graph import build_graph as build_graph
    from pyengine.library.graph import distance_matrix as distance_matrix
    from pyengine.library.graph import dumps_graph as dumps_graph
    from pyengine.library.graph import extend_graph as extend_graph
    from pyengine.library.graph import frame_distance as frame_distance
    from pyengine.library.graph import graph_report as graph_report
    from pyengine.library.graph import joint_weights as joint_weights
    from pyengine.library.graph import load_graph as load_graph
    from pyengine.library.graph import loads_graph as loads_graph
    from pyengine.library.graph import save_graph as save_graph
    from pyengine.library.graph import takes_for as takes_for
    from pyengine.paths import default_data_dir as default_data_dir
    from pyengine.records import Decision as Decision
    from pyengine.records import Edge as Edge
    from pyengine.records import PerformerState as PerformerState
    from pyengine.records import Placement as Placement
    from pyengine.records import Pruned as Pruned
    from pyengine.records import Telemetry as Telemetry
    from pyengine.records import ThresholdRule as ThresholdRule
    from pyengine.records import TickSnapshot as TickSnapshot
    from pyengine.records import Transition as Transition

_ROOMS = {
    "pyengine._core": (
        "BvhError Motion SkeletonError __version__ dumps_bvh forward_kinematics load_bvh "
        "load_bvh_many loads_bvh save_bvh"
    ),
    "pyengine.engine.engine": "Engine",
    "pyengine.engine.modes": "Candidate Context available_modes register_mode",
    "pyengine.library.data": "load_default_database",
    "pyengine.library.database": "Clip Database DatabaseError Music",
    "pyengine.library.graph": (
        "FrameDistance GraphFileError MotionGraph build_graph distance_matrix dumps_graph "
        "extend_graph frame_distance graph_report joint_weights load_graph loads_graph "
        "save_graph takes_for"
    ),
    "pyengine.paths": "default_data_dir",
    "pyengine.records": (
        "Decision Edge PerformerState Placement Pruned Telemetry ThresholdRule TickSnapshot "
        "Transition"
    ),
}
_WHERE = {name: module for module, names in _ROOMS.items() for name in names.split()}

__all__ = sorted(n for n in _WHERE if n != "__version__")


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'pyengine' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later uses are plain lookups
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_WHERE})
