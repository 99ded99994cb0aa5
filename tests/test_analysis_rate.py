"""An analysis rate: the search on every s-th frame, refined at the full rate. Every
transition it finds is one the full search finds (same pair, same distance); the share it
keeps is measured against the full search on the embedded data and on salsa."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine import build_graph
from pyengine.cli import main
from pyengine.library.graph import analysis_report, analysis_stride, graph_report

if TYPE_CHECKING:
    from pathlib import Path


@pytest.fixture(scope="module")
def default_db() -> pyengine.Database:
    return pyengine.load_default_database()


def test_coarse_minima_are_full_rate_minima(default_db: pyengine.Database) -> None:
    full = build_graph(default_db, progress=False)
    coarse = build_graph(default_db, progress=False, analysis_rate=50, threshold=full.threshold)
    assert coarse.analysis_stride == 2
    f, c = full.search_candidates(), coarse.search_candidates()
    assert f is not None
    assert c is not None
    every = {(int(a), int(b)): d for a, b, d in f.minima()}
    found = c.minima()
    assert len(found) > 500
    # Each is a minimum of the full search, with the full search's distance to the bit.
    for a, b, d in found:
        assert every[(int(a), int(b))] == d
    # The distance histogram (for percentile thresholds) stands in for the full one.
    q_full = build_graph(default_db, progress=False).threshold
    q_coarse = build_graph(default_db, progress=False, analysis_rate=50).threshold
    assert q_coarse == pytest.approx(q_full, rel=0.1)
    assert any("every 2nd frame" in line for line in graph_report(coarse))
    assert not coarse.extendable


def test_the_report_on_the_embedded_data(default_db: pyengine.Database) -> None:
    r = analysis_report(default_db, 50)
    assert r.stride == 2
    assert r.extra == 0
    assert r.full > 1000
    assert r.kept_share >= 0.9  # measured 92.0%
    assert r.kept + r.missed == r.full
    assert "keeps" in r.lines()[1]


def test_analysis_rates_that_do_not_fit_are_refused(default_db: pyengine.Database) -> None:
    k = 33
    assert analysis_stride(100.0, None, k) == 1
    assert analysis_stride(100.0, 30, k) == 3
    with pytest.raises(ValueError, match="too coarse"):
        analysis_stride(100.0, 2, k)
    with pytest.raises(ValueError, match="positive"):
        analysis_stride(100.0, 0, k)
    with pytest.raises(ValueError, match="free graphs"):
        build_graph(default_db, measure=True, analysis_rate=50, progress=False)
    coarse = build_graph(default_db, analysis_rate=50, progress=False)
    with pytest.raises(ValueError, match="one frame in 2"):
        pyengine.extend_graph(coarse, default_db, progress=False)


def test_duet_build_analysis_rate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "coarse.duetgraph"
    assert main(["build", "-q", "--analysis-rate", "50", "-o", str(out)]) == 0
    assert "every 2nd frame" in capsys.readouterr().out
    assert pyengine.load_graph(out).analysis_stride == 2


def test_salsa_at_30_fps_keeps_95_percent(salsa_dir: Path) -> None:
    r = analysis_report(pyengine.Database.load(salsa_dir), 30)
    assert r.stride == 4
    assert r.extra == 0
    assert r.kept_share >= 0.95, r.lines()  # measured 96.9%
    assert np.isfinite(r.threshold)
