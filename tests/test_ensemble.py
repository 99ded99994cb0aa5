"""An ensemble (issue 16): several virtual dancers on one stage with the performer. Distances
are measured here from the snapshots' roots; the commitments against where the dancers then
really go; recordings against the snapshots; outputs by independent readers."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import pytest

import pyengine
from pyengine.engine.ensemble import Ensemble, dancer_names, starts
from pyengine.show.control import SetMode, SetTarget, Status
from tests.conftest import telemetry
from tests.ensemble import apart, walker

if TYPE_CHECKING:
    from pathlib import Path


def test_eight_dancers_and_a_walking_performer_keep_apart(graph: pyengine.MotionGraph) -> None:
    # The scene: 8 dancers and a walking performer on the 8 x 6 stage, everyone 0.8 m
    # from everyone. Measured over 2 minutes here, seeds 0 / 1 (benches/ensemble.py runs 10):
    # avoid keeps 0.962 / 0.982 of the time (the dancers from each other 1.000, closest
    # 0.47 m, a dancer sliding faster than 0.1 m/s 0.11 / 0.08 of it); by the moves alone
    # (steer=0) 0.878 / 0.836 (dancers 0.97, from the performer 0.91 / 0.86: the performer
    # walks blind through the crowd faster than the moves carry a dancer away); random 0.03 /
    # 0.04.
    both, pairs, perf, closest, sliding = apart(graph, "avoid", 8, 120.0)
    mb, mp, mperf, _, msliding = apart(graph, "avoid", 8, 120.0, steer=0.0)
    rb, rp, rperf, _, rsliding = apart(graph, "random", 8, 120.0)
    print(
        f"\navoid: all {both:.3f} dancers {pairs:.3f} performer {perf:.3f} "
        f"closest {closest:.2f} sliding {sliding:.3f}"
    )
    print(f"moves alone: all {mb:.3f} dancers {mp:.3f} performer {mperf:.3f}")
    print(f"random: all {rb:.3f} dancers {rp:.3f} performer {rperf:.3f}")
    assert both >= 0.95
    assert pairs >= 0.98
    assert perf >= 0.95
    assert closest >= 0.3
    assert both >= mb + 0.05
    # The slide is the exception, and only where asked for: without `steer` (and in the
    # random walk) it is the stage guard alone, at the edges (measured 0.016 both, seeds 0/1).
    assert 0.0 < sliding < 0.15
    assert msliding < 0.05
    assert rsliding < 0.05
    assert rb <= 0.35
    assert both - rb >= 0.5


def test_a_commitment_is_where_a_dancer_goes(graph: pyengine.MotionGraph) -> None:
    # What each dancer plans against: another's committed move, read from the core, against
    # where that dancer's root then is in the snapshots.
    ens = Ensemble.create(graph, 3, seed=4)
    ens.set_mode("avoid")
    ens.step(50)
    board = ens._commitments  # the core's record, read through its own API
    t0 = ens.snapshot.time
    ahead = [[board.at(k, t0 + (j + 1) * graph.frame_time) for j in range(200)] for k in range(3)]
    compared = 0
    for j in range(200):
        s = ens.step(1)
        for k, d in enumerate(s.dancers):
            w = ahead[k][j]
            assert w is not None
            if w[2] > 0.0:
                continue  # past the end of the commitment: a region, not a place
            assert math.hypot(w[0] - d.root[0], w[1] - d.root[2]) < 0.05, (k, j, w, d.root)
            compared += 1
    assert compared > 30


def test_runs_are_deterministic_and_each_dancer_its_own(graph: pyengine.MotionGraph) -> None:
    def roots(seed: int) -> np.ndarray:
        ens = Ensemble.create(graph, 4, seed=seed)
        ens.set_mode("avoid")
        out = []
        for i in range(60):
            ens.set_performer(walker(i * 0.1))
            s = ens.step(10)
            out.append([[d.root[0], d.root[2]] for d in s.dancers])
        return np.array(out)

    a, b, c = roots(3), roots(3), roots(4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    # Every dancer has a path of its own.
    assert min(np.abs(a[:, i] - a[:, j]).max() for i in range(4) for j in range(i)) > 0.5


def test_dancers_are_named_placed_and_addressed(graph: pyengine.MotionGraph) -> None:
    assert dancer_names(1) == ("dancer",)
    assert dancer_names(3) == ("dancer1", "dancer2", "dancer3")
    places = starts(6, (8.0, 6.0))
    assert min(math.dist(p[:2], q[:2]) for p in places for q in places if p != q) > 1.5
    for x, z, h in places:  # on the stage, facing its centre
        assert abs(x) < 4
        assert abs(z) < 3
        assert abs((math.atan2(-x, -z) - h + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    ens = Ensemble.create(graph, 3, seed=1)
    s = ens.step(1)
    assert [d.dancer for d in s.dancers] == list(dancer_names(3))
    assert all(not d.others for d in s.others)
    for d, p in zip(ens.snapshot.dancers, starts(3, ens.stage), strict=True):
        assert math.dist((d.root[0], d.root[2]), p[:2]) < 0.2
    ens.set_mode("seek", dancer="dancer2", radius=0.4)
    ens.set_target((1.0, 1.0), dancer="dancer3")
    assert [e.mode for e in ens.engines] == ["random", "seek", "random"]
    assert [e.target for e in ens.engines] == [None, None, (1.0, 1.0)]
    ens.set_mode("avoid")
    assert {e.mode for e in ens.engines} == {"avoid"}
    with pytest.raises(ValueError, match="no dancer is called 'eve'; the dancers: dancer1"):
        ens.set_mode("avoid", dancer="eve")
    with pytest.raises(ValueError, match="unknown mode"):
        ens.set_mode("nope")
    assert {e.mode for e in ens.engines} == {"avoid"}
    with pytest.raises(ValueError, match="two dancers are called 'ada'"):
        Ensemble.create(graph, 2, names=["ada", "ada"])
    with pytest.raises(ValueError, match="dancer name 'a b'"):
        Ensemble.create(graph, 2, names=["a b", "c"])
    with pytest.raises(ValueError, match="on another stage"):
        Ensemble(
            [
                pyengine.Engine(graph, name="a"),
                pyengine.Engine(graph, name="b", stage=(10.0, 10.0)),
            ]
        )
    with pytest.raises(ValueError, match="2 names and 3 starts for 3 dancers"):
        Ensemble.create(graph, 3, names=["a", "b"])


def test_the_show_steers_each_dancer_by_name_and_records_one_take_each(
    graph: pyengine.MotionGraph, tmp_path: Path
) -> None:
    from pyengine.show.server import Show

    ens = Ensemble.create(graph, 3, seed=2)
    snaps = []
    with Show(ens, record=tmp_path / "take.bvh") as show:
        reply = show.handle(SetMode("seek", {"radius": 0.3}, dancer="dancer2"))
        assert reply.ok
        assert reply.dancer == "dancer2"
        assert reply.mode == "seek"
        assert reply.dancers == ("dancer1", "dancer2", "dancer3")
        assert show.handle(SetTarget((2.0, 0.0), dancer="dancer2")).target == (2.0, 0.0)
        bad = show.handle(SetMode("avoid", dancer="eve"))
        assert not bad.ok
        assert bad.error is not None
        assert "no dancer is called 'eve'" in bad.error
        assert show.handle(Status("dancer1")).mode == "random"
        ens.subscribe(snaps.append)
        ens.step(40)
        latest = show.latest()
        assert latest is not None
        assert [d.name for d in latest[1].dancers] == ["dancer1", "dancer2", "dancer3"]
        assert len({d.colour for d in latest[1].dancers}) == 3
    assert [e.mode for e in ens.engines] == ["random", "seek", "random"]
    for k, name in enumerate(dancer_names(3)):
        take = pyengine.load_bvh(tmp_path / f"take-{name}.bvh")
        assert take.num_frames == 40
        want = np.array([s.dancers[k].positions for s in snaps])
        np.testing.assert_allclose(take.global_positions(), want, atol=2e-4)


def test_osc_and_posistagenet_carry_every_dancer(graph: pyengine.MotionGraph) -> None:
    import socket

    import pypsn

    from pyengine.show.outputs import OscOutput, PsnOutput
    from tests.test_outputs import Receiver

    ens = Ensemble.create(graph, 3, seed=5)
    ens.set_performer((0.0, 0.0), velocity=(0.2, 0.0))
    receiver = Receiver()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    snaps = []
    try:
        with (
            OscOutput("127.0.0.1", receiver.port, graph.joint_names) as osc,
            PsnOutput("127.0.0.1", sock.getsockname()[1]) as psn,
        ):
            for _ in range(20):
                snaps.append(ens.step(1))
                osc.send(snaps[-1])
                psn.send(snaps[-1])
            for name in dancer_names(3):
                receiver.wait(f"/duet/{name}/root", 20)
            packets = []
            while True:
                try:
                    packets.append(sock.recv(65536))
                except TimeoutError:
                    break
    finally:
        receiver.close()
        sock.close()
    for k, name in enumerate(dancer_names(3)):
        # (The receiver handles each datagram on a thread of its own: order them.)
        got = np.array(sorted(receiver.got[f"/duet/{name}/root"]))
        want = np.array(sorted((*s.dancers[k].root, s.dancers[k].heading) for s in snaps))
        np.testing.assert_allclose(got, want, atol=1e-5)
    parsed = [pypsn.parse_psn_packet(p) for p in packets]
    (info,) = [p for p in parsed if isinstance(p, pypsn.psn_info_packet)]
    assert [(t.tracker_id, t.tracker_name) for t in info.trackers] == [
        (0, b"dancer1"),
        (1, b"dancer2"),
        (2, b"dancer3"),
        (3, b"performer"),
    ]
    data = [p for p in parsed if isinstance(p, pypsn.psn_data_packet)]
    by_time = {round(s.time * 1e6): s for s in snaps}
    assert data
    for p in data:
        snap = by_time[p.info.timestamp]
        assert [t.id for t in p.trackers] == [0, 1, 2, 3]
        for t, d in zip(p.trackers, snap.dancers, strict=False):
            np.testing.assert_allclose(tuple(t.pos), d.root, atol=1e-5)


def test_the_monitor_lists_every_dancer(graph: pyengine.MotionGraph) -> None:
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.records import DANCER_COLOURS, DancerInfo

    ens = Ensemble.create(graph, 4, seed=0)
    ens.set_mode("seek", dancer="dancer3")
    ens.set_performer((0.0, 0.0))
    s = ens.step(30)
    parents = tuple(int(p) for p in graph.clip_motion(0).parents)
    dancers = tuple(DancerInfo(d.dancer, DANCER_COLOURS[i]) for i, d in enumerate(s.dancers))
    tel = telemetry(actual_rate=100.0, parents=parents, source="test", dancers=dancers)
    out = io.StringIO()
    Console(file=out, width=100, height=40).print(monitor.render(s, tel, 100, 40))
    text = out.getvalue()
    for i, d in enumerate(s.dancers):
        line = next(x for x in text.splitlines() if f" {d.dancer} " in x)
        assert d.mode in line
        assert d.clip[:10] in line
        near = min(
            math.dist((d.root[0], d.root[2]), (o.root[0], o.root[2]))
            for o in s.dancers
            if o is not d
        )
        assert f"{near:.2f} m" in line, line
        assert line.split()[0] == str(i + 1)
    grid = "\n".join(monitor.stage_map(s, (8.0, 6.0), 34, 13))
    assert all(str(i + 1) in grid for i in range(4))


@pytest.mark.skipif(pytest.importorskip("pygame") is None, reason="the stage view needs pygame")
def test_duet_demo_shows_three_named_dancers(tmp_path: Path) -> None:
    # The picture: `duet demo --dancers 3 --frontend stage --screenshot`.
    import pygame

    from pyengine.records import DANCER_COLOURS

    out = tmp_path / "three.png"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    cmd = [sys.executable, "-m", "pyengine", "demo", "--dancers", "3", "--frontend", "stage"]
    run = subprocess.run(
        [*cmd, "--screenshot", str(out), "-q"], capture_output=True, text=True, env=env, check=False
    )
    assert run.returncode == 0, run.stderr
    img = np.transpose(pygame.surfarray.array3d(pygame.image.load(str(out))), (1, 0, 2))
    img = img.astype(int)
    for colour in DANCER_COLOURS[:3]:
        # Each dancer's skeleton and its name, in its own colour.
        assert (np.abs(img - np.array(colour)).sum(axis=2) < 40).sum() > 150, colour


def test_a_plugin_sees_where_the_other_dancers_will_be(graph: pyengine.MotionGraph) -> None:
    from pyengine import Candidate, Context, register_mode
    from pyengine.engine.modes import unregister_mode

    asked: list[tuple[float, tuple[tuple[float, float, float], ...]]] = []

    @register_mode("looking")
    class Looking:
        def choose(self, candidates: list[Candidate], context: Context) -> int:
            assert context.others_at is not None
            asked.append((context.time + 0.2, context.others_at(0.2)))
            return 0

    try:
        ens = Ensemble.create(graph, 3, seed=6, plugin_budget=None)
        ens.set_mode("avoid")
        ens.set_mode("looking", dancer="dancer1")
        roots: dict[float, list[tuple[float, float]]] = {}
        for _ in range(300):
            s = ens.step(1)
            roots[round(s.time, 6)] = [(d.root[0], d.root[2]) for d in s.others]
    finally:
        unregister_mode("looking")
    checked = 0
    for at, others in asked:
        later = roots.get(round(at, 6))
        if later is None:
            continue
        for (x, z, slack), real in zip(others, later, strict=True):
            # Where they went, within the slack past their commitment's end (and the sway).
            assert math.dist((x, z), real) <= slack + 0.05 + 0.2 * 1.5, (at, x, z, slack, real)
            checked += 1
    assert checked >= 10
    alone = pyengine.Engine(graph)
    assert alone._context().others_at is None  # alone: no others to ask about


def test_the_setup_file_makes_the_ensemble(tmp_path: Path) -> None:
    setup = tmp_path / "stage.toml"
    setup.write_text(
        '[engine]\nmode = "avoid"\n'
        '[[dancers]]\nname = "ada"\ncolour = "#112233"\nstart = [-2.0, 0.0, 0.0]\n'
        '[[dancers]]\nname = "bo"\nmode = "seek"\nparams = { radius = 0.4 }\n'
        "target = [2.0, 2.0]\nstart = [2.0, -1.0, 0.0]\n"
    )
    take = tmp_path / "take.bvh"
    cmd = [sys.executable, "-m", "pyengine", "run", "--config", str(setup), "--no-publish"]
    run = subprocess.run(
        [*cmd, "--frontend", "none", "--seconds", "0.5", "--record", str(take), "-q"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "recorded 50 frames of ada" in run.stderr
    assert "recorded 50 frames of bo" in run.stderr
    first = {}
    for name, start in (("ada", (-2.0, 0.0)), ("bo", (2.0, -1.0))):
        m = pyengine.load_bvh(tmp_path / f"take-{name}.bvh")
        first[name] = m.global_positions()[0, 0]
        assert math.dist((first[name][0], first[name][2]), start) < 0.2, (name, first[name])
    # A bad colour is named, with the table it is in.
    setup.write_text('[[dancers]]\nname = "ada"\ncolour = "blue"\n')
    bad = subprocess.run([*cmd, "--seconds", "0.1"], capture_output=True, text=True, check=False)
    assert bad.returncode != 0
    assert "[[dancers]] 1: colour 'blue': write it as #rrggbb" in bad.stderr


def test_a_remote_frontend_steers_one_dancer_and_sees_them_all(
    graph: pyengine.MotionGraph,
) -> None:
    import threading

    from pyengine.show.remote import RemoteEngine
    from pyengine.show.server import Show
    from tests.ports import free_tcp_pair

    port = free_tcp_pair()
    ens = Ensemble.create(graph, 3, seed=3)
    ens.paused = True
    with Show(ens, publish=f"tcp://127.0.0.1:{port}") as show:
        worker = threading.Thread(target=show.run, args=(20.0, False), daemon=True)
        worker.start()
        with RemoteEngine(f"127.0.0.1:{port}", timeout=5.0) as remote:
            assert remote.status("dancer3").dancers == ("dancer1", "dancer2", "dancer3")
            assert remote.set_mode("seek", dancer="dancer3", radius=0.3).mode == "seek"
            assert remote.set_target((2.0, 1.0), dancer="dancer3").target == (2.0, 1.0)
            with pytest.raises(ValueError, match="no dancer is called 'nobody'"):
                remote.set_mode("avoid", dancer="nobody")
            assert remote.resume().paused is False
            worker.join(timeout=60)
            latest = remote.latest(wait=2.0)
    assert latest is not None
    snap, tel = latest
    assert [d.dancer for d in snap.dancers] == ["dancer1", "dancer2", "dancer3"]
    assert [d.mode for d in snap.dancers] == ["random", "random", "seek"]
    assert snap.dancers[2].target == (2.0, 1.0)
    assert [d.name for d in tel.dancers] == ["dancer1", "dancer2", "dancer3"]


def test_the_3d_view_draws_every_dancer_in_its_colour(
    graph: pyengine.MotionGraph, tmp_path: Path
) -> None:
    pygame = pytest.importorskip("pygame")
    pytest.importorskip("moderngl")
    from frontends import view3d
    from pyengine.records import DANCER_COLOURS, DancerInfo

    ens = Ensemble.create(graph, 3, seed=8)
    snap = ens.step(20)
    parents = tuple(int(p) for p in graph.clip_motion(0).parents)
    dancers = tuple(DancerInfo(d.dancer, DANCER_COLOURS[i]) for i, d in enumerate(snap.dancers))
    tel = telemetry(actual_rate=100.0, parents=parents, source="test", dancers=dancers)
    out = tmp_path / "three.png"
    size = (960, 720)
    mvp, drawn = view3d.screenshot(lambda: (snap, tel), str(out), size=size)
    img = np.transpose(pygame.surfarray.array3d(pygame.image.load(str(out))), (1, 0, 2))
    img = img.astype(float)
    hue = img / np.maximum(np.linalg.norm(img, axis=2, keepdims=True), 1.0)
    for d, info in zip(drawn.dancers, dancers, strict=True):
        want = np.array(info.colour, float) / np.linalg.norm(info.colour)
        mask = (hue @ want > 0.995) & (img.sum(axis=2) > 120)
        pts = np.array([view3d.project(mvp, tuple(map(float, p)), size) for p in d.positions])
        hits = sum(
            bool(mask[max(0, y - 4) : y + 5, max(0, x - 4) : x + 5].any())
            for x, y in pts.astype(int)
        )
        assert hits >= 0.8 * len(pts), (d.dancer, hits, len(pts))


def test_tab_steers_every_dancer_then_each_in_turn() -> None:
    from frontends.stage import next_dancer

    names = ["dancer1", "dancer2", "dancer3"]
    seen = [None]
    for _ in range(4):
        seen.append(next_dancer(names, seen[-1]))
    assert seen == [None, "dancer1", "dancer2", "dancer3", None]
    assert next_dancer(["dancer"], None) is None  # one dancer: it is every dancer
    assert next_dancer(names, "gone") == "dancer1"  # a dancer no longer in the show


def test_natnet_out_refuses_more_dancers_than_a_frame_holds(graph: pyengine.MotionGraph) -> None:
    from pyengine.natnet.server import LiveServer

    ref = graph.clip_motion(0)
    parents = [int(p) for p in ref.parents]
    names = [f"d{i}" for i in range(100)]
    with pytest.raises(ValueError, match=r"100 skeletons of \d+ bones do not fit one NatNet frame"):
        LiveServer(graph.joint_names, parents, ref.offsets, 100.0, name=names, command_port=0)
    LiveServer(graph.joint_names, parents, ref.offsets, 100.0, name=names[:8], command_port=0)


def test_the_slide_is_in_the_snapshot_the_wire_and_the_monitor(
    graph: pyengine.MotionGraph,
) -> None:
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.records import TickSnapshot
    from pyengine.show import codec

    # A performer standing half a meter off, inside min_distance: the dancer slides away.
    eng = pyengine.Engine(graph, seed=3)
    eng.set_mode("avoid")
    at = eng.step(1).root
    eng.set_performer((at[0] + 0.5, at[2]))
    snap = eng.step(20)
    sx, sz = snap.slide
    assert snap.slide == eng._sim.slide
    assert 0.1 < math.hypot(sx, sz) <= 0.8 + 1e-9
    assert sx < 0.0, snap.slide  # away from the performer, at +x
    assert codec.decode(TickSnapshot, codec.encode(snap)).slide == snap.slide
    tel = telemetry(actual_rate=100.0, beats_per_measure=4, parents=(), source="test")
    console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, 120, 30))
    assert f"sliding {math.hypot(sx, sz):.2f} m/s" in console.export_text()
    # The moves alone: no slide, and the monitor says none.
    eng.set_mode("avoid", steer=0.0)
    assert eng.step(100).slide == (0.0, 0.0)


def test_a_plugin_that_keeps_clear_slides_out_of_the_way(graph: pyengine.MotionGraph) -> None:
    from pyengine import Candidate, Context, register_mode
    from pyengine._core import STAGE_GUARD_INSET
    from pyengine.engine.modes import unregister_mode

    class Blind:
        """Any move, blind to every body."""

        def choose(self, candidates: list[Candidate], context: Context) -> int:
            return context.rng.randrange(len(candidates))

    class Kept(Blind):
        keep_clear: ClassVar[object] = {"min_distance": 0.8}

    register_mode("blind")(Blind)
    register_mode("kept")(Kept)
    try:
        # Three such dancers and the walking performer, 2 minutes, seeds 0 / 1. Measured:
        # everyone 0.8 m apart 0.937 / 0.824 of the time when they keep clear, 0.773 / 0.641
        # blind (closest 0.10 / 0.07 m).
        kept = [apart(graph, "kept", 3, 120.0, seed=s) for s in (0, 1)]
        blind = [apart(graph, "blind", 3, 120.0, seed=s) for s in (0, 1)]
        # A plugin without keep_clear slides only as every mode does, to keep the stage: a
        # blind one presses on the edges often (sliding faster than 0.1 m/s 0.148 / 0.116 of
        # the time, measured), which the check below, away from the edges, tells apart.
        assert all(b[4] < 0.25 for b in blind)
        assert all(k[4] > 0.0 for k in kept)
        for k, b in zip(kept, blind, strict=True):
            assert k[0] >= b[0] + 0.1, (k, b)
            assert k[3] >= b[3] + 0.2, (k, b)
        # (0.937 / 0.824 kept apart since the stage guard holds them on the stage, where
        # the blind moves had them leave it; 0.966 / 0.926 before.)
        assert np.mean([k[0] for k in kept]) >= 0.85
        # The slide changes where a plugin's moves go, never which: the same decisions.
        walks = []
        for mode in ("blind", "kept"):
            eng = pyengine.Engine(graph, seed=4, plugin_budget=None)
            eng.set_mode(mode)
            edges, slid = [], 0.0
            w, d = eng.stage
            inner = STAGE_GUARD_INSET + 0.2  # where the stage guard never acts
            for i in range(200):
                eng.set_performer(walker(i * 0.1))
                s = eng.step(10)
                edges.append(s.edge)
                if abs(s.root[0]) < w / 2 - inner and abs(s.root[2]) < d / 2 - inner:
                    slid = max(slid, math.hypot(*s.slide))
            walks.append(edges)
            assert (slid > 0.1) == (mode == "kept"), (mode, slid)
        assert walks[0] == walks[1]
        # A keep_clear the avoid mode's table refuses is refused, naming it; nothing changes.
        eng = pyengine.Engine(graph)
        for keep, why in [
            ({"min_distance": -1.0}, "keep_clear: min_distance = -1 m is outside"),
            ({"speed": 1.0}, "keep_clear has no parameter 'speed'"),
            ({"steer": True}, "keep_clear: steer = True is not a number"),
            ("yes", "keep_clear is True, False or a mapping"),
        ]:
            Kept.keep_clear = keep
            with pytest.raises(ValueError, match=why):
                eng.set_mode("kept")
            assert eng.mode == "random"
        Kept.keep_clear = True
        eng.set_mode("kept")
        table = {p.name: p.default for p in pyengine.engine.modes.BUILTIN["avoid"].params}
        assert dict(eng._sim.mode_params()) == table  # the avoid mode's defaults

        # Set by __init__ from the mode's own parameters; one that fails to read fails to start.
        class Own(Blind):
            def __init__(self, gap: float = 1.0) -> None:
                self.keep_clear = {"min_distance": gap, "steer": 0.5}

        class Broken(Blind):
            @property
            def keep_clear(self) -> object:
                raise RuntimeError("no idea")

        register_mode("own")(Own)
        register_mode("broken")(Broken)
        eng.set_mode("own", gap=0.6)
        assert dict(eng._sim.mode_params()) == table | {"min_distance": 0.6, "steer": 0.5}
        with pytest.raises(ValueError, match="mode 'broken' could not start: RuntimeError"):
            eng.set_mode("broken")
        assert eng.mode == "own"
    finally:
        for name in ("blind", "kept", "own", "broken"):
            unregister_mode(name)
