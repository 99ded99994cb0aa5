"""Telling dance styles apart from the qualities of movement (issue 15): windows of the
embedded takes and of the salsa takes, each take classified by a model fit without it; and
the `style` mode, which recognises the style a performer dances among the graph's clips'
tags and prefers moves of it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
import pyengine.library.data
from pyengine import _core
from tests.conftest import telemetry
from tests.reference import rest_of

if TYPE_CHECKING:
    from pathlib import Path


def numpy_features(q: np.ndarray, dt: float, window: float, hop: float) -> np.ndarray:
    """The definition: the mean and the spread of each quality over each window."""
    n, h = round(window / dt), round(hop / dt)
    out = [
        np.concatenate([q[s : s + n].mean(axis=0), q[s : s + n].std(axis=0)])
        for s in range(0, len(q) - n + 1, h)
    ]
    return np.array(out)


def test_the_style_feature_is_its_definition() -> None:
    m = pyengine.load_default_database()["party"].motion
    q = m.qualities()
    got = _core.style_features(q, m.frame_time, 4.0, 1.5)
    np.testing.assert_allclose(got, numpy_features(q, m.frame_time, 4.0, 1.5), rtol=1e-9)
    assert _core.style_features(q[:10], m.frame_time).shape == (0, 2 * len(_core.QUALITY_NAMES))
    with pytest.raises(ValueError, match="window 0 s is not a duration"):
        _core.style_features(q, m.frame_time, 0.0)


def test_the_model_is_the_nearest_centroid() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal([0, 0, 0, 0, 0, 1, 1, 1, 1, 1], 0.1, size=(20, 10))
    b = rng.normal([1, 3, 0, 0, 2, 1, 1, 1, 1, 1], 0.1, size=(20, 10))
    model = _core.StyleModel(["a"] * 20 + ["b"] * 20, np.vstack([a, b]))
    assert model.names == ["a", "b"]
    scale = np.vstack([a, b]).std(axis=0)
    for x in rng.normal([0.6, 1.5, 0, 0, 1, 1, 1, 1, 1, 1], 0.5, size=(50, 10)):
        d = [np.linalg.norm((x - c.mean(axis=0)) / scale) for c in (a, b)]
        name, confidence = model.classify(x)
        assert name == "ab"[int(np.argmin(d))]
        assert confidence == pytest.approx((max(d) - min(d)) / (max(d) + min(d)), rel=1e-9)
    with pytest.raises(ValueError, match="3 labels for 40 feature rows"):
        _core.StyleModel(["a", "b", "c"], np.vstack([a, b]))


def test_embedded_and_salsa_windows_are_told_apart(salsa_dir: Path) -> None:
    # The target: 90%. Measured: 126 windows of 4 s every 2 s, leave-one-take-out:
    # all right.
    takes = [("embedded", t) for t in pyengine.load_default_database()]
    takes += [("salsa", t) for t in pyengine.Database.load(salsa_dir)]
    feats = [
        (style, t.name, _core.style_features(t.motion.qualities(), t.motion.frame_time))
        for style, t in takes
    ]
    right = total = 0
    for i, (style, _, f) in enumerate(feats):
        rest = [x for j, x in enumerate(feats) if j != i]
        labels = [s for s, _, g in rest for _ in range(len(g))]
        model = _core.StyleModel(labels, np.vstack([g for _, _, g in rest]))
        for x in f:
            right += model.classify(x)[0] == style
            total += 1
    assert total > 100
    assert right / total >= 0.9, (right, total)


def dance_styles(mode: str, seed: int, minutes: float = 3.0) -> tuple[float, float]:
    """The performer dances takes the graph does not hold (the music database's, after their
    count-in): 30 s of one led by the feet, then 30 s of one led by the arms, and so on.
    Returns the share of ticks the style was recognised right and the share the dancer
    played a move of the performer's style, from 6 s into each passage (a 4 s window and a
    second to switch)."""
    graph = pyengine.library.data.default_graph()
    music = pyengine.Database.load(pyengine.default_data_dir() / "music")
    takes = {"steps": music["clap_and_walk"].motion, "arms": music["clap_and_bounce"].motion}
    eng = pyengine.Engine(graph, seed=seed, start=(2.0, 1.0, 0.0))
    eng.set_mode(mode)
    eng.set_performer_body(takes["steps"].joint_names, rest_of(takes["steps"]))
    fps = round(1 / graph.frame_time)
    style_of = dict(zip(graph.clip_names, graph.clip_styles, strict=True))
    right, matched = [], []
    for k in range(int(minutes * 2)):
        want = ("steps", "arms")[k % 2]
        pos = takes[want].global_positions()[5 * fps :]
        loop = np.concatenate([pos, pos[::-1]])  # forward then back: no jump at the loop
        at = np.array([-3.0, 0.0, -2.0], dtype=np.float32) - loop[0, 0] * [1, 0, 1]
        for i in range(30 * fps):
            eng.set_performer(pose=loop[i % len(loop)] + at)
            snap = eng.step(1)
            if i >= 6 * fps:
                right.append(snap.style is not None and snap.style.style == want)
                matched.append(style_of[snap.clip] == want)
    return float(np.mean(right)), float(np.mean(matched))


def test_the_style_mode_dances_the_performers_style() -> None:
    # Measured, seeds 0 / 1 / 2 (3 minutes): recognised right 82% of the time (the walking
    # take's side steps and turn read as the arms' style in some windows); the dancer in
    # the performer's style 70 / 75 / 82% of the time, against 54 / 53 / 43% in random (on
    # the graph before its search became symmetric, a few transitions apart: 85 / 78 / 74%
    # against 47 / 53 / 54%, and 51 / 47 / 58% in avoid).
    # One seed swings by 0.1, so three are pooled (means: 82%, 76% against 50%).
    runs = [(dance_styles("style", s), dance_styles("random", s)[1]) for s in (0, 1, 2)]
    right = float(np.mean([r[0][0] for r in runs]))
    styled = float(np.mean([r[0][1] for r in runs]))
    random = float(np.mean([r[1] for r in runs]))
    assert right >= 0.75, right
    assert styled >= 0.7, styled
    assert styled >= random + 0.2, (styled, random)


def test_the_style_mode_without_tags_says_so() -> None:
    db = pyengine.load_default_database()
    untagged = pyengine.Database(db.frame_time)
    for t in list(db)[:3]:
        untagged.add(t.motion, name=t.name)
    graph = pyengine.build_graph(untagged, progress=False)
    assert graph.clip_styles == [None, None, None]
    eng = pyengine.Engine(graph, seed=0)
    eng.set_mode("style")
    eng.step(400)
    d = eng._sim.last_decision()
    assert d is not None
    assert "no clip of the graph has a style tag" in d["reason"]
    assert eng.step(0).style is None


def test_styles_come_from_the_manifest_and_stay_in_the_graph(tmp_path: Path) -> None:
    import shutil

    src = pyengine.default_data_dir()
    for name in ("party", "travel"):
        shutil.copy(src / f"{name}.bvh", tmp_path)
    manifest = tmp_path / "manifest.toml"
    base = '[[clip]]\nfile = "party.bvh"\nunit = "cm"\n{}\n[[clip]]\nfile = "travel.bvh"\n'
    manifest.write_text(base.format('style = " arms "'))
    db = pyengine.Database.load(manifest)
    assert [c.style for c in db] == ["arms", None]
    assert any("style arms" in line for line in db.report())
    graph = pyengine.build_graph(db, progress=False)
    assert graph.clip_styles == ["arms", None]
    back = pyengine.load_graph(_save(graph, tmp_path / "g.duetgraph"))
    assert back.clip_styles == ["arms", None]
    assert "styles: arms (1 clip); 1 untagged" in pyengine.graph_report(back)
    for bad, what in (("style = 3", "style = 3"), ('style = ""', "style = ''")):
        manifest.write_text(base.format(bad))
        with pytest.raises(pyengine.DatabaseError, match=f"number 1 has {what}, not a style"):
            pyengine.Database.load(manifest)
    clips = [(c.name, c.motion) for c in db]
    weights = [1.0] * db.clips[0].motion.num_joints
    with pytest.raises(ValueError, match="1 style tags for 2 clips"):
        _core.build_graph(clips, 33, weights, ("quantile", 0.01), 33, styles=["arms"])


def _save(graph: pyengine.MotionGraph, path: Path) -> Path:
    pyengine.save_graph(graph, path)
    return path


def test_the_monitor_shows_the_style() -> None:
    import dataclasses
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.records import RecognisedStyle

    eng = pyengine.Engine(pyengine.library.data.default_graph(), seed=0)
    eng.set_performer((-2.0, -1.0))
    snap = dataclasses.replace(eng.step(1), style=RecognisedStyle("arms", 0.125))
    tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
    console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, 120, 30))
    assert "arms  (confidence 0.12)" in console.export_text()
