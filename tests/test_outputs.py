"""Stage outputs (issue 16, first slice): the dancer as OSC. A receiver written from the
README's description of the ``/duet`` scheme, on python-osc's own server, rebuilds every
tick's pose from what the show sends and checks it against the snapshots; bundles stay under
the UDP limit, sending never raises, and the counts reach the telemetry and the monitor."""

from __future__ import annotations

import collections
import itertools
import socket
import struct
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

import pyengine
import pyengine.library.data
from pyengine.engine.ensemble import Ensemble
from pyengine.show.outputs import MAX_DATAGRAM, OscOutput, _bundles, osc_name, parse_target
from tests.reference import qmul

if TYPE_CHECKING:
    from pyengine.records import TickSnapshot


class Receiver:
    """Everything received, by address, in order; served on a free loopback port."""

    def __init__(self) -> None:
        self.got: dict[str, list[tuple[object, ...]]] = collections.defaultdict(list)
        self.lock = threading.Lock()
        d = Dispatcher()
        d.set_default_handler(self._on)
        # One thread handles the datagrams in the order they came (a threading server's
        # handlers race, and a test of order failed on a busy machine).
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        # Room for a burst while the machine is busy (the kernel drops what does not fit).
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _on(self, address: str, *args: object) -> None:
        with self.lock:
            self.got[address].append(args)

    def wait(self, address: str, n: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if len(self.got[address]) >= n:
                    return
            time.sleep(0.01)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver() -> collections.abc.Iterator[Receiver]:
    r = Receiver()
    yield r
    r.close()


def test_a_receiver_rebuilds_every_tick_from_the_duet_scheme(receiver: Receiver) -> None:
    graph = pyengine.library.data.default_graph()
    eng = pyengine.Engine(graph, seed=3, name="ada")
    eng.set_mode("avoid")
    eng.set_performer((-2.0, -1.0))
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names)
    snaps: list[TickSnapshot] = []

    def send(s: TickSnapshot) -> None:
        snaps.append(s)
        out.send(s)

    with eng.subscribe(send):
        for _ in range(300):
            eng.step(1)
            time.sleep(0.0005)  # a show's pace, not a flood
        eng.set_mode("seek")
        eng.set_target((1.0, 1.0))
        eng.step(5)
    receiver.wait("/duet/ada/tick", len(snaps))
    # A bundle is one datagram: a busy machine may drop a few whole ones at the receiver,
    # never a part of one, so each address's messages line up with the ticks received.
    ticks = [t for t, _ in receiver.got["/duet/ada/tick"]]
    by_tick = {s.tick: s for s in snaps}
    assert ticks == sorted(ticks), "in order"
    assert len(ticks) >= 0.95 * len(snaps), (len(ticks), len(snaps))
    got_snaps = [by_tick[t] for t in ticks]
    names = graph.joint_names
    for j, name in enumerate(names):
        got = np.array(receiver.got[f"/duet/ada/{osc_name(name)}"], dtype=np.float64)
        assert got.shape == (len(ticks), 7)
        want_p = np.array([s.positions[j] for s in got_snaps], dtype=np.float64)
        want_q = np.array([s.rotations[j] for s in got_snaps], dtype=np.float64)
        np.testing.assert_allclose(got[:, :3], want_p, atol=1e-6)
        np.testing.assert_allclose(got[:, 3:], want_q, atol=1e-6)
    root = np.array(receiver.got["/duet/ada/root"])
    np.testing.assert_allclose(root[:, :3], [s.root for s in got_snaps], atol=1e-5)
    np.testing.assert_allclose(root[:, 3], [s.heading for s in got_snaps], atol=1e-6)
    switched = next(s.tick for s in snaps if s.mode == "seek")
    assert receiver.got["/duet/ada/mode"] == ([("seek",)] if switched in ticks else [])
    state = out.state()
    assert (state.bundles, state.dropped, state.last_error) == (len(snaps), 0, None)
    assert state.datagrams == len(snaps)
    out.close()


def test_events_cue_beats_mode_changes_and_gestures(receiver: Receiver) -> None:
    import dataclasses

    from pyengine.records import GestureEvent

    graph = pyengine.library.data.default_graph(measure=True)
    eng = pyengine.Engine(graph, seed=0)
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names)
    snaps = []
    for _ in range(600):
        snaps.append(eng.step(1))
    g = GestureEvent("clap", 0.5, snaps[-1].time, 1, 1.0, "pause")
    snaps.append(dataclasses.replace(eng.step(1), gesture=g))
    for s in snaps:
        out.send(s)
        time.sleep(0.0005)  # a show's pace: a flood would overrun the receiver's buffer
    receiver.wait("/duet/dancer/tick", len(snaps))
    beats = [(s.beat, s.measure) for s in snaps]
    changes = [b for k, b in enumerate(beats) if k == 0 or b != beats[k - 1]]
    assert len(changes) >= 10  # 6 s at 120 BPM
    # Each beat once, in order (a busy machine may drop a whole bundle at the receiver).
    got = receiver.got["/duet/dancer/beat"]
    assert got == [b for b in changes if b in got]
    assert len(got) >= 0.9 * len(changes)
    assert receiver.got["/duet/dancer/gesture"] == [("clap", 0.5, 1)]
    out.close()


def test_bundles_are_split_under_the_udp_limit() -> None:
    from pythonosc.osc_bundle import OscBundle

    from pyengine.show.outputs import _message

    msgs = [_message(f"/duet/d/joint{k}", *[float(k)] * 7) for k in range(400)]
    dgrams = _bundles([struct.pack(">i", m.size) + m.dgram for m in msgs])
    assert len(dgrams) > 1
    assert all(len(d) <= MAX_DATAGRAM for d in dgrams)
    back = [m for d in dgrams for m in OscBundle(d)]
    assert [m.address for m in back] == [f"/duet/d/joint{k}" for k in range(400)]


def test_bad_targets_and_a_dead_receiver_are_reported_not_raised() -> None:
    assert parse_target("10.0.0.5:9000") == ("10.0.0.5", 9000)
    assert parse_target("stage-pc", 39539) == ("stage-pc", 39539)
    for bad in ("10.0.0.5", "host:0", ":9000", "host:abc"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            parse_target(bad)
    with pytest.raises(ValueError, match=r"OSC output no-such-host\.invalid"):
        OscOutput("no-such-host.invalid", 9000, ["Hips"])
    graph = pyengine.library.data.default_graph()
    eng = pyengine.Engine(graph)
    # Nothing listens there: UDP does not care, and the engine must not either.
    out = OscOutput("127.0.0.1", 9, graph.joint_names)
    for _ in range(50):
        out.send(eng.step(1))
    assert out.state().rate > 0
    out.close()


def test_the_show_sends_and_the_monitor_reports(receiver: Receiver) -> None:
    import io

    from rich.console import Console

    from frontends import monitor
    from pyengine.show.server import Show

    graph = pyengine.library.data.default_graph()
    eng = pyengine.Engine(graph)
    out = OscOutput("127.0.0.1", receiver.port, graph.joint_names)
    with Show(eng, outputs=[out]) as show:
        show.run(seconds=0.5, realtime=False)
        latest = show.latest()
        assert latest is not None
        snap, tel = latest
    receiver.wait("/duet/dancer/tick", 50)
    assert len(receiver.got["/duet/dancer/tick"]) == 50
    (state,) = tel.outputs
    assert state.kind == "osc/duet"
    assert state.target == f"127.0.0.1:{receiver.port}"
    console = Console(width=120, height=30, record=True, file=io.StringIO(), color_system=None)
    console.print(monitor.render(snap, tel, 120, 30))
    assert f"out osc/duet 127.0.0.1:{receiver.port}" in console.export_text()


# Unity's humanoid hierarchy, as the VMC receivers know it: each bone's parent bone (the
# nearest one the avatar has is used).
UNITY_PARENT = {
    "Spine": "Hips",
    "Chest": "Spine",
    "UpperChest": "Chest",
    "Neck": "UpperChest",
    "Head": "Neck",
    **{
        f"{s}{b}": f"{s}{p}" if p != "UpperChest" else p
        for s in ("Left", "Right")
        for b, p in (
            ("Shoulder", "UpperChest"),
            ("UpperArm", "Shoulder"),
            ("LowerArm", "UpperArm"),
            ("Hand", "LowerArm"),
            ("LowerLeg", "UpperLeg"),
            ("Foot", "LowerLeg"),
            ("Toes", "Foot"),
        )
    },
    "LeftUpperLeg": "Hips",
    "RightUpperLeg": "Hips",
}


def unity_fk(bones: dict[str, tuple[float, ...]], root: tuple[float, ...]) -> dict[str, np.ndarray]:
    """A receiver's pose from VMC: each bone's local transform under its parent bone (the
    Hips under the root), in Unity's frame; returned as right-handed global positions."""

    def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        conj = q * np.array([-1.0, -1.0, -1.0, 1.0])
        return qmul(qmul(q, np.append(v, 0.0)), conj)[:3]

    glob: dict[str, tuple[np.ndarray, np.ndarray]] = {
        "root": (np.array(root[:3], dtype=np.float64), np.array(root[3:], dtype=np.float64))
    }

    def place(name: str) -> tuple[np.ndarray, np.ndarray]:
        if name not in glob:
            parent = "root" if name == "Hips" else UNITY_PARENT[name]
            while parent not in bones and parent != "root":
                parent = "root" if parent == "Hips" else UNITY_PARENT[parent]
            pp, pr = place(parent)
            p = np.array(bones[name][:3], dtype=np.float64)
            q = np.array(bones[name][3:], dtype=np.float64)
            glob[name] = (pp + rotate(pr, p), qmul(pr, q))
        return glob[name]

    mirror = np.array([-1.0, 1.0, 1.0])
    return {name: place(name)[0] * mirror for name in bones}


@pytest.mark.parametrize("which", ["embedded", "salsa"])
def test_a_vmc_receiver_rebuilds_the_pose(receiver: Receiver, which: str, request) -> None:  # type: ignore[no-untyped-def]
    if which == "salsa":
        graph = request.getfixturevalue("salsa_graph")
    else:
        graph = pyengine.library.data.default_graph()
    names = graph.joint_names
    parents = [int(p) for p in graph.clip_motion(0).parents]
    eng = pyengine.Engine(graph, seed=1, start=(1.0, -0.5, 2.0))
    out = OscOutput("127.0.0.1", receiver.port, names, scheme="vmc", parents=parents)
    snaps = []
    for _ in range(60):
        snaps.append(eng.step(3))
        out.send(snaps[-1])
        time.sleep(0.001)
    receiver.wait("/VMC/Ext/T", len(snaps))
    # One datagram a tick: a busy machine may drop whole ones, so ticks are matched by time.
    times = [t for (t,) in receiver.got["/VMC/Ext/T"]]
    assert len(times) >= 0.95 * len(snaps)
    assert len(receiver.got["/VMC/Ext/OK"]) == len(times)
    roots = receiver.got["/VMC/Ext/Root/Pos"]
    bone_msgs = receiver.got["/VMC/Ext/Bone/Pos"]
    per_tick = len(out.bones)
    assert len(bone_msgs) == per_tick * len(times)
    index = {b: j for j, b in out.bones.items()}
    for k, t in enumerate(times):
        snap = min(snaps, key=lambda s: abs(s.time - t))
        assert roots[k][0] == "root"
        bones = {m[0]: m[1:] for m in bone_msgs[k * per_tick : (k + 1) * per_tick]}
        assert set(bones) == set(index)
        got = unity_fk(bones, roots[k][1:])
        for bone, p in got.items():
            np.testing.assert_allclose(p, snap.positions[index[bone]], atol=2e-5, err_msg=bone)
    out.close()


def test_the_bone_map_reads_common_names_and_takes_overrides() -> None:
    from pyengine.show.outputs import humanoid_bones

    cmu = ["hip", "abdomen", "chest", "neck", "head", "rCollar", "rShldr", "rForeArm", "rHand"]
    assert humanoid_bones(cmu) == {
        0: "Hips",
        1: "Spine",
        2: "Chest",
        3: "Neck",
        4: "Head",
        5: "RightShoulder",
        6: "RightUpperArm",
        7: "RightLowerArm",
        8: "RightHand",
    }
    asf = ["root", "lowerback", "upperback", "thorax", "lhumerus", "lradius", "lhand", "lfemur"]
    got = humanoid_bones(asf, {"root": "Hips"})
    assert got == {
        0: "Hips",
        1: "Spine",
        2: "Chest",
        4: "LeftUpperArm",
        5: "LeftLowerArm",
        6: "LeftHand",
        7: "LeftUpperLeg",
    }
    assert 3 not in got  # thorax: the Chest is taken by upperback
    assert humanoid_bones(cmu, {"chest": ""}).get(2) is None
    with pytest.raises(ValueError, match="no joint is the Hips"):
        humanoid_bones(["a", "b"])
    with pytest.raises(ValueError, match="'Tail' is not a humanoid bone"):
        humanoid_bones(cmu, {"neck": "Tail"})


def test_the_setup_file_and_the_command_line_choose_outputs(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from pyengine.show.config import Config, ConfigError
    from pyengine.show.settings import open_outputs, resolve

    setup = tmp_path / "stage.toml"
    setup.write_text(
        '[outputs]\nosc = ["127.0.0.1:9000"]\nvmc = ["127.0.0.1"]\n'
        '[outputs.vmc_bones]\nSpine1 = "Chest"\n'
    )
    # Two dancers: OSC carries both; VMC is one avatar a port, from the port given up.
    ens = Ensemble.create(pyengine.library.data.default_graph(), 2)
    options = {"osc": ["127.0.0.1:9001"], "vmc": ["127.0.0.1:40000"]}
    outs = open_outputs(ens, resolve(Config.load(setup), options).outputs)
    got = [(o.state().kind, o.state().target, getattr(o, "dancer", None)) for o in outs]
    assert got == [
        ("osc/duet", "127.0.0.1:9000", None),
        ("osc/duet", "127.0.0.1:9001", None),
        ("osc/vmc", "127.0.0.1:39539", "dancer1"),
        ("osc/vmc", "127.0.0.1:39540", "dancer2"),
        ("osc/vmc", "127.0.0.1:40000", "dancer1"),
        ("osc/vmc", "127.0.0.1:40001", "dancer2"),
    ]
    assert outs[2].bones[1] == "Chest"
    for o in outs:
        o.close()
    setup.write_text("[outputs]\nvmc = [5]\n")
    with pytest.raises(ConfigError, match=r"\[outputs\] vmc is a list"):
        Config.load(setup)


def test_duet_demo_streams_vmc(receiver: Receiver) -> None:
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "pyengine", "demo", "--frontend", "none", "--seconds", "1.5"]
    run = subprocess.run(
        [*cmd, "--vmc", f"127.0.0.1:{receiver.port}", "-q"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    receiver.wait("/VMC/Ext/T", 100)
    assert len(receiver.got["/VMC/Ext/T"]) >= 100
    hips = [m for m in receiver.got["/VMC/Ext/Bone/Pos"] if m[0] == "Hips"]
    assert len(hips) == len(receiver.got["/VMC/Ext/T"])


@pytest.mark.parametrize(
    ("multicast", "dancers"),
    [(False, 1), (True, 1), (False, 3)],
    ids=["unicast", "multicast", "ensemble"],
)
def test_natnet_out_reaches_the_independent_client(multicast: bool, dancers: int) -> None:
    # The target: the independent natnet 0.3.0 client receives every virtual dancer's
    # skeleton and the positions it gives (FK of its bones, here) equal the snapshots within
    # 1e-5 m.
    from natnet import NatNetClient as TheirClient

    from pyengine.show.outputs import NatNetOutput
    from tests.ports import free_udp_port

    graph = pyengine.library.data.default_graph()
    eng = Ensemble.create(graph, dancers, seed=2)
    skeletons = [d.name for d in eng.dancers]
    ref = graph.clip_motion(0)
    names, parents = graph.joint_names, [int(p) for p in ref.parents]
    data_port = free_udp_port()
    group = "239.255.42.100"  # not Motive's default group: never meet a real one
    out = NatNetOutput(
        "127.0.0.1", 0, names, parents, ref.offsets, 100.0, multicast=multicast,
        data_port=data_port, group=group, name=skeletons,
    )  # fmt: skip
    frames: list[object] = []
    descriptions: list[object] = []
    theirs = TheirClient(
        server_ip_address="127.0.0.1",
        local_ip_address="127.0.0.1",
        multicast_address=group,
        command_port=out.server.command_port,
        data_port=data_port,
        use_multicast=multicast,
    )
    theirs.on_data_frame_received_event.handlers.append(frames.append)
    theirs.on_data_description_received_event.handlers.append(descriptions.append)
    snaps = []
    with out, theirs:
        theirs.request_modeldef()
        theirs.run_async()
        deadline = time.monotonic() + 5.0
        while not (multicast or out.server.clients) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)
        for _ in range(100):
            snaps.append(eng.step(1))
            out.send(snaps[-1])
            time.sleep(0.005)
        deadline = time.monotonic() + 5.0
        while (len(frames) < 90 or not descriptions) and time.monotonic() < deadline:
            time.sleep(0.05)
        theirs.stop_async()
        state = out.state()
    assert state.bundles == 100
    assert descriptions
    described = descriptions[0].skeletons  # type: ignore[attr-defined]
    assert [sk.name for sk in described] == skeletons
    sk = described[0]
    assert [b.name for b in sk.rigid_body_descriptions] == names
    up = {b.id_num: b.parent_id for b in sk.rigid_body_descriptions}
    assert len(frames) >= 90
    for f in frames:
        snap = snaps[f.prefix.frame_number]  # type: ignore[attr-defined]
        assert len(f.skeletons) == dancers  # type: ignore[attr-defined]
        for skel, dancer in zip(f.skeletons, snap.dancers, strict=True):  # type: ignore[attr-defined]
            glob: dict[int, tuple[np.ndarray, np.ndarray]] = {
                0: (np.zeros(3), np.array([0, 0, 0, 1.0]))
            }
            for b in skel.rigid_bodies:  # parents first, as the skeleton is described
                pp, pq = glob[up[b.id_num & 0xFFFF]]
                q = np.array(b.rot, dtype=np.float64)
                v = np.append(np.array(b.pos, dtype=np.float64), 0.0)
                moved = qmul(qmul(pq, v), pq * np.array([-1.0, -1.0, -1.0, 1.0]))[:3]
                glob[b.id_num & 0xFFFF] = (pp + moved, qmul(pq, q))
            got = np.array([glob[j + 1][0] for j in range(len(names))])
            np.testing.assert_allclose(got, dancer.positions, atol=1e-5)


def test_posistagenet_trackers_read_back_with_pypsn() -> None:
    # pypsn (the maintained Python parser) reads what Duet packs from the specification.
    import pypsn

    from pyengine.show.outputs import PSN_RATE, PsnOutput

    graph = pyengine.library.data.default_graph()
    eng = pyengine.Engine(graph, seed=4)
    eng.set_performer((-2.0, -1.0), velocity=(0.5, 0.0))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    snaps = []
    with PsnOutput("127.0.0.1", sock.getsockname()[1]) as out:
        for _ in range(200):  # 2 s at 100 Hz
            snaps.append(eng.step(1))
            out.send(snaps[-1])
        state = out.state()
    packets = []
    while True:
        try:
            packets.append(pypsn.parse_psn_packet(sock.recv(1500)))
        except TimeoutError:
            break
    sock.close()
    data = [p for p in packets if isinstance(p, pypsn.psn_data_packet)]
    info = [p for p in packets if isinstance(p, pypsn.psn_info_packet)]
    assert len(info) == 2  # one a second
    assert info[0].name == b"Duet"
    assert [(t.tracker_id, t.tracker_name) for t in info[0].trackers] == [
        (0, b"dancer"),
        (1, b"performer"),
    ]
    assert len(data) == state.bundles - len(info)
    assert {p.trackers[1].status for p in data} == {0.0, 1.0}  # stale after a second
    assert 0.8 * 2 * PSN_RATE <= len(data) <= 2 * PSN_RATE + 1  # at most 60 a second
    by_time = {round(s.time * 1e6): s for s in snaps}
    frames = [p.info.frame_id for p in data]
    assert all((b - a) % 256 >= 1 for a, b in itertools.pairwise(frames))
    for p in data:
        snap = by_time[p.info.timestamp]
        dancer, performer = p.trackers
        np.testing.assert_allclose(tuple(dancer.pos), snap.root, atol=1e-5)
        np.testing.assert_allclose(tuple(dancer.speed), snap.velocity, atol=1e-4)
        np.testing.assert_allclose(tuple(dancer.ori), (0.0, snap.heading, 0.0), atol=1e-6)
        assert snap.performer is not None
        live = 0.0 if snap.performer.stale else 1.0  # a stale performer is not valid
        assert (dancer.id, performer.id, dancer.status, performer.status) == (0, 1, 1.0, live)
        np.testing.assert_allclose(
            tuple(performer.pos), (snap.performer.position[0], 0.0, snap.performer.position[1])
        )
