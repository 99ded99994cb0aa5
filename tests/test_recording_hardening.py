"""Recordings under a full disk and hostile repair requests: what was captured stays loadable,
only the recorder stops, exit codes tell the truth, and repair never damages another file."""

from __future__ import annotations

import contextlib
import resource
import signal
import subprocess
import sys
from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import BvhWriter, repair_bvh
from pyengine.natnet import ReplayServer

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path


@pytest.fixture(scope="module")
def take() -> pyengine.Motion:
    m = pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").scaled(0.01)
    return m.slice(0, 200)


@contextlib.contextmanager
def disk_full_at(size: int) -> Iterator[None]:
    """Files of this process cannot grow past ``size`` bytes (EFBIG, as a full disk gives
    ENOSPC): the soft limit only, so it is lifted again afterwards."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (size, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old)


def test_a_full_disk_stops_the_writer_and_keeps_every_whole_frame(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    out = tmp_path / "full.bvh"
    rot, tr = take.local_rotations().astype(np.float64), take.local_translations()
    w = BvhWriter(out, take)
    w.append_local(rot[0], tr[0].astype(np.float64))
    header = out.stat().st_size
    written = 0
    with disk_full_at(header + 20_000):
        error = None
        for f in range(1, 200):
            try:
                w.append_local(rot[f], tr[f].astype(np.float64))
            except OSError as e:
                error = str(e)
                break
            written = f
        assert error is not None
        assert "stopped, keeping its" in error
        assert w.failed is not None
        with pytest.raises(OSError, match="the recording stopped after"):
            w.append_local(rot[0], tr[0].astype(np.float64))
    w.close()
    assert 10 < written < 199
    m = pyengine.load_bvh(out)
    assert m.num_frames == w.frames == written + 1
    np.testing.assert_allclose(
        m.global_positions(), take.global_positions()[: written + 1], atol=1e-5
    )


def test_a_full_disk_stops_the_show_recorder_and_the_show_goes_on(tmp_path: Path) -> None:
    from pyengine.show.server import Show

    graph = pyengine.build_graph(pyengine.load_default_database(), progress=False)
    engine = pyengine.Engine(graph, seed=2)
    out = tmp_path / "dancer.bvh"
    seen: list[int] = []
    with Show(engine, record=out) as show:
        engine.subscribe(lambda s: seen.append(s.tick))
        engine.step(5)
        size = out.stat().st_size
        with disk_full_at(size + 30_000), pytest.warns(RuntimeWarning, match="stopped"):
            engine.step(400)
        assert show.recorder is None
        assert show.record_error is not None
        assert str(out) in show.record_error
        engine.step(10)
        latest = show.latest()
    assert seen[-1] == 415  # every tick reached every subscriber, the show's included
    assert latest is not None
    assert latest[0].tick == 415
    assert engine.snapshot.note is not None
    assert "stopped" in engine.snapshot.note
    m = pyengine.load_bvh(out)
    assert 5 < m.num_frames < 400


def test_duet_record_on_a_full_disk_exits_1_with_the_take_kept(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    out = tmp_path / "performer.bvh"

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    with ReplayServer(take, command_port=0, multicast=False, loop=True, unit="m") as s:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "pyengine",
                "record",
                str(out),
                "--command-port",
                str(s.command_port),
                "--seconds",
                "20",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            preexec_fn=limit,
        )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "stopped after" in proc.stderr
    m = pyengine.load_bvh(out)
    assert m.num_frames > 10
    assert out.stat().st_size <= 40_000


ORDINARY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  End Site
  {
    OFFSET 0 1 0
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 1 0 0 0 0
0 1 0 0 0 5
"""


@pytest.mark.parametrize(
    "text",
    [
        ORDINARY,
        ORDINARY.replace("Frames: 2", "Frames: 2        X"),
        "Frames: 0000000002\nFrame Time: 0.01\n0 1 0\n",  # no hierarchy
    ],
    ids=["ordinary", "not-digits", "no-hierarchy"],
)
def test_repair_refuses_what_duet_did_not_record_and_leaves_it_untouched(
    tmp_path: Path, text: str
) -> None:
    path = tmp_path / "other.bvh"
    path.write_text(text)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="not a Duet recording"):
        repair_bvh(path)
    assert path.read_bytes() == before


def test_repair_of_a_killed_recording_recounts_and_loads(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    out = tmp_path / "killed.bvh"
    with BvhWriter(out, take) as w:
        for f in range(12):
            w.append_local(
                take.local_rotations()[f].astype(np.float64),
                take.local_translations()[f].astype(np.float64),
            )
    raw = out.read_bytes()
    lines = raw.split(b"\n")
    # Two more whole lines than the count says, then half a line: a kill mid-write.
    killed = raw + lines[-2] + b"\n" + lines[-3] + b"\n" + lines[-2][:7]
    out.write_bytes(killed)
    assert repair_bvh(out) == 14
    m = pyengine.load_bvh(out)
    assert m.num_frames == 14
    assert list(tmp_path.iterdir()) == [out]  # the temporary file was renamed, none is left
