"""Telling dance styles apart from the qualities of movement (issue 15): windows of the
embedded takes and of the salsa takes, each take classified by a model fit without it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import _core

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
    assert _core.style_features(q[:10], m.frame_time).shape == (0, 8)
    with pytest.raises(ValueError, match="window 0 s is not a duration"):
        _core.style_features(q, m.frame_time, 0.0)


def test_the_model_is_the_nearest_centroid() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal([0, 0, 0, 0, 1, 1, 1, 1], 0.1, size=(20, 8))
    b = rng.normal([1, 3, 0, 0, 1, 1, 1, 1], 0.1, size=(20, 8))
    model = _core.StyleModel(["a"] * 20 + ["b"] * 20, np.vstack([a, b]))
    assert model.names == ["a", "b"]
    scale = np.vstack([a, b]).std(axis=0)
    for x in rng.normal([0.6, 1.5, 0, 0, 1, 1, 1, 1], 0.5, size=(50, 8)):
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
