"""Foot contacts and foot locking (issue 13): contacts follow the documented rule (a numpy
reimplementation and an analytic take), a planted foot stays put through blends (on salsa
the blends slid it; here they may not), the IK keeps bones and the foot's orientation, and the
engine and `synthesize` play the same locked motion."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import DEFAULT_STAGE, FOOT_LOCK_MODES, FOOT_RULE, Sim

if TYPE_CHECKING:
    from pathlib import Path

SECONDS = 120.0


def reference_contacts(pos: np.ndarray, ankles: list[int], dt: float) -> np.ndarray:
    """The rule as the docs state it, written again with numpy."""
    r = FOOT_RULE
    n = len(pos)
    heights = np.sort(pos[:, ankles, 1].ravel())
    floor = heights[round((heights.size - 1) * r["floor_quantile"])]
    out = np.zeros((n, len(ankles)), dtype=bool)
    for leg, a in enumerate(ankles):
        xz = pos[:, a][:, [0, 2]].astype(np.float64)
        lo, hi = np.maximum(np.arange(n) - 1, 0), np.minimum(np.arange(n) + 1, n - 1)
        speed = np.linalg.norm(xz[hi] - xz[lo], axis=1) / ((hi - lo) * dt)
        h = pos[:, a, 1] - floor
        on = False
        for f in range(n):
            if on:
                on = bool(h[f] <= r["height_off"] and speed[f] <= r["speed_off"])
            else:
                on = bool(h[f] < r["height_on"] and speed[f] < r["speed_on"])
            out[f, leg] = on
        runs(out[:, leg], False, round(r["min_gap"] / dt), inner_only=True)
        runs(out[:, leg], True, round(r["min_contact"] / dt), inner_only=False)
    return out


def runs(on: np.ndarray, value: bool, shorter: int, inner_only: bool) -> None:
    f, n = 0, len(on)
    while f < n:
        if on[f] != value:
            f += 1
            continue
        start = f
        while f < n and on[f] == value:
            f += 1
        if f - start < shorter and ((start > 0 and f < n) or not inner_only):
            on[start:f] = not value


def test_contacts_follow_the_documented_rule(graph: pyengine.MotionGraph) -> None:
    names = graph.joint_names
    assert [leg[2] for leg in graph.legs] == ["LeftFoot", "RightFoot"]
    ankles = [names.index(leg[2]) for leg in graph.legs]
    total = planted = differ = 0
    for i in range(len(graph.clip_names)):
        m = graph.clip_motion(i)
        want = reference_contacts(m.global_positions(), ankles, graph.frame_time)
        got = graph.contacts(i)
        assert got.shape == want.shape
        differ += int(np.sum(got != want))
        total += got.size
        planted += int(got.sum())
        # The motion's own contacts are the graph clip's.
        assert np.array_equal(m.foot_contacts()[1], got)
    # f32 rounding may flip a frame sitting exactly on a threshold, no more.
    assert differ <= total * 1e-3
    assert 0.2 < planted / total < 0.8


def analytic_take(tmp_path: Path) -> tuple[pyengine.Motion, float]:
    """The embedded skeleton in its rest pose, its root moved: standing still for 50 frames,
    lifted 20 cm for 30, back on the floor sliding at 0.1 m/s for 40, then at 1 m/s for 40."""
    ref = pyengine.load_default_database().reference
    (tmp_path / "ref.bvh").write_text(pyengine.dumps_bvh(ref.slice(0, 1)))
    m = pyengine.load_bvh(tmp_path / "ref.bvh")
    dt = 0.01
    # Rest pose: every rotation zero, the root raised so the ankles sit 8 cm up.
    offsets, parents = m.offsets, m.parents
    rest = np.zeros_like(offsets)
    for j, p in enumerate(parents):
        rest[j] = offsets[j] + (rest[p] if p >= 0 else 0)
    ankle = m.joint_names.index("LeftFoot")
    y0 = 0.08 - (rest[ankle, 1] - rest[0, 1])
    rows = []
    x = 0.0
    for f in range(160):
        y = y0 + (0.2 if 50 <= f < 80 else 0.0)
        if 80 <= f < 120:
            x += 0.1 * dt
        elif f >= 120:
            x += 1.0 * dt
        row = np.zeros(m.channels.shape[1])
        row[:3] = (x, y, 0.0)  # the root's position channels come first
        rows.append(row)
    header = pyengine.dumps_bvh(m).split("MOTION")[0]
    body = "\n".join(" ".join(f"{v:.6f}" for v in r) for r in rows)
    text = f"{header}MOTION\nFrames: {len(rows)}\nFrame Time: {dt}\n{body}\n"
    return pyengine.loads_bvh(text, "analytic"), dt


def test_contacts_of_an_analytic_take(tmp_path: Path) -> None:
    m, _ = analytic_take(tmp_path)
    assert m.joint_channels[0][:3] == ["Xposition", "Yposition", "Zposition"]
    legs, contacts = m.foot_contacts()
    assert [leg[2] for leg in legs] == ["LeftFoot", "RightFoot"]
    want = np.zeros(160, dtype=bool)
    want[:50] = True  # standing
    # Lifted at 50; down at 80 sliding at 0.1 m/s (planted); at 119 the central speed is
    # (0.1 + 1) / 2 m/s, past speed_off.
    want[80:119] = True
    for leg in range(2):
        assert np.array_equal(contacts[:, leg], want), np.nonzero(contacts[:, leg] != want)


def blend_contact_steps(graph: pyengine.MotionGraph, lock: str, seed: int = 0) -> np.ndarray:
    """Horizontal ankle travel (m) of every step from a blend frame where both source frames
    have the foot planted (and the next frame too), in a seeded random walk as shown."""
    sim = Sim(graph, seed, DEFAULT_STAGE, (0.0, 0.0, 0.0))
    sim.set_mode("random", [])
    sim.foot_lock = lock
    ankles = [graph.joint_names.index(leg[2]) for leg in graph.legs]
    n = round(SECONDS / graph.frame_time)
    feet = np.empty((n, len(ankles), 2))
    blend = np.empty(n, dtype=bool)
    planted = np.empty((n, len(ankles)), dtype=bool)
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for t in range(n):
        if t:
            sim.step(1)
        pos = sim.pose()[0]
        feet[t] = pos[ankles][:, [0, 2]]
        e, f = sim.position
        if e not in cache:
            cache[e] = graph.edge_contacts(e)
        blend[t], planted[t] = cache[e][0][f], cache[e][1][f]
    steps = np.linalg.norm(np.diff(feet, axis=0), axis=2)
    mask = blend[:-1, None] & planted[:-1] & planted[1:]
    return steps[mask]


def source_contact_steps(graph: pyengine.MotionGraph) -> np.ndarray:
    ankles = [graph.joint_names.index(leg[2]) for leg in graph.legs]
    out = []
    for i in range(len(graph.clip_names)):
        pos = graph.clip_motion(i).global_positions()[:, ankles][:, :, [0, 2]]
        c = graph.contacts(i)
        out.append(np.linalg.norm(np.diff(pos, axis=0), axis=2)[c[:-1] & c[1:]])
    return np.concatenate(out)


@pytest.mark.parametrize("which", ["embedded", "salsa"])
def test_planted_feet_stay_put_in_blends(which: str, request: pytest.FixtureRequest) -> None:
    graph = request.getfixturevalue("graph" if which == "embedded" else "salsa_graph")
    dt = graph.frame_time
    source = source_contact_steps(graph)
    fast = FOOT_RULE["speed_on"] * dt
    held = blend_contact_steps(graph, "blends")
    assert held.size > 1000
    assert np.percentile(held, 95) <= 1.2 * np.percentile(source, 95)
    assert np.mean(held > fast) <= 0.05
    if which == "salsa":
        # Before: blends slid planted feet (45% of the steps above the contact speed).
        loose = blend_contact_steps(graph, "off")
        assert np.mean(loose > fast) > 0.2
        assert np.percentile(loose, 95) > np.percentile(held, 95)


def test_locked_legs_keep_their_bones_and_the_foot_its_orientation(
    graph: pyengine.MotionGraph,
) -> None:
    names = graph.joint_names
    runs_ = {}
    for lock in ("off", "everywhere"):
        sim = Sim(graph, 3, DEFAULT_STAGE, (0.0, 0.0, 0.0))
        sim.set_mode("random", [])
        sim.foot_lock = lock
        poses, held = [], []
        for t in range(3000):
            if t:
                sim.step(1)
            pos, rot, _, _ = sim.pose()
            poses.append((pos.copy(), rot.copy()))
            held.append(sim.feet_locked)
        runs_[lock] = (poses, np.array(held))
    (free, _), (locked, held) = runs_["off"], runs_["everywhere"]
    assert held.any(axis=1).mean() > 0.3
    for i, (hip, knee, ankle) in enumerate(graph.legs):
        h, k, a = names.index(hip), names.index(knee), names.index(ankle)
        for (p0, r0), (p1, r1) in zip(free, locked, strict=True):
            for x, y in ((h, k), (k, a)):
                assert abs(np.linalg.norm(p1[x] - p1[y]) - np.linalg.norm(p0[x] - p0[y])) < 1e-4
            # The foot keeps its world orientation (up to the quaternion's sign).
            assert abs(abs(float(np.dot(r0[a], r1[a]))) - 1.0) < 1e-4
            # Joints above the hips do not change, but for a whole-body shift of the root.
            shift = p1[0] - p0[0]
            assert np.allclose(p1[names.index("Head")] - shift, p0[names.index("Head")], atol=1e-4)
        # While held, the ankle does not move (when both held legs pull the root apart, the
        # soft limit lets one fall short by a fraction of a millimetre rather than lock the
        # knee straight).
        pos = np.array([p[a] for p, _ in locked])
        still = held[:-1, i] & held[1:, i]
        assert still.sum() > 100
        moved = np.linalg.norm(np.diff(pos, axis=0)[still], axis=1)
        assert np.percentile(moved, 99) < 1e-4
        assert moved.max() < 2e-3


@pytest.mark.parametrize("lock", FOOT_LOCK_MODES)
def test_engine_and_synthesize_play_the_same_locked_motion(
    graph: pyengine.MotionGraph, lock: str
) -> None:
    sim = Sim(graph, 5, DEFAULT_STAGE, (1.0, -0.5, 2.0))
    sim.set_mode("random", [])
    sim.foot_lock = lock
    start = sim.transform
    shown, edges = [], []
    for _ in range(1500):
        edge, frame = sim.position
        if frame == 0:
            edges.append(edge)
        shown.append(sim.pose()[0].copy())
        sim.step(1)
    walk = graph.synthesize(edges, start, foot_lock=lock).global_positions()
    assert np.abs(walk[: len(shown)] - np.array(shown)).max() < 1e-4


def test_bad_foot_lock_names_are_refused(graph: pyengine.MotionGraph) -> None:
    with pytest.raises(ValueError, match="unknown foot lock 'on'; choose one of blends"):
        pyengine.Engine(graph, foot_lock="on")
    with pytest.raises(ValueError, match="unknown foot lock"):
        graph.synthesize([0], foot_lock="")
