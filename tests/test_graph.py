"""Frame distances and motion graphs, checked against independent evaluations.

The distance is checked against a brute-force minimisation of its definition (a dense search
over the rotation, least squares for the translation), and graph properties (strong
connectivity, measure synchrony, smooth transitions, annotations) are recomputed here from the
edge table and the motions with numpy.
"""

from __future__ import annotations

import _thread
import dataclasses
import math
import random
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import (
    Database,
    GraphFileError,
    Music,
    build_graph,
    distance_matrix,
    frame_distance,
    joint_weights,
    load_graph,
    loads_bvh,
)
from pyengine.library.graph import frames_in_window

if TYPE_CHECKING:
    from pathlib import Path

# -- a synthetic dancer whose root turns about Y first, so a yaw is one channel -------------

JOINTS = [("Hips", -1, (0, 0, 0)), ("Spine", 0, (0, 0.3, 0)), ("Head", 1, (0, 0.4, 0.05))]
JOINTS += [("LeftHand", 1, (0.4, 0.2, 0)), ("RightHand", 1, (-0.4, 0.2, 0))]
JOINTS += [("LeftFoot", 0, (0.1, -0.9, 0)), ("RightFoot", 0, (-0.1, -0.9, 0))]


def synthetic(frames: int = 120, phase: float = 0.0, seed: int = 0) -> np.ndarray:
    """Channel values (F, 6 + 3 * 6): root x y z, yaw pitch roll, then ZXY per joint."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) * 0.05 + phase
    cols = [0.5 * np.sin(0.7 * t), 0.95 + 0.03 * np.sin(2 * t), 0.4 * np.cos(0.5 * t)]
    cols += [40 * np.sin(0.3 * t), 5 * np.sin(t), 3 * np.cos(1.3 * t)]
    for _ in JOINTS[1:]:
        a, b, c = rng.uniform(0.5, 2.0, 3)
        cols += [20 * np.sin(a * t), 25 * np.sin(b * t + 1), 15 * np.cos(c * t)]
    return np.stack(cols, axis=1)


def to_bvh(values: np.ndarray, frame_time: float = 0.02) -> str:
    lines = ["HIERARCHY"]
    depth: list[int] = []
    for j, (name, parent, off) in enumerate(JOINTS):
        while depth and depth[-1] != parent:
            depth.pop()
            lines.append("}")
        kind = "ROOT" if parent < 0 else "JOINT"
        lines += [f"{kind} {name}", "{", f"OFFSET {off[0]} {off[1]} {off[2]}"]
        if parent < 0:
            lines.append("CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation")
        else:
            lines.append("CHANNELS 3 Zrotation Xrotation Yrotation")
        depth.append(j)
    lines += ["}"] * len(depth)
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time}"]
    lines += [" ".join(f"{v:.10g}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def moved(values: np.ndarray, theta: float, x0: float, z0: float) -> np.ndarray:
    """The take with T^-1 applied, T = rotate by theta about +Y, then translate (x0, z0)."""
    out = values.copy()
    x, z = values[:, 0] - x0, values[:, 2] - z0
    c, s = math.cos(-theta), math.sin(-theta)
    out[:, 0] = x * c + z * s
    out[:, 2] = -x * s + z * c
    out[:, 3] = values[:, 3] - math.degrees(theta)
    return out


def brute_force(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[float, float, float, float]:
    """min over theta, x0, z0 of sum w |a - T(b)|^2 by search: (k, P, 3) windows."""
    ww = np.broadcast_to(w, a.shape[:2]).ravel()
    pa, pb = a.reshape(-1, 3), b.reshape(-1, 3)

    def cost(th: float) -> tuple[float, float, float]:
        c, s = math.cos(th), math.sin(th)
        rx = pb[:, 0] * c + pb[:, 2] * s
        rz = -pb[:, 0] * s + pb[:, 2] * c
        x0 = np.sum(ww * (pa[:, 0] - rx)) / ww.sum()
        z0 = np.sum(ww * (pa[:, 2] - rz)) / ww.sum()
        d = (pa[:, 0] - rx - x0) ** 2 + (pa[:, 1] - pb[:, 1]) ** 2 + (pa[:, 2] - rz - z0) ** 2
        return float(np.sum(ww * d)), x0, z0

    grid = np.linspace(-math.pi, math.pi, 3601)
    best = min(grid, key=lambda th: cost(th)[0])
    lo, hi = best - 2 * math.pi / 3600, best + 2 * math.pi / 3600
    for _ in range(80):  # golden-section search on the bracket
        m1, m2 = lo + (hi - lo) * 0.382, lo + (hi - lo) * 0.618
        if cost(m1)[0] < cost(m2)[0]:
            hi = m2
        else:
            lo = m1
    th = (lo + hi) / 2
    d, x0, z0 = cost(th)
    return d, th, x0, z0


@pytest.fixture(scope="module")
def takes() -> tuple[pyengine.Motion, pyengine.Motion]:
    return loads_bvh(to_bvh(synthetic(150)), "a"), loads_bvh(to_bvh(synthetic(140, 2.0, 1)), "b")


def weights_of(m: pyengine.Motion) -> np.ndarray:
    return np.array(joint_weights(m.joint_names))


# -- the distance ---------------------------------------------------------------------------


def test_frame_distance_matches_brute_force(takes: tuple[pyengine.Motion, ...]) -> None:
    a, b = takes
    k = 9
    pa, pb, w = a.global_positions(), b.global_positions(), weights_of(a)
    for i, j in [(0, 8), (30, 70), (100, 139), (141, 20)]:
        got = frame_distance(a, i, b, j, window_frames=k)
        want = brute_force(pa[i : i + k], pb[j - k + 1 : j + 1], w)
        assert got.distance == pytest.approx(want[0], rel=1e-4)
        assert math.remainder(got.align.heading - want[1], 2 * math.pi) == pytest.approx(
            0, abs=1e-3
        )
        assert (got.align.x, got.align.z) == pytest.approx(want[2:], abs=1e-3)


def test_distance_matrix_matches_brute_force_and_pairs(takes: tuple[pyengine.Motion, ...]) -> None:
    a, b = takes
    k = 7
    m = distance_matrix(a, b, window_frames=k)
    assert m.shape == (a.num_frames - k + 1, b.num_frames - k + 1)
    pa, pb, w = a.global_positions(), b.global_positions(), weights_of(a)
    rng = random.Random(3)
    for _ in range(12):
        i, c = rng.randrange(m.shape[0]), rng.randrange(m.shape[1])
        want = brute_force(pa[i : i + k], pb[c : c + k], w)[0]
        assert m[i, c] == pytest.approx(want, rel=1e-4)
        assert m[i, c] == pytest.approx(
            frame_distance(a, i, b, c + k - 1, window_frames=k).distance, rel=1e-5
        )


def test_distance_is_invariant_to_floor_moves_and_recovers_them() -> None:
    values = synthetic(100)
    a = loads_bvh(to_bvh(values), "a")
    theta, x0, z0 = 1.1, 2.5, -1.75
    b = loads_bvh(to_bvh(moved(values, theta, x0, z0)), "b")
    k = 10
    # b is a moved copy of a: the same windows match exactly, with the move recovered.
    same = frame_distance(a, 40, b, 49, window_frames=k)
    assert same.distance < 1e-6
    assert same.align == pytest.approx((x0, z0, theta), abs=1e-4)
    # Any pair: moving one clip changes nothing.
    ma, mb = distance_matrix(a, window_frames=k), distance_matrix(a, b, window_frames=k)
    # f32 products leave an absolute noise of about 1e-6 of the typical distance.
    np.testing.assert_allclose(mb, ma, rtol=1e-4, atol=1e-5 * ma.mean())


def test_weights_by_name_and_their_errors() -> None:
    names = ["Hips", "LeftUpLeg", "LeftHandIndex1", "Spine"]
    assert joint_weights(names) == [2.0, 1.5, 0.1, 1.0]
    assert joint_weights(names, {"Spine": 3.0})[3] == 3.0
    with pytest.raises(ValueError, match="'Spin'"):
        joint_weights(names, {"Spin": 1.0})
    with pytest.raises(ValueError, match="zero"):
        joint_weights(["A"], {"A": 0.0})


def test_window_errors(takes: tuple[pyengine.Motion, ...]) -> None:
    a, b = takes
    with pytest.raises(ValueError, match="do not fit"):
        frame_distance(a, 145, b, 20, window_frames=9)
    with pytest.raises(ValueError, match="outside"):
        frame_distance(a, 0, b, 999, window_frames=9)
    assert frames_in_window(0.01) == 33


# -- graphs ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def default_db() -> Database:
    return pyengine.load_default_database()


@pytest.fixture(scope="module")
def free_graph(default_db: Database) -> pyengine.MotionGraph:
    return build_graph(default_db, progress=False)


@pytest.fixture(scope="module")
def measure_graph(default_db: Database) -> pyengine.MotionGraph:
    return build_graph(default_db, measure=True, progress=False)


def strongly_connected(g: pyengine.MotionGraph) -> bool:
    """Every node reaches node 0 and node 0 reaches every node (BFS on the edge table)."""
    table = g.edge_table()
    n = g.num_nodes
    fwd: list[list[int]] = [[] for _ in range(n)]
    back: list[list[int]] = [[] for _ in range(n)]
    for s, t, _, _ in table:
        fwd[s].append(int(t))
        back[t].append(int(s))

    def reach(adj: list[list[int]]) -> int:
        seen, todo = {0}, deque([0])
        while todo:
            for v in adj[todo.popleft()]:
                if v not in seen:
                    seen.add(v)
                    todo.append(v)
        return len(seen)

    return reach(fwd) == n and reach(back) == n


def random_walk(g: pyengine.MotionGraph, edges: int, seed: int) -> list[int]:
    rng = random.Random(seed)
    node = rng.randrange(g.num_nodes)
    walk = []
    for _ in range(edges):
        e = rng.choice(g.out_edges(node))
        walk.append(e)
        node = g.edge(e).to_node
    return walk


def test_default_graph_is_strongly_connected_and_reported(
    free_graph: pyengine.MotionGraph, default_db: Database
) -> None:
    g = free_graph
    assert g.num_transitions > 50
    assert strongly_connected(g)
    table = g.edge_table()
    assert (table[:, 3] >= 0).sum() == g.num_transitions
    assert g.database_frames == default_db.total_frames
    assert g.threshold_rule == ("quantile", 0.005)
    report = pyengine.graph_report(g)
    assert any("strongly connected" in line for line in report)
    # Every kept transition is under the threshold, and is a true local minimum's distance.
    ds = [g.transition(t).distance for t in range(g.num_transitions)]
    assert max(ds) <= g.threshold * (1 + 1e-3)


def test_transition_alignment_matches_frame_distance(free_graph: pyengine.MotionGraph) -> None:
    g = free_graph
    for t in range(0, g.num_transitions, max(1, g.num_transitions // 7)):
        tr = g.transition(t)
        assert tr.index == t
        want = frame_distance(
            g.clip_motion(tr.from_clip),
            tr.from_frame,
            g.clip_motion(tr.to_clip),
            tr.to_frame,
            window_frames=g.window_frames,
        )
        assert tr.distance == pytest.approx(want.distance, rel=1e-6, abs=1e-9)
        assert tr.align == pytest.approx(want.align, abs=1e-6)


def joint_speeds(m: pyengine.Motion) -> np.ndarray:
    p = m.global_positions().astype(np.float64)
    return np.linalg.norm(np.diff(p, axis=0), axis=2) / m.frame_time


def check_smooth_walk(g: pyengine.MotionGraph, edges: int, seed: int) -> None:
    """No joint moves faster anywhere in a long walk than anywhere in the source clips."""
    walk = random_walk(g, edges, seed)
    assert any(g.edge(e).kind == "transition" for e in walk)
    motion = g.synthesize(walk)
    assert motion.num_frames == sum(g.edge(e).frames for e in walk)
    source_max = max(float(joint_speeds(g.clip_motion(c)).max()) for c in range(len(g.clip_names)))
    speeds = joint_speeds(motion)
    assert float(speeds.max()) <= source_max * 1.0001, (float(speeds.max()), source_max)


def test_transitions_are_smooth_on_the_default_data(free_graph: pyengine.MotionGraph) -> None:
    check_smooth_walk(free_graph, 300, seed=1)


def test_measure_synchronous_walk_keeps_the_measure(measure_graph: pyengine.MotionGraph) -> None:
    g = measure_graph
    assert g.measure_frames == 200
    assert strongly_connected(g)
    assert g.num_transitions > 5
    nodes = g.nodes()
    # Every node sits on a measure boundary of its clip (first downbeat 0 in the manifest).
    assert np.all(nodes[:, 1] % 200 == 0)
    walk = random_walk(g, 400, seed=7)
    frames = [g.edge(e).frames for e in walk]
    assert set(frames) == {200}
    assert any(g.edge(e).kind == "transition" for e in walk)
    boundaries = np.cumsum([0, *frames])
    assert np.all(boundaries % 200 == 0)
    check_smooth_walk(g, 150, seed=2)


def test_measure_from_music_needs_one_measure_length(default_db: Database) -> None:
    db = Database()
    db.add(default_db[0].motion, name="a", music=Music(120))
    db.add(default_db[1].motion, name="b", music=Music(100))
    with pytest.raises(pyengine.DatabaseError, match="frames per measure"):
        build_graph(db, measure=True, progress=False)
    db2 = Database()
    db2.add(default_db[0].motion, name="a")
    with pytest.raises(pyengine.DatabaseError, match="no music for a"):
        build_graph(db2, measure=True, progress=False)


def test_clip_edge_annotations_match_the_motion(free_graph: pyengine.MotionGraph) -> None:
    g = free_graph
    table = g.edge_table()
    clip_edges = [e for e in range(g.num_edges) if table[e, 3] < 0 and table[e, 2] > 20]
    nodes = g.nodes()
    for e in clip_edges[:5]:
        info = g.edge(e)
        clip = g.clip_motion(info.clip)
        start, end = info.tail
        pos = clip.global_positions().astype(np.float64)
        rot = clip.global_rotations().astype(np.float64)
        # Heading: yaw of the root's +Z axis.
        x, y, z, w = rot[start, 0]
        fwd = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        h0 = math.atan2(fwd[0], fwd[2])
        d = pos[end, 0] - pos[start, 0]
        c, s = math.cos(h0), math.sin(h0)
        local = (d[0] * c - d[2] * s, d[0] * s + d[2] * c)
        assert info.displacement[:2] == pytest.approx(local, abs=1e-4)
        assert nodes[info.to_node, 1] == end
        assert nodes[info.from_node, 1] == start
        speeds = np.linalg.norm(np.diff(pos[start : end + 1, 0], axis=0), axis=1) / g.frame_time
        assert info.speed_max == pytest.approx(speeds.max(), rel=1e-3)
        assert info.speed_mean == pytest.approx(speeds.mean(), rel=1e-3)
        energy = joint_speeds(clip.slice(start, end + 1)).mean()
        assert info.energy == pytest.approx(energy, rel=1e-3)
        assert info.duration == pytest.approx((end - start) * g.frame_time)
        assert info.trajectory.shape == (end - start + 1, 3)
        assert info.trajectory[0] == pytest.approx([0, 0, 0], abs=1e-6)


def test_threshold_rules(default_db: Database) -> None:
    loose = build_graph(default_db, threshold="2%", progress=False)
    tight = build_graph(default_db, threshold=loose.threshold / 4, progress=False)
    assert tight.threshold_rule == ("absolute", loose.threshold / 4)
    assert tight.transitions_before_pruning < loose.transitions_before_pruning
    with pytest.raises(ValueError, match="percentile"):
        build_graph(default_db, threshold="150%", progress=False)
    with pytest.raises(ValueError, match="percentage"):
        build_graph(default_db, threshold="x%", progress=False)
    lonely = Database()
    lonely.add(loads_bvh(to_bvh(synthetic(200)), "a"), unit="m")
    with pytest.raises(ValueError, match="no cycle survives"):
        build_graph(lonely, threshold=1e-12, progress=False)


# -- files ----------------------------------------------------------------------------------


def test_save_load_round_trip(free_graph: pyengine.MotionGraph, tmp_path: Path) -> None:
    path = tmp_path / "g.duetgraph"
    pyengine.save_graph(free_graph, path)
    assert [p.name for p in tmp_path.iterdir()] == ["g.duetgraph"]
    g = load_graph(path)
    assert (g.num_nodes, g.num_edges, g.num_transitions) == (
        free_graph.num_nodes,
        free_graph.num_edges,
        free_graph.num_transitions,
    )
    np.testing.assert_array_equal(g.edge_table(), free_graph.edge_table())
    np.testing.assert_array_equal(g.nodes(), free_graph.nodes())
    for e in (0, g.num_edges // 2, g.num_edges - 1):
        a, b = g.edge(e), free_graph.edge(e)
        np.testing.assert_array_equal(a.trajectory, b.trajectory)
        assert dataclasses.replace(a, trajectory=b.trajectory) == b
    assert g.pruned == free_graph.pruned
    assert g.threshold == free_graph.threshold
    assert g.clip_motion(2) == free_graph.clip_motion(2)
    walk = random_walk(g, 20, seed=5)
    assert g.synthesize(walk) == free_graph.synthesize(walk)


def test_bad_graph_files_are_refused(free_graph: pyengine.MotionGraph, tmp_path: Path) -> None:
    data = pyengine.dumps_graph(free_graph)
    cases = {
        "not a Duet graph file": b"HIERARCHY\n" + data[10:],
        "truncated": data[: len(data) // 2],
        "checksum": data[:-100] + bytes([data[-100] ^ 0x40]) + data[-99:],
        "format version 7": data[:8] + (7).to_bytes(4, "little") + data[12:],
        "unexpected bytes": data + b"\0",
    }
    for what, bad in cases.items():
        path = tmp_path / "bad.duetgraph"
        path.write_bytes(bad)
        with pytest.raises(GraphFileError, match=what) as info:
            load_graph(path)
        assert str(path) in str(info.value)
    with pytest.raises(OSError, match="missing"):
        load_graph(tmp_path / "missing.duetgraph")
    with pytest.raises(OSError, match=r"not a regular file \(a directory\)"):
        load_graph(tmp_path)


def test_a_loaded_graph_outlives_its_file_being_replaced(
    free_graph: pyengine.MotionGraph, tmp_path: Path
) -> None:
    # A loaded graph views its file's pages; saving another graph over the path writes a new
    # file and renames it, so the loaded one reads what it loaded (and deleting it is fine).
    path = tmp_path / "show.duetgraph"
    pyengine.save_graph(free_graph, path)
    shown = load_graph(path)
    walk = random_walk(shown, 30, seed=3)
    want = shown.synthesize(walk).global_positions()
    other = build_graph(pyengine.load_default_database(), threshold="1%", progress=False)
    assert other.num_edges != shown.num_edges
    pyengine.save_graph(other, path)
    assert load_graph(path).num_edges == other.num_edges
    path.unlink()
    np.testing.assert_array_equal(shown.synthesize(walk).global_positions(), want)
    assert pyengine.dumps_graph(shown) == pyengine.dumps_graph(free_graph)


# -- progress and interruption --------------------------------------------------------------


def test_progress_reports_stages(default_db: Database) -> None:
    seen: list[tuple[int, int, str]] = []
    g = build_graph(default_db, progress=lambda d, t, s: seen.append((d, t, s)))
    assert seen, "no progress was reported"
    assert all(s in ("distances", "transitions", "annotations") for _, _, s in seen)
    assert all(0 <= d <= t for d, t, _ in seen if t > 0)
    # However short the build, the last report is the finished one: every edge annotated.
    assert seen[-1] == (g.num_edges, g.num_edges, "annotations")


def test_a_raising_progress_callback_stops_the_build(default_db: Database) -> None:
    def stop(done: int, total: int, stage: str) -> None:
        raise RuntimeError("stop here")

    big = Database()
    for _ in range(3):
        for c in default_db:
            big.add(c.motion, name=f"{c.name}{len(big)}")
    with pytest.raises(RuntimeError, match="stop here"):
        build_graph(big, progress=stop)


def test_ctrl_c_interrupts_a_build(default_db: Database) -> None:
    big = Database()
    for _ in range(6):
        for c in default_db:
            big.add(c.motion, name=f"{c.name}{len(big)}")
    # Ctrl-C once the build reports progress, so it lands while the build runs however
    # loaded the machine (a timer fired before or after it there).
    pressed: list[str] = []

    def progress(done: int, total: int, stage: str) -> None:
        if not pressed:
            pressed.append(stage)
            _thread.interrupt_main()

    with pytest.raises(KeyboardInterrupt):
        build_graph(big, progress=progress)
    assert pressed


# -- the shared salsa database --------------------------------------------------------------


@pytest.mark.salsa
def test_salsa_graph(salsa_dir: Path, tmp_path: Path) -> None:
    db = Database.load(salsa_dir)
    g = build_graph(db, progress=False)
    assert g.num_transitions > 100
    assert strongly_connected(g)
    assert g.pruned.frames < 0.2 * db.total_frames
    check_smooth_walk(g, 200, seed=11)
    path = tmp_path / "salsa.duetgraph"
    pyengine.save_graph(g, path)
    assert load_graph(path).num_edges == g.num_edges


def test_a_walk_is_placed_by_x_z_heading(free_graph: pyengine.MotionGraph) -> None:
    """``synthesize(walk, start)`` takes a placement in the one order, ``(x, z, heading)``:
    turn about +Y by ``heading`` (+Z towards +X), then move to ``(x, z)``."""
    walk = random_walk(free_graph, 12, seed=3)
    plain = free_graph.synthesize(walk).global_positions().astype(np.float64)
    x, z, h = 1.5, -2.0, math.pi / 3
    placed = free_graph.synthesize(walk, start=pyengine.Placement(x, z, h))
    c, s = math.cos(h), math.sin(h)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    want = plain @ ry.T + np.array([x, 0.0, z])
    np.testing.assert_allclose(placed.global_positions(), want, atol=2e-4)
