"""Shared fixtures: the embedded data's graphs built once, a plain telemetry record, and the
shared real data (tests that need it skip cleanly when it is absent)."""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import tempfile
from pathlib import Path

import pytest

import pyengine
from pyengine import _core
from pyengine.records import Telemetry

ROOT = Path(__file__).resolve().parents[1]

# Graphs the tests build and cache go to a folder of the session's (the commands they start
# inherit it), never into the user's own cache.
if "DUET_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="duet-test-cache-")
    os.environ["DUET_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
SALSA = ROOT.parent / "shared" / "data" / "bvh" / "cmu-salsa"

# A suite started as a background job of a shell without job control inherits SIGINT
# ignored, and so would every command it starts (Python keeps an ignored SIGINT ignored):
# the tests of Ctrl-C need it delivered as at a terminal. A handler (unlike SIG_IGN) is
# reset to the default in every command started, which then installs its own.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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
def graph() -> pyengine.MotionGraph:
    """The embedded data's free graph, built once for the session (a test module that needs
    another graph defines its own ``graph``)."""
    return pyengine.build_graph(pyengine.load_default_database(), progress=False)


@pytest.fixture(scope="session")
def measure_graph() -> pyengine.MotionGraph:
    """The embedded data's measure-synchronous graph (120 BPM, 200 frames a measure)."""
    return pyengine.build_graph(pyengine.load_default_database(), measure=True, progress=False)


def telemetry(**kw: object) -> Telemetry:
    """A telemetry record with plain values, ``kw`` replacing any of them."""
    base: dict[str, object] = {
        "target_rate": 100.0,
        "actual_rate": 99.0,
        "paused": False,
        "stage": (8.0, 6.0),
        "beats_per_measure": None,
        "parents": (-1, 0),
        "performer_parents": None,
        "natnet": None,
        "source": "none",
        "downstage": tuple(_core.DOWNSTAGE),
    }
    base.update(kw)
    return Telemetry(**base)  # type: ignore[arg-type]
