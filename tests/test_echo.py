"""The `echo` mode (issue 15): the performer replays a phrase of a database take, stands
still, and the dancer answers with the nearest phrase of its database, walks there and plays
it. The phrase feature is checked against a numpy reading of its definition, and retrieval
against brute force."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import pyengine
from pyengine import _core
from tests.conftest import telemetry
from tests.reference import girdle_pairs, rest_of


def landmarks(names: list[str]) -> tuple[list[int], np.ndarray]:
    """Pelvis, head, hands and feet (left before right); the hips' and shoulders' twins."""

    def find(word: str, side: str) -> int:
        for i, n in enumerate(names):
            low = n.lower()
            fine = any(f in low for f in ("thumb", "index", "toe", "end", "eye"))
            if word in low and not fine and (low.startswith(side) or n.startswith(side.upper())):
                return i
        raise LookupError(word)

    head = next(i for i, n in enumerate(names) if "head" in n.lower())
    marks = [0, head, find("hand", "l"), find("hand", "r"), find("foot", "l"), find("foot", "r")]
    return marks, girdle_pairs(names)


def numpy_feature(m: _core.Motion, end: int, window: float) -> np.ndarray:
    """The phrase feature by its definition: six landmarks at ten instants over the window,
    relative to the pelvis on the floor and the front at the end, over the rest height."""
    pos = m.global_positions().astype(np.float64)
    marks, pairs = landmarks(m.joint_names)
    rest = rest_of(m)
    size = rest[:, 1].max() - rest[:, 1].min()
    lr = pos[end, pairs[:, 1]].sum(axis=0) - pos[end, pairs[:, 0]].sum(axis=0)
    front = np.cross([0.0, 1.0, 0.0], [lr[0], 0.0, lr[2]])
    h = math.atan2(front[0], front[2])
    c, s = math.cos(h), math.sin(h)
    # Rotating by -h about +Y takes (x, z) to (x cos h - z sin h, x sin h + z cos h).
    origin = np.array([pos[end, 0, 0], 0.0, pos[end, 0, 2]])
    out = []
    for k in range(10):
        f = end - round(window * (9 - k) / 9 / m.frame_time)
        for j in marks:
            x, y, z = pos[f, j] - origin
            out += [(x * c - z * s) / size, y / size, (x * s + z * c) / size]
    return np.array(out)


def test_the_phrase_feature_is_its_definition() -> None:
    db = pyengine.load_default_database()
    m = db["party"].motion
    index = _core.PhraseIndex([m], 2.0)
    assert len(index) == m.num_frames - 200
    for end in (200, 451, m.num_frames - 1):
        got = index.feature(m, end)
        assert got is not None
        assert got.shape == (_core.PHRASE_FEATURE,)
        np.testing.assert_allclose(got, numpy_feature(m, end, 2.0), atol=2e-5)
    assert index.feature(m, 150) is None, "before a whole window"


def test_retrieval_is_the_brute_force_nearest() -> None:
    db = pyengine.load_default_database()
    motions = [t.motion for t in db]
    index = _core.PhraseIndex(motions, 1.0)
    rng = np.random.default_rng(4)
    # Every phrase of two takes, in numpy; queries are phrases of a third take.
    feats, at = [], []
    for c in (0, 4):
        for f in range(100, motions[c].num_frames):
            feats.append(index.feature(motions[c], f))
            at.append((c, f))
    rows = np.array(feats)
    small = _core.PhraseIndex([motions[0], motions[4]], 1.0)
    for _ in range(5):
        f = int(rng.integers(100, motions[2].num_frames))
        q = index.feature(motions[2], f)
        d = np.linalg.norm(rows - q, axis=1)
        want = at[int(np.argmin(d))]
        clip, start, end, dist = small.nearest(q, 1)[0]
        assert ((0, 4)[clip], end) == want
        assert start == end - 100
        assert dist == pytest.approx(d.min(), rel=1e-3, abs=1e-4)
    with pytest.raises(ValueError, match="has 180 numbers, got 3"):
        index.nearest(np.zeros(3, dtype=np.float32))


@dataclass
class Query:
    take: str
    start: int
    answer: pyengine.records.Answer | None
    played: float
    """Share of the phrase's frames the dancer played within the wait."""


def call_and_response(
    db: pyengine.Database, graph: pyengine.MotionGraph, queries: int, seed: int
) -> list[Query]:
    """The performer replays 3 s of a random take (turned, and moved to a corner of the
    stage), then holds its last pose for 12 s; each query records the answer and how much of
    it the dancer played."""
    takes = {t.name: t.motion for t in db}
    rng = np.random.default_rng(seed)
    eng = pyengine.Engine(graph, seed=seed, start=(2.5, 1.5, 0.0))
    eng.set_mode("echo")
    first = next(iter(takes.values()))
    eng.set_performer_body(first.joint_names, rest_of(first))
    fps = round(1 / graph.frame_time)
    win = round(2.0 * fps)
    edges = graph.edge_table()
    out = []
    # Each take's frames the graph plays (its clip edges): the material a replay is of.
    covered = {n: np.zeros(m.num_frames, dtype=bool) for n, m in takes.items()}
    for i in range(graph.num_edges):
        e = graph.edge(i)
        if e.kind == "clip":
            covered[graph.clip_names[e.clip]][e.tail[0] : e.tail[1]] = True
    while len(out) < queries:
        name = str(rng.choice(list(takes)))
        pos = takes[name].global_positions()
        end = int(rng.integers(win + fps, len(pos) - 1))
        # A phrase ends where the performer last moves: the replay ends moving (its last
        # frames faster than stillness, 0.1 body sizes a second), or its phrase would end
        # before the replay does.
        marks, _ = landmarks(takes[name].joint_names)
        size = np.ptp(rest_of(takes[name])[:, 1])
        step = np.linalg.norm(pos[end - 4 : end + 1, marks] - pos[end - 5 : end, marks], axis=2)
        moving = step.mean(axis=1) / size * fps > 0.2
        if not covered[name][end - win : end].all() or not moving.all():
            continue
        seg = pos[end - 3 * fps + 1 : end + 1]
        yaw = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        turn = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]], dtype=np.float32)
        seg = (seg - seg[-1, 0] * [1, 0, 1]) @ turn + np.array([-3.6, 0, -2.6], dtype=np.float32)
        for p in seg:
            eng.set_performer(pose=p)
            eng.step(1)
        asked_after = eng.step(0).time - 0.1
        answer = None
        played: set[int] = set()
        for _ in range(12 * fps):
            eng.set_performer(pose=seg[-1])
            snap = eng.step(1)
            a = snap.answer
            if answer is None and a is not None and a.asked > asked_after:
                answer = a
            if answer is not None and snap.clip == answer.clip:
                # The take's frame shown: the edge's tail ends where it ends.
                e = edges[snap.edge]
                frame = int(graph.edge(snap.edge).tail[1] - e[2] + snap.frame)
                if answer.start <= frame <= answer.end:
                    played.add(frame)
        share = 0.0 if answer is None else len(played) / (answer.end - answer.start + 1)
        out.append(Query(name, end - win, answer, share))
    return out


def check(results: list[Query], retrieved: float, answered: float) -> None:
    exact = [q.answer is not None and q.answer.clip == q.take for q in results]
    near = [
        e and q.answer is not None and abs(q.answer.start - q.start) <= 5
        for e, q in zip(exact, results, strict=True)
    ]
    assert np.mean(near) >= retrieved, [(q.take, q.start, q.answer) for q in results]
    # The answer danced: a walk there and at least half the phrase itself, not a label.
    assert np.mean([q.played >= 0.5 for q in results]) >= answered, [q.played for q in results]


def test_echo_answers_with_the_phrase_danced() -> None:
    # The target: the answer starts within 5 frames of the replayed material's own
    # in 90% of queries. Measured, embedded graph, 30 queries, seeds 0 / 1 / 2 / 3: 100%
    # each; the dancer danced at least half the phrase in 53% / 73% / 87% / 70% of them (the
    # rest were turned away because the way there, or the phrase itself placed where the
    # dancer stood, would leave the stage or come within 1 m of the performer: keeping clear
    # wins). That share swings with the seed and with small changes of the graph (the same
    # seeds gave 93% / 63% / 87% on the graph before its search became symmetric), so it is
    # pooled over three seeds.
    db = pyengine.load_default_database()
    graph = pyengine.build_graph(db, progress=False)
    pooled = [q for seed in (0, 1, 2) for q in call_and_response(db, graph, 20, seed)]
    check(pooled, retrieved=0.9, answered=0.6)


def test_salsa_echo(salsa_dir: object, salsa_graph: pyengine.MotionGraph) -> None:
    from pathlib import Path

    db = pyengine.Database.load(Path(str(salsa_dir)))
    check(call_and_response(db, salsa_graph, 20, 1), retrieved=0.9, answered=0.75)


def test_the_monitor_shows_the_answer() -> None:
    import dataclasses
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.records import Answer, PerformerState

    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    eng = pyengine.Engine(graph, seed=0)
    eng.set_performer((-2.0, -1.0))
    snap = eng.step(1)
    perf = snap.performer
    assert isinstance(perf, PerformerState)
    tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
    for joined, state in ((None, "on the way to"), (452, "answering with")):
        answer = Answer("party", 450, 650, 0.0123, 3.0, joined)
        console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
        console.print(monitor.render(dataclasses.replace(snap, answer=answer), tel, 120, 30))
        assert f"{state} party 450-650  (distance 0.01)" in console.export_text()


def test_no_answer_without_the_performers_pose() -> None:
    db = pyengine.load_default_database()
    graph = pyengine.build_graph(db, progress=False)
    eng = pyengine.Engine(graph, seed=0)
    eng.set_mode("echo", window=1.0)
    eng.set_performer((-2.0, -1.0))
    snap = eng.step(300)
    assert snap.answer is None
    reasons = [d["reason"] for d in [eng._sim.last_decision()] if d is not None]
    assert reasons
    assert "pose is not known" in reasons[0]
    with pytest.raises(ValueError, match="window"):
        eng.set_mode("echo", window=0.0)
