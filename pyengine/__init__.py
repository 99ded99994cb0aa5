"""Duet: a virtual dance partner driven by a motion graph of recorded dance.

The public API. BVH in and out (`load_bvh`, `save_bvh`), forward kinematics on `Motion`, and
the motion database (`Database`) that later stages build motion graphs from.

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

__all__ = [
    "BvhError",
    "Clip",
    "Database",
    "DatabaseError",
    "Motion",
    "Music",
    "SkeletonError",
    "default_data_dir",
    "dumps_bvh",
    "forward_kinematics",
    "load_bvh",
    "load_bvh_many",
    "load_default_database",
    "loads_bvh",
    "save_bvh",
]
