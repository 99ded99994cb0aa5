"""Shared fixtures: paths to the shared real data (tests skip cleanly when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

import pyengine

ROOT = Path(__file__).resolve().parents[1]
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa"


@pytest.fixture
def salsa_dir() -> Path:
    if not SALSA.is_dir() or not any(SALSA.glob("*.bvh")):
        pytest.skip("CMU salsa data not present at ../shared/data/bvh/cmu-salsa")
    return SALSA


@pytest.fixture(scope="session")
def salsa_graph() -> pyengine.MotionGraph:
    """The free graph of the whole salsa database (built once for every test that needs it)."""
    if not SALSA.is_dir() or not any(SALSA.glob("*.bvh")):
        pytest.skip("CMU salsa data not present at ../shared/data/bvh/cmu-salsa")
    return pyengine.build_graph(pyengine.Database.load(SALSA), progress=False)


def _load_music() -> object:
    """``data/music.py``, the generator of drum tracks whose beats are known."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("duet_data_music", ROOT / "data" / "music.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


music = _load_music()
"""The drum-track generator (`music.drum_track`, `music.beat_times`)."""


@pytest.fixture(scope="session")
def measure_graph() -> pyengine.MotionGraph:
    """The embedded data's measure-synchronous graph (120 BPM, 200 frames a measure)."""
    return pyengine.build_graph(pyengine.load_default_database(), measure=True, progress=False)
