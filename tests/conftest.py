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
