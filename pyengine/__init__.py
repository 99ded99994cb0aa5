"""Duet: a virtual dance partner driven by a motion graph of recorded dance.

The public API. BVH in and out (`load_bvh`, `save_bvh`), forward kinematics on `Motion`, and
the motion database (`Database`), and the motion graph built from it (`build_graph`,
`MotionGraph`, `load_graph`) with Kovar's frame distance (`frame_distance`,
`distance_matrix`).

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
from pyengine.graph import (
    FrameDistance,
    GraphFileError,
    MotionGraph,
    build_graph,
    distance_matrix,
    frame_distance,
    graph_report,
    joint_weights,
    load_graph,
)

__all__ = [
    "BvhError",
    "Clip",
    "Database",
    "DatabaseError",
    "FrameDistance",
    "GraphFileError",
    "Motion",
    "MotionGraph",
    "Music",
    "SkeletonError",
    "build_graph",
    "default_data_dir",
    "distance_matrix",
    "dumps_bvh",
    "forward_kinematics",
    "frame_distance",
    "graph_report",
    "joint_weights",
    "load_bvh",
    "load_bvh_many",
    "load_default_database",
    "load_graph",
    "loads_bvh",
    "save_bvh",
]
