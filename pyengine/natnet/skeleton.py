"""The performer's skeleton from a NatNet skeleton description, and poses from frames.

Bones are kept parents-first (FK order). Motive sends bone poses either relative to the
parent bone ("Local" skeleton coordinates) or in the world ("Global"), and the stream does not
say which; ``coordinates="auto"`` tells them apart per frame: in local mode every child bone's
position stays close to its description offset, in global mode it is a world position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from pyengine._core import forward_kinematics

if TYPE_CHECKING:
    from pyengine.natnet.protocol import SkeletonDescription

Coordinates = Literal["auto", "local", "global"]
LOCAL_TOLERANCE = 0.05
"""Meters: a frame whose child bones all sit within this of their offsets is local."""


def quat_mul(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Hamilton products of xyzw quaternions, row by row."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_rotate(q: npt.NDArray[np.float64], v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Rotate vectors ``v`` (..., 3) by unit xyzw quaternions ``q`` (..., 4)."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    out: npt.NDArray[np.float64] = v + w * t + np.cross(u, t)
    return out


def conjugate(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    out: npt.NDArray[np.float64] = q * np.array([-1.0, -1.0, -1.0, 1.0])
    return out


@dataclass(frozen=True)
class PerformerSkeleton:
    """Bones parents-first: ``names``, ``parents`` (index, -1 for the root), rest ``offsets``
    (J, 3) meters relative to the parent, and the NatNet bone ids."""

    name: str
    id: int
    names: tuple[str, ...]
    bone_ids: tuple[int, ...]
    parents: tuple[int, ...]
    offsets: npt.NDArray[np.float64]

    @classmethod
    def from_description(cls, desc: SkeletonDescription) -> PerformerSkeleton:
        if not desc.bones:
            raise ValueError(f"skeleton {desc.name!r} has no bones")
        by_id = {b.id: b for b in desc.bones}
        if len(by_id) != len(desc.bones):
            raise ValueError(f"skeleton {desc.name!r}: two bones share an id")
        children: dict[int, list[int]] = {}
        roots = []
        for b in desc.bones:
            if b.parent_id in by_id and b.parent_id != b.id:
                children.setdefault(b.parent_id, []).append(b.id)
            else:
                roots.append(b.id)  # Motive's Hip has parent 0 (or -1): not a bone
        order: list[int] = []
        stack = list(reversed(roots))
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(children.get(i, [])))
        if len(order) != len(desc.bones):
            raise ValueError(f"skeleton {desc.name!r}: its bone parents form a cycle")
        index = {bid: k for k, bid in enumerate(order)}
        prefix = desc.name + "_"
        names = tuple(
            by_id[i].name[len(prefix) :] if by_id[i].name.startswith(prefix) else by_id[i].name
            for i in order
        )
        parents = tuple(index.get(by_id[i].parent_id, -1) for i in order)
        offsets = np.array([by_id[i].offset for i in order], dtype=np.float64)
        return cls(desc.name, desc.id, names, tuple(order), parents, offsets)

    @property
    def num_bones(self) -> int:
        return len(self.names)

    def slots(self) -> npt.NDArray[np.intp]:
        """``slots[bone id] = index`` (-1 for ids not in the skeleton)."""
        top = max(self.bone_ids) + 1
        out = np.full(max(top, 1), -1, dtype=np.intp)
        out[list(self.bone_ids)] = np.arange(self.num_bones)
        return out


@dataclass(frozen=True)
class PerformerPose:
    """The performer at one frame: local bone rotations (J, 4) xyzw and translations (J, 3),
    global joint positions (J, 3) meters, root position, heading (radians, 0 facing +Z) and
    floor velocity (m/s) estimated over the last ~0.1 s. Arrays are read-only."""

    frame_number: int
    timestamp: float
    """Server seconds."""
    received: float
    """Client `time.monotonic()` when the frame arrived."""
    skeleton: str
    names: tuple[str, ...]
    local_rotations: npt.NDArray[np.float32]
    local_translations: npt.NDArray[np.float32]
    positions: npt.NDArray[np.float32]
    root: tuple[float, float, float]
    heading: float
    velocity: tuple[float, float]
    coordinates: Literal["local", "global"]
    complete: bool
    """Every bone of the skeleton was in the frame (missing ones keep their rest pose)."""
    transit: float | None = None
    """Seconds from the server sending the frame to its arrival here (clocks synchronised by
    echo; None until the first echo)."""


def _frozen(a: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    a.flags.writeable = False
    return a


class PoseSolver:
    """Turns the bone records of a skeleton's frame into local and global poses."""

    def __init__(self, skeleton: PerformerSkeleton, coordinates: Coordinates = "auto") -> None:
        self.skeleton = skeleton
        self.coordinates = coordinates
        self._slots = skeleton.slots()
        self._parents = list(skeleton.parents)
        self._par = np.array([max(p, 0) for p in skeleton.parents])
        self._child = np.array([p >= 0 for p in skeleton.parents])

    def solve(
        self, bones: npt.NDArray[np.void]
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        Literal["local", "global"],
        bool,
    ]:
        """``(local rotations, local translations, global positions, mode, complete)``."""
        sk = self.skeleton
        n = sk.num_bones
        ids = bones["id"] & 0xFFFF
        ok = ids < len(self._slots)
        slot = np.where(ok, self._slots[np.minimum(ids, len(self._slots) - 1)], -1)
        keep = slot >= 0
        pos = sk.offsets.copy()
        rot = np.zeros((n, 4))
        rot[:, 3] = 1.0
        pos[slot[keep]] = bones["pos"][keep]
        rot[slot[keep]] = bones["rot"][keep]
        complete = bool(keep.sum() == n and len(np.unique(slot[keep])) == n)
        norms = np.linalg.norm(rot, axis=1, keepdims=True)
        rot = np.where(norms > 1e-6, rot / np.maximum(norms, 1e-12), [0.0, 0.0, 0.0, 1.0])
        mode = self.coordinates
        if mode == "auto":
            child = self._child
            if not child.any():
                mode = "local"
            else:
                gap = np.linalg.norm(pos[child] - sk.offsets[child], axis=1)
                mode = "local" if float(gap.max()) <= LOCAL_TOLERANCE else "global"
        if mode == "global":
            gpos, grot = pos, rot
            prot = grot[self._par]
            lrot = np.where(self._child[:, None], quat_mul(conjugate(prot), grot), grot)
            ltr = np.where(
                self._child[:, None], quat_rotate(conjugate(prot), gpos - gpos[self._par]), gpos
            )
            local_r, local_t = lrot.astype(np.float32), ltr.astype(np.float32)
            world = gpos.astype(np.float32)
        else:
            local_r, local_t = rot.astype(np.float32), pos.astype(np.float32)
            world, _ = forward_kinematics(self._parents, local_r[None], local_t[None])
            world = world[0]
        return local_r, local_t, world, mode, complete


def heading_of(rotation: npt.NDArray[np.floating]) -> float:
    """Yaw of a rotation's +Z axis on the floor, radians (0 facing +Z)."""
    fwd = quat_rotate(np.asarray(rotation, np.float64), np.array([0.0, 0.0, 1.0]))
    return math.atan2(float(fwd[0]), float(fwd[2]))


class VelocityEstimator:
    """Floor velocity from root positions over at least ``window`` seconds of timestamps."""

    def __init__(self, window: float = 0.1) -> None:
        self.window = window
        self._hist: list[tuple[float, float, float]] = []

    def reset(self) -> None:
        self._hist.clear()

    def update(self, t: float, x: float, z: float) -> tuple[float, float]:
        h = self._hist
        if h and t <= h[-1][0]:
            h.clear()  # time went back: the server restarted or looped
        h.append((t, x, z))
        while len(h) > 2 and t - h[1][0] >= self.window:
            h.pop(0)
        t0, x0, z0 = h[0]
        if t - t0 <= 0:
            return (0.0, 0.0)
        return ((x - x0) / (t - t0), (z - z0) / (t - t0))


def make_pose(
    solver: PoseSolver,
    bones: npt.NDArray[np.void],
    frame_number: int,
    timestamp: float,
    received: float,
    velocity: VelocityEstimator,
    transit: float | None = None,
) -> PerformerPose:
    local_r, local_t, world, mode, complete = solver.solve(bones)
    root = world[0]
    vel = velocity.update(timestamp, float(root[0]), float(root[2]))
    return PerformerPose(
        frame_number=frame_number,
        timestamp=timestamp,
        received=received,
        skeleton=solver.skeleton.name,
        names=solver.skeleton.names,
        local_rotations=_frozen(local_r),
        local_translations=_frozen(local_t),
        positions=_frozen(np.ascontiguousarray(world, dtype=np.float32)),
        root=(float(root[0]), float(root[1]), float(root[2])),
        heading=heading_of(local_r[0]),  # the root's local rotation is global
        velocity=vel,
        coordinates=mode,
        complete=complete,
        transit=transit,
    )
