"""The `partner` mode (issue 15): a band of distances from the performer, facing them. The
dancer's front is measured here from its joint positions (the hips' and shoulders' left-right
axis), not read from the core."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from rich.console import Console

import pyengine
from frontends import monitor
from tests.conftest import telemetry
from tests.reference import front, girdle_pairs


def circling(t: float) -> tuple[float, float]:
    """A performer who walks a 1.5 m circle at 0.5 m/s for 20 s, then stands for 10 s."""
    c = t % 30.0
    s = min(c, 20.0) * 0.5 / 1.5
    return 1.5 * math.cos(s) - 0.5, 1.5 * math.sin(s)


def partner_run(
    graph: pyengine.MotionGraph, mode: str, seed: int, minutes: float, **params: float
) -> tuple[float, float, float, float]:
    """Shares of the time in the band, facing within 45 degrees, within min_distance, and
    the largest difference between the core's facing and the one measured here (``params``
    go to the mode)."""
    eng = pyengine.Engine(graph, seed=seed, start=(2.5, 1.5, 0.0))
    eng.set_mode(mode, **params)
    pairs = girdle_pairs(graph.joint_names)
    n = round(minutes * 600)
    band = face = close = 0
    agree = []
    for i in range(n):
        x, z = circling(i * 0.1)
        eng.set_performer((x, z))
        s = eng.step(10)
        d = math.hypot(s.root[0] - x, s.root[2] - z)
        band += 1.2 <= d <= 2.5
        close += d < 1.0
        want = math.atan2(x - s.root[0], z - s.root[2])
        off = abs((front(s.positions, pairs) - want + math.pi) % (2 * math.pi) - math.pi)
        face += off <= math.pi / 4
        assert s.facing is not None
        agree.append(abs((off - s.facing + math.pi) % (2 * math.pi) - math.pi))
    return band / n, face / n, close / n, float(np.percentile(agree, 95))


def test_partner_keeps_the_band_and_faces_the_performer(graph: pyengine.MotionGraph) -> None:
    # The targets: 90% in the band, 70% facing within 45 degrees. Measured over 10
    # minutes, seeds 0 / 1 / 2, embedded graph: band 0.992 / 0.993 / 0.990, facing 0.92 /
    # 0.93 / 0.95; by the moves alone (steer=0, no slide back into the band) band 0.85 / 0.86
    # / 0.86; salsa graph band 0.986 / 0.990 / 0.982, facing 0.91 / 0.91 / 0.89. Random: band
    # 0.42-0.47, facing 0.23-0.27; avoid 0.26-0.39 and 0.24-0.26.
    band, face, close, agree = partner_run(graph, "partner", 0, 10)
    mband, _, _, _ = partner_run(graph, "partner", 0, 10, steer=0.0)
    rband, rface, _, _ = partner_run(graph, "random", 0, 10)
    assert band >= 0.95, band
    assert face >= 0.8, face
    assert band > mband + 0.05, (band, mband)
    assert band > rband + 0.3, (band, rband)
    assert face > rface + 0.45, (face, rface)
    assert close < 0.01, close
    # The core's facing is the one measured here from the joints.
    assert agree < 1e-3, agree


def test_the_partner_turns_its_body_and_keeps_its_path(graph: pyengine.MotionGraph) -> None:
    # The turn rotates the shown body about its root; the root's path, and so every decision,
    # is the moves' own: the same with the turn as without it, and with the slide as well
    # (which reads the path, not the turned body).
    runs = {}
    for turn, steer in ((0.0, 0.0), (60.0, 0.0), (0.0, 0.8), (60.0, 0.8)):
        eng = pyengine.Engine(graph, seed=2, start=(2.5, 1.5, 0.0))
        eng.set_mode("partner", turn=turn, steer=steer)
        pairs = girdle_pairs(graph.joint_names)
        roots, offs, edges = [], [], []
        for i in range(1200):
            x, z = circling(i * 0.1)
            eng.set_performer((x, z))
            s = eng.step(10)
            roots.append(s.root)
            edges.append(s.edge)
            want = math.atan2(x - s.root[0], z - s.root[2])
            offs.append(abs((front(s.positions, pairs) - want + math.pi) % (2 * math.pi) - math.pi))
        runs[turn, steer] = (np.array(roots), np.array(offs), edges)
    (r0, off0, e0), (r1, off1, e1) = runs[0.0, 0.0], runs[60.0, 0.0]
    assert e0 == e1
    assert runs[0.0, 0.8][2] == runs[60.0, 0.8][2]
    # Within what the foot locker shifts the pelvis by to keep the turned feet planted
    # (measured: median 0, 95th percentile 5 mm, 99th 11 mm, worst 33 mm; with the slide,
    # whose planted feet the locker holds too, the 95th percentile is 16 mm).
    shift = np.linalg.norm(r1 - r0, axis=1)
    assert np.percentile(shift, 95) < 0.01, np.percentile(shift, 95)
    assert shift.max() < 0.06, shift.max()
    # Facing within 45 degrees: more often, and never turned past the limit from the move.
    assert np.mean(off1 <= math.pi / 4) > np.mean(off0 <= math.pi / 4) + 0.15
    with pytest.raises(ValueError, match="turn"):
        pyengine.Engine(graph).set_mode("partner", turn=-1.0)


def test_salsa_partner(salsa_graph: pyengine.MotionGraph) -> None:
    band, face, _, agree = partner_run(salsa_graph, "partner", 1, 10)
    assert band >= 0.95, band
    assert face >= 0.8, face
    assert agree < 1e-3, agree


def test_the_performers_facing_is_read_from_their_pose(graph: pyengine.MotionGraph) -> None:
    db = pyengine.load_default_database()
    take = db["party"].motion
    rest = take.global_positions()[0]
    eng = pyengine.Engine(graph, seed=3, start=(0.0, 2.0, 0.0))
    eng.set_performer_body(take.joint_names, rest)
    pairs = girdle_pairs(take.joint_names)
    base = front(rest, pairs)
    for yaw in (0.0, 1.0, math.pi / 2, 3.0):
        # The performer at the origin, turned so their front is `yaw` off facing the dancer.
        dancer = eng.step(1).root
        to_dancer = math.atan2(dancer[0], dancer[2])
        turn = to_dancer + yaw - base
        c, s = math.cos(turn), math.sin(turn)
        pose = rest - rest[0] * [1.0, 0.0, 1.0]
        pose = pose @ np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]], dtype=np.float32)
        eng.set_performer(pose=pose)
        snap = eng.step(1)
        assert snap.performer is not None
        assert snap.performer.facing is not None
        dancer = snap.root
        want = abs(
            (front(pose, pairs) - math.atan2(dancer[0], dancer[2]) + math.pi) % (2 * math.pi)
            - math.pi
        )
        assert snap.performer.facing == pytest.approx(want, abs=1e-4)
        assert snap.performer.facing == pytest.approx(yaw, abs=0.05)
        # The monitor shows both.
        assert snap.facing is not None
        tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
        console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
        console.print(monitor.render(snap, tel, 120, 30))
        text = console.export_text()
        assert f"dancer {math.degrees(snap.facing):3.0f}° off" in text
        assert f"performer {math.degrees(snap.performer.facing):3.0f}° off" in text
    eng.set_performer()
    assert eng.step(1).facing is None


def test_the_band_must_be_a_band(graph: pyengine.MotionGraph) -> None:
    eng = pyengine.Engine(graph, seed=0)
    with pytest.raises(ValueError, match="near = 3 m must be less than far = 2"):
        eng.set_mode("partner", near=3.0, far=2.0)
    eng.set_mode("partner", near=0.5, far=4.0)
    assert eng.mode_params["near"] == 0.5
