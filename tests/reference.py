"""An independent float64 BVH reference: the `bvh` 0.3 package parses, numpy does FK.

Per-joint intrinsic rotation order in channel order, position channels replacing OFFSET
components, translation before rotation. Written from bvh-conventions.md, sharing no code with
the Rust core. Also a body's front from its joint names and positions (the facing tests), and
a skeleton's rest positions.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from bvh import Bvh

if TYPE_CHECKING:
    from pyengine._core import Motion


def rot(axis: str, deg: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about `axis` by `deg` degrees."""
    r = np.radians(deg)
    c, s = np.cos(r), np.sin(r)
    m = np.zeros((len(deg), 3, 3))
    i = "XYZ".index(axis)
    j, k = [a for a in range(3) if a != i]
    m[:, i, i] = 1.0
    m[:, j, j] = c
    m[:, k, k] = c
    m[:, j, k] = -s
    m[:, k, j] = s
    if axis == "Y":  # keep the right-handed sign for rotations about Y
        m[:, j, k], m[:, k, j] = s, -s
    return m


def reference_fk(text: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Joint names, world positions (F, J, 3) and world rotation matrices (F, J, 3, 3)."""
    mocap = Bvh(text)
    names = mocap.get_joints_names()
    frames = np.array(mocap.frames, dtype=np.float64)
    f = frames.shape[0]
    pos = np.zeros((f, len(names), 3))
    rmat = np.zeros((f, len(names), 3, 3))
    col = 0
    for j, name in enumerate(names):
        t = np.tile(np.array(mocap.joint_offset(name), dtype=np.float64), (f, 1))
        r = np.tile(np.eye(3), (f, 1, 1))
        for ch in mocap.joint_channels(name):
            v = frames[:, col]
            col += 1
            axis = ch[0].upper()
            if ch.lower().endswith("position"):
                t[:, "XYZ".index(axis)] = v
            else:
                r = r @ rot(axis, v)
        p = mocap.joint_parent_index(name)
        if p < 0:
            pos[:, j] = t
            rmat[:, j] = r
        else:
            pos[:, j] = pos[:, p] + np.einsum("fab,fb->fa", rmat[:, p], t)
            rmat[:, j] = rmat[:, p] @ r
    return names, pos, rmat


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """xyzw quaternions (..., 4) to rotation matrices (..., 3, 3)."""
    x, y, z, w = (q[..., i].astype(np.float64) for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


GIRDLE = ("upleg", "thigh", "buttock", "hip", "collar", "clavicle", "shoulder", "shldr")


def girdle_pairs(names: list[str]) -> np.ndarray:
    """(left, right) joint indices of the hips and shoulders, by their names."""
    pairs = []
    for i, n in enumerate(names):
        for left, right in (("Left", "Right"), ("left", "right"), ("l", "r"), ("L", "R")):
            twin = right + n[len(left) :]
            marked = len(left) > 1 or n[1:2].isupper()
            if n.startswith(left) and marked and twin in names:
                if any(g in n.lower() for g in GIRDLE):
                    pairs.append((i, names.index(twin)))
                break
    return np.array(pairs)


def front(positions: np.ndarray, pairs: np.ndarray) -> float:
    """The heading (from +Z towards +X) of up crossed with the left-to-right axis."""
    lr = positions[pairs[:, 1]].sum(axis=0) - positions[pairs[:, 0]].sum(axis=0)
    f = np.cross([0.0, 1.0, 0.0], [lr[0], 0.0, lr[2]])
    return math.atan2(f[0], f[2])


def rest_of(m: Motion) -> np.ndarray:
    """Rest positions (J, 3) of a motion's skeleton: the offsets summed down the tree."""
    rest = np.zeros((m.num_joints, 3))
    for i, p in enumerate(m.parents):
        rest[i] = m.offsets[i] + (rest[p] if p >= 0 else 0.0)
    return rest.astype(np.float32)


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of xyzw quaternions, broadcast."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
