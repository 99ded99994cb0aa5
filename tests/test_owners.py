"""One owner for every fact: what the core decides reaches every frontend as the core says it
(the stage, the meter, the mode table, staleness, units, build stages), in process or over
the network."""

from __future__ import annotations

import io
import threading
from typing import TYPE_CHECKING

import pytest
from rich.console import Console

import pyengine
import pyengine.natnet
from frontends import monitor
from pyengine import _core
from pyengine.engine.engine import Engine
from pyengine.engine.modes import BUILTIN
from pyengine.library.database import Database, DatabaseError, Music
from pyengine.show.remote import RemoteEngine
from pyengine.show.server import Show
from tests.ports import free_tcp_pair

if TYPE_CHECKING:
    from pyengine.records import Telemetry, TickSnapshot


def text(snap: TickSnapshot, tel: Telemetry, w: int = 80, h: int = 24) -> str:
    console = Console(width=w, height=h, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, w, h))
    return console.export_text()


def test_a_remote_frontend_draws_the_engines_stage(graph: pyengine.MotionGraph) -> None:
    """`duet run --stage 12,10` then `duet monitor`/`duet stage --connect` drew 8 x 6."""
    port = free_tcp_pair()
    engine = Engine(graph, seed=3, stage=(12.0, 10.0), start=(5.5, 4.5, 0.0))
    with Show(engine, publish=f"tcp://127.0.0.1:{port}") as show:
        worker = threading.Thread(target=show.run, args=(3.0, True), daemon=True)
        worker.start()
        with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
            got = remote.latest(wait=5.0)
        worker.join(timeout=10)
    assert got is not None
    snap, tel = got
    assert tel.stage == (12.0, 10.0)
    # The monitor's map spans that stage: a dancer at x = 5.5 is inside the 12 m border, and
    # inside the border there is a cross for every inner meter crossing of 12 x 10 (11 x 9;
    # an 8 x 6 stage has 7 x 5), one of them perhaps under the dancer's D.
    rows = monitor.stage_map(snap, tel.stage, 49, 21)
    crosses = sum(r.count("+") for r in rows)
    assert crosses in (11 * 9, 11 * 9 - 1)
    inner = [r[1:-1] for r in rows[1:-1]]
    assert any("D" in r for r in inner)


def test_a_three_four_graph_counts_three_beats(graph: pyengine.MotionGraph) -> None:
    """A 3/4 clip showed beats 1 to 5: the graph kept frames per measure, not the meter."""
    db = Database()
    for clip in pyengine.load_default_database():
        db.add(clip.motion, name=clip.name, unit="m", music=Music(bpm=120, beats_per_measure=3))
    g = pyengine.build_graph(db, measure=True, progress=False)
    assert (g.measure_frames, g.measure_beats) == (150, 3)
    back = pyengine.loads_graph(pyengine.dumps_graph(g))
    assert back.measure_beats == 3
    e = Engine(g, seed=1)
    port = free_tcp_pair()
    seen = set()
    with Show(e, publish=f"tcp://127.0.0.1:{port}") as show:
        tel = show.telemetry()
        assert tel.beats_per_measure == 3
        for _ in range(6):
            snap = e.step(50)
            seen.add(snap.beat)
            screen = text(snap, tel)
            assert f"beat {snap.beat + 1} of 3" in screen  # type: ignore[operator]
    assert seen == {0, 1, 2}
    mixed = Database()
    clips = list(pyengine.load_default_database())
    mixed.add(clips[0].motion, name="a", unit="m", music=Music(120, 3))
    mixed.add(clips[1].motion, name="b", unit="m", music=Music(160, 4))  # the same 1.5 s
    with pytest.raises(DatabaseError, match="one meter"):
        pyengine.build_graph(mixed, measure=True, progress=False)


def test_the_mode_table_is_the_cores(graph: pyengine.MotionGraph) -> None:
    assert list(BUILTIN) == [
        *("random", "avoid", "seek", "music", "mirror", "contrast", "partner", "echo", "style"),
    ]
    e = Engine(graph)
    for name, spec in BUILTIN.items():
        e.set_mode(name)
        assert dict(e.mode_params) == spec.defaults
        for p in spec.params:
            assert p.min <= p.default <= p.max
            assert p.max < 1e6, f"{name}.{p.name} is unbounded"
    assert BUILTIN["seek"].defaults["max_expansions"] == 50
    assert isinstance(BUILTIN["seek"].defaults["max_expansions"], int)


def test_staleness_is_decided_once(graph: pyengine.MotionGraph) -> None:
    """The snapshot's stale flag and the decision's reason agree, for every mode's own
    ``stale_after`` (Python used to decide it again with its own default)."""
    for mode, stale_after in (
        ("avoid", 0.5),
        ("seek", 2.5),
        ("music", 1.5),
        ("mirror", 0.7),
        ("random", None),
    ):
        e = Engine(graph, seed=2)
        e.set_mode(mode, **({} if stale_after is None else {"stale_after": stale_after}))
        e.set_target((1.0, 1.0))
        e.set_performer((2.0, 0.0))
        limit = 1.0 if stale_after is None else stale_after  # the core's default
        before = e.step(round((limit - 0.2) / graph.frame_time))
        assert before.performer is not None
        assert not before.performer.stale
        after = e.step(round(0.4 / graph.frame_time))
        assert after.performer is not None
        assert after.performer.stale
        assert after.note is not None
        assert "performer stale" in after.note


def test_units_have_one_table() -> None:
    motion = pyengine.load_default_database()[0].motion
    for name in ("m", "metres", "Meter", " meters "):
        assert _core.unit_to_meters(name) == ("m", 1.0)
    assert _core.unit_to_meters("centimetres") == ("cm", 0.01)
    db = Database()
    clip = db.add(motion.scaled(100.0), name="cm", unit="centimetre")
    assert clip.unit == "cm"
    with pytest.raises(DatabaseError, match="unknown unit 'furlong'"):
        db.add(motion, name="f", unit="furlong")
    server = pyengine.natnet.ReplayServer(motion.scaled(100.0), unit="centimetres")
    assert server.unit == "cm"


def test_build_stages_are_reported_by_name_in_order() -> None:
    seen: list[str] = []
    done: dict[str, int] = {}

    def progress(d: int, total: int, stage: str) -> None:
        if not seen or seen[-1] != stage:
            seen.append(stage)
        done[stage] = max(done.get(stage, 0), d)

    db = pyengine.load_default_database()
    pyengine.build_graph(db, progress=progress)
    assert seen, "no progress was reported"
    assert all(s in _core.BUILD_STAGES for s in seen)
    order = [_core.BUILD_STAGES.index(s) for s in seen]
    assert order == sorted(order)
    assert tuple(_core.BUILD_STAGES) == pyengine.library.graph.STAGES


def test_candidate_annotations_are_a_full_mapping(graph: pyengine.MotionGraph) -> None:
    got = []

    @pyengine.register_mode("probe-annotations")
    class Probe:
        def choose(self, candidates, context):  # type: ignore[no-untyped-def]
            c = candidates[0]
            got.append((len(c.annotations), "energy" in c.annotations, c.annotations.get("frames")))
            return 0

    try:
        e = Engine(graph, seed=1)
        e.set_mode("probe-annotations")
        e.step(300)
    finally:
        pyengine.engine.modes.unregister_mode("probe-annotations")
    assert got
    n, has_energy, frames = got[0]
    assert n > 10
    assert has_energy
    assert isinstance(frames, int)
    assert frames > 0
