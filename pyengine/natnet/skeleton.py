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

from pyengine._core import forward_kinematics, global_to_local
from pyengine.natnet.protocol import RIGID_BODY

if TYPE_CHECKING:
    from pyengine.natnet.protocol import SkeletonDescription

Coordinates = Literal["auto", "local", "global"]
Solved = tuple[
    "npt.NDArray[np.float32]",
    "npt.NDArray[np.float32]",
    "npt.NDArray[np.float32]",
    Literal["local", "global"],
    bool,
]
"""Local rotations, local translations, global positions, the coordinates read, complete."""
LOCAL_TOLERANCE = 0.05
"""Meters: a frame whose child bones all sit within this of their offsets is local."""


MAX_BONE_ID = 0xFFFF
"""Frames carry a bone's id in the low 16 bits of its record id: a larger one cannot be real."""


@dataclass(frozen=True, eq=False)
class PerformerSkeleton:
    """Bones parents-first: ``names``, ``parents`` (index, -1 for the root), rest ``offsets``
    (J, 3) meters relative to the parent, and the NatNet bone ids. Two are equal when every
    field is (offsets element by element)."""

    name: str
    id: int
    names: tuple[str, ...]
    bone_ids: tuple[int, ...]
    parents: tuple[int, ...]
    offsets: npt.NDArray[np.float64]

    def rest_positions(self) -> npt.NDArray[np.float32]:
        """Global joint positions (J, 3) of the rest pose: offsets summed down the tree."""
        rest = np.zeros((len(self.names), 3))
        for i, p in enumerate(self.parents):
            rest[i] = self.offsets[i] + (rest[p] if p >= 0 else 0.0)
        return rest.astype(np.float32)

    @classmethod
    def from_description(cls, desc: SkeletonDescription) -> PerformerSkeleton:
        if not desc.bones:
            raise ValueError(f"skeleton {desc.name!r} has no bones")
        for b in desc.bones:
            if not 0 <= b.id <= MAX_BONE_ID:
                raise ValueError(
                    f"skeleton {desc.name!r}: bone {b.name!r} has id {b.id}, "
                    f"outside 0 to {MAX_BONE_ID}"
                )
            if not all(math.isfinite(c) for c in b.offset):
                raise ValueError(f"skeleton {desc.name!r}: bone {b.name!r} has offset {b.offset}")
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

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PerformerSkeleton):
            return NotImplemented
        return (
            (self.name, self.id, self.names, self.bone_ids, self.parents)
            == (other.name, other.id, other.names, other.bone_ids, other.parents)
        ) and bool(np.array_equal(self.offsets, other.offsets))

    def __hash__(self) -> int:
        return hash((self.name, self.id, self.names, self.bone_ids, self.parents))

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
    timecode: int = 0
    """Motive's SMPTE timecode of the frame, packed (`timecode_text`); 0 without a source."""
    timecode_subframe: int = 0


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
        self._child = np.array([p >= 0 for p in skeleton.parents])
        self._child_offsets = skeleton.offsets[self._child]
        # The usual frame lists every bone once, in id order of the description: then our
        # parents-first order is one fixed permutation of it.
        self._any_child = bool(self._child.any())
        frame_ids = np.array(sorted(skeleton.bone_ids), dtype="<i4")
        self._plain_ids = frame_ids.tobytes()
        self._composite_ids = ((skeleton.id << 16) | frame_ids).astype("<i4").tobytes()
        self._perm = np.argsort(np.argsort(skeleton.bone_ids))

    def solve(self, bones: npt.NDArray[np.void]) -> Solved:
        """``(local rotations, local translations, global positions, mode, complete)``."""
        ids = bones["id"].tobytes()
        if ids == self._composite_ids or ids == self._plain_ids:
            return self._solve_usual(bones)
        return self._solve_any(bones)

    def _solve_usual(self, bones: npt.NDArray[np.void]) -> Solved:
        # Every bone once, in the description's id order: the common case, kept to a few
        # numpy calls (their overhead, not arithmetic, is the cost at 21 bones).
        n = self.skeleton.num_bones
        if not bones.flags.c_contiguous:
            bones = np.ascontiguousarray(bones)
        # pos and rot are adjacent in each 38-byte record: one strided view, one gather.
        block = np.ndarray((n, 7), "<f4", bones, 4, (RIGID_BODY.itemsize, 4))[self._perm]
        pos, rot = block[:, :3], block[:, 3:]
        norm2 = np.einsum("ij,ij->i", rot, rot)
        if not bool((np.abs(norm2 - 1.0) < 1e-3).all()):
            return self._finish(pos.astype(np.float64), rot.astype(np.float64), True)
        mode = self._mode(pos)
        if mode == "global":
            return self._finish(pos.astype(np.float64), rot.astype(np.float64), True)
        local_r, local_t = np.ascontiguousarray(rot), np.ascontiguousarray(pos)
        world, _ = forward_kinematics(self._parents, local_r[None], local_t[None])
        return local_r, local_t, world[0], "local", True

    def _mode(self, pos: npt.NDArray[np.floating]) -> Literal["local", "global"]:
        if self.coordinates != "auto":
            return self.coordinates
        if not self._any_child:
            return "local"
        d = pos[self._child] - self._child_offsets
        return (
            "local" if float(np.einsum("ij,ij->i", d, d).max()) <= LOCAL_TOLERANCE**2 else "global"
        )

    def _solve_any(self, bones: npt.NDArray[np.void]) -> Solved:
        # Bones missing, repeated, unknown or in another order: place each by its id; the
        # missing ones keep their rest pose.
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
        return self._finish(pos, rot, complete)

    def _finish(
        self, pos: npt.NDArray[np.float64], rot: npt.NDArray[np.float64], complete: bool
    ) -> Solved:
        norms = np.sqrt((rot * rot).sum(axis=1))
        bad = norms < 1e-6
        rot[bad] = (0.0, 0.0, 0.0, 1.0)
        norms[bad] = 1.0
        rot /= norms[:, None]
        mode = self._mode(pos)
        if mode == "global":
            # World poses: the core's inverse FK gives the local ones.
            lrot, ltr = global_to_local(self._parents, pos, rot)
            return lrot, ltr, pos.astype(np.float32), mode, complete
        local_r, local_t = rot.astype(np.float32), pos.astype(np.float32)
        world, _ = forward_kinematics(self._parents, local_r[None], local_t[None])
        return local_r, local_t, world[0], mode, complete


def heading_of(rotation: npt.NDArray[np.floating]) -> float:
    """Yaw of a rotation's +Z axis on the floor, radians (0 facing +Z)."""
    x, y, z, w = (float(c) for c in rotation)
    return math.atan2(2.0 * (x * z + w * y), 1.0 - 2.0 * (x * x + y * y))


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
    timecode: tuple[int, int] = (0, 0),
) -> PerformerPose | None:
    """The pose of one frame's bones, or None when any value in it is not finite (a NaN
    from a tracking glitch must reach neither the engine nor a recording)."""
    local_r, local_t, world, mode, complete = solver.solve(bones)
    # One sum per array: a NaN or infinity anywhere makes it non-finite (so do values so
    # large they overflow, which no skeleton has), at a fraction of an elementwise test's cost.
    if not math.isfinite(float(local_r.sum()) + float(world.sum()) + timestamp):
        return None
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
        timecode=timecode[0],
        timecode_subframe=timecode[1],
    )
