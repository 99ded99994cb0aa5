"""Duet: a virtual dance partner driven by a motion graph of recorded dance.

The public API. BVH in and out (`load_bvh`, `save_bvh`, `loads_bvh`, `dumps_bvh`), forward
kinematics on `Motion`, the motion database (`Database`), the motion graph built from it
(`build_graph`, `MotionGraph` with its `Edge` and `Transition` records, `load_graph`,
`save_graph`, `loads_graph`, `dumps_graph`; new takes added with `takes_for` and
`extend_graph`) with Kovar's frame distance (`frame_distance`,
`distance_matrix`), and the virtual dancer walking it (`Engine`, its `TickSnapshot` per tick
with the `Decision` taken, and the mode plugin API: `register_mode`, `Candidate`, `Context`).

Conventions: Y up, meters in the database, quaternions xyzw, rotations applied intrinsically
in each joint's channel order (see ARCHITECTURE.md).
"""

from pyengine._core import (
    BvhError,
    Motion,
    SkeletonError,
    dumps_bvh,
    forward_kinematics,
    load_bvh,
    load_bvh_many,
    loads_bvh,
    save_bvh,
)
from pyengine._core import __version__ as __version__
from pyengine.data import default_data_dir, load_default_database
from pyengine.database import Clip, Database, DatabaseError, Music
from pyengine.engine import Engine
from pyengine.graph import (
    FrameDistance,
    GraphFileError,
    MotionGraph,
    build_graph,
    distance_matrix,
    dumps_graph,
    extend_graph,
    frame_distance,
    graph_report,
    joint_weights,
    load_graph,
    loads_graph,
    save_graph,
    takes_for,
)
from pyengine.modes import Candidate, Context, available_modes, register_mode
from pyengine.records import (
    Decision,
    Edge,
    PerformerState,
    Placement,
    Pruned,
    Telemetry,
    ThresholdRule,
    TickSnapshot,
    Transition,
)

__all__ = [
    "BvhError",
    "Candidate",
    "Clip",
    "Context",
    "Database",
    "DatabaseError",
    "Decision",
    "Edge",
    "Engine",
    "FrameDistance",
    "GraphFileError",
    "Motion",
    "MotionGraph",
    "Music",
    "PerformerState",
    "Placement",
    "Pruned",
    "SkeletonError",
    "Telemetry",
    "ThresholdRule",
    "TickSnapshot",
    "Transition",
    "available_modes",
    "build_graph",
    "default_data_dir",
    "distance_matrix",
    "dumps_bvh",
    "dumps_graph",
    "extend_graph",
    "forward_kinematics",
    "frame_distance",
    "graph_report",
    "joint_weights",
    "load_bvh",
    "load_bvh_many",
    "load_default_database",
    "load_graph",
    "loads_bvh",
    "loads_graph",
    "register_mode",
    "save_bvh",
    "save_graph",
    "takes_for",
]
