"""The NatNet wire format: real Motive packets against SampleClient's printout, our encoder
against the independent decoder `natnet` 0.3.0 for every version, and fuzzing."""

from __future__ import annotations

import contextlib
import random
import struct
from decimal import ROUND_HALF_UP, Context, Decimal

import numpy as np
import pytest

from pyengine.natnet.protocol import (
    MARKER,
    RIGID_BODY,
    SUPPORTED_VERSIONS,
    AssetData,
    DecodeError,
    FrameOfData,
    MarkerSetDescription,
    Message,
    ModelDefinitions,
    RigidBodyDescription,
    ServerInfo,
    SkeletonData,
    SkeletonDescription,
    Version,
    decode_frame,
    decode_model_definitions,
    decode_server_info,
    encode_connect,
    encode_frame,
    encode_model_definitions,
    encode_server_info,
    requested_version,
    split_header,
)
from tests.natnet_capture import CAPTURE, printed_frames, udp_payloads

# The independent decoder (a test dependency): PyPI natnet 0.3.0.
DataDescriptions = pytest.importorskip("natnet.data_descriptions").DataDescriptions
DataFrame = pytest.importorskip("natnet.data_frame").DataFrame
PacketBuffer = pytest.importorskip("natnet.packet_buffer").PacketBuffer
TheirServerInfo = pytest.importorskip("natnet.server_info").ServerInfo
TheirVersion = pytest.importorskip("natnet.version").Version

needs_capture = pytest.mark.skipif(not CAPTURE.is_dir(), reason="no shared NatNet capture")


def packet_of(name: str) -> tuple[int, memoryview]:
    return split_header((CAPTURE / name).read_bytes())


@needs_capture
def test_real_motive_packets_decode_to_the_documented_values() -> None:
    msg, payload = packet_of("serverinfo_packet_v3.bin")
    assert msg == Message.SERVERINFO
    info = decode_server_info(payload)
    assert (info.application, info.version, info.natnet_version) == (
        "Motive",
        Version(2, 1),
        Version(3, 0),
    )
    assert info.clock_frequency == 3312787
    assert info.data_port == 1511
    assert info.multicast
    assert info.multicast_group == "239.255.42.99"

    _, payload = packet_of("modeldef_packet_v3.bin")
    defs = decode_model_definitions(payload, info.natnet_version)
    assert [(m.name, len(m.markers)) for m in defs.marker_sets] == [("RaceQuad", 5), ("all", 5)]
    (rb,) = defs.rigid_bodies
    assert (rb.name, rb.id, rb.parent_id, len(rb.marker_offsets)) == ("RaceQuad", 2, -1, 5)

    msg, payload = packet_of("mocapframe_packet_v3.bin")
    assert len(payload) == 332
    f = decode_frame(payload, info.natnet_version)
    assert f.frame_number == 162734
    assert len(f.marker_sets) == 0
    assert len(f.other_markers) == 5
    (body,) = f.rigid_bodies
    assert body["id"] == 2
    np.testing.assert_allclose(body["pos"], [0.174, 1.447, -0.734], atol=5e-4)
    np.testing.assert_allclose(body["rot"], [-0.055, 0.510, 0.044, -0.857], atol=5e-4)
    assert len(f.skeletons) == 0
    assert len(f.labeled_markers) == 6
    assert f.labeled_markers["id"][0] == 0x20001
    assert f.timestamp == pytest.approx(1356.1167, abs=1e-4)
    latency = (f.stamp_transmit - f.stamp_camera_mid_exposure) / info.clock_frequency
    assert (f.stamp_transmit, f.stamp_camera_mid_exposure) == (1416497748722, 1416497730518)
    assert latency == pytest.approx(5.50e-3, abs=5e-6)

    _, payload = packet_of("mocapframe_packet_occluded_v3.bin")
    occluded = decode_frame(payload, info.natnet_version)
    assert occluded.labeled_markers["params"].tolist().count(11) >= 1  # some marker occluded
    assert requested_version(packet_of("connect_packet_v3.bin")[1]) is None


def fmt(x: float) -> str:
    """``%.2f`` as SampleClient (MSVC) prints it: the double's first 17 significant digits,
    then ties away from zero (so 1356.175 prints 1356.18 and 1356.225 prints 1356.22)."""
    d17 = Context(prec=17).plus(Decimal(float(x)))
    d = d17.quantize(Decimal("0.01"), rounding=ROUND_HALF_UP)
    return "0.00" if d == 0 and str(d).startswith("-") else f"{d}"


@needs_capture
def test_every_captured_frame_matches_what_sample_client_printed() -> None:
    printed = printed_frames(CAPTURE / "raw" / "SampleClient_output.txt")
    info = None
    decoded = {}
    for _, _, pkt in udp_payloads(CAPTURE / "raw" / "traffic.pcapng"):
        msg, payload = split_header(pkt)
        if msg == Message.SERVERINFO:
            info = decode_server_info(payload)
        elif msg == Message.FRAMEOFDATA:
            f = decode_frame(payload, Version(3, 0))
            decoded[f.frame_number] = f
    assert info is not None
    assert len(decoded) == 518
    assert len(printed) == 251
    assert set(printed) <= set(decoded)
    for n, p in printed.items():
        f = decoded[n]
        assert p.timestamp == fmt(f.timestamp)
        lat = (f.stamp_transmit - f.stamp_camera_mid_exposure) * 1000.0 / info.clock_frequency
        assert abs(float(p.system_latency) - lat) <= 0.0051
        assert p.other_markers == [tuple(fmt(v) for v in m) for m in f.other_markers]
        ours = [
            (int(b["id"]), fmt(b["error"]), [fmt(v) for v in (*b["pos"], *b["rot"])])
            for b in f.rigid_bodies
        ]
        assert p.rigid_bodies == ours
        labeled = [
            (
                int(m["id"]) >> 16,
                int(m["id"]) & 0xFFFF,
                int(m["params"]) & 1,
                (int(m["params"]) >> 1) & 1,
                (int(m["params"]) >> 2) & 1,
                fmt(m["size"]),
                tuple(fmt(v) for v in m["pos"]),
            )
            for m in f.labeled_markers
        ]
        assert p.labeled == labeled


def random_frame(rng: np.random.Generator, version: Version, n_bones: int = 21) -> FrameOfData:
    def records(dtype: np.dtype[np.void], n: int) -> np.ndarray:
        a = np.zeros(n, dtype)
        a["id"] = rng.integers(0, 1 << 20, n)
        a["pos"] = rng.normal(size=(n, 3))
        if "rot" in dtype.names:  # type: ignore[operator]
            q = rng.normal(size=(n, 4))
            a["rot"] = q / np.linalg.norm(q, axis=1, keepdims=True)
            a["error"] = rng.random(n)
        else:
            a["size"] = rng.random(n)
            a["residual"] = rng.random(n)
        a["params"] = rng.integers(0, 1 << 15, n)
        return a

    bones = records(RIGID_BODY, n_bones)
    bones["id"] = (3 << 16) | np.arange(1, n_bones + 1)
    return FrameOfData(
        frame_number=int(rng.integers(0, 1 << 31)),
        marker_sets=(
            ("body", rng.normal(size=(4, 3)).astype(np.float32)),
            ("all", np.zeros((0, 3), np.float32)),
        ),
        other_markers=rng.normal(size=(3, 3)).astype(np.float32),
        rigid_bodies=records(RIGID_BODY, 2),
        skeletons=(SkeletonData(3, bones), SkeletonData(4, records(RIGID_BODY, 1))),
        assets=(AssetData(9, records(RIGID_BODY, 2), records(MARKER, 3)),)
        if version >= Version(4, 1)
        else (),
        labeled_markers=records(MARKER, 30),
        force_plates=((1, (rng.normal(size=4).astype(np.float32), np.zeros(0, np.float32))),),
        devices=((7, (rng.normal(size=2).astype(np.float32),)),),
        timecode=int(rng.integers(0, 1 << 32)),
        timecode_subframe=int(rng.integers(0, 1 << 32)),
        timestamp=float(rng.random() * 1e4),
        stamp_camera_mid_exposure=int(rng.integers(0, 1 << 62)),
        stamp_data_received=int(rng.integers(0, 1 << 62)),
        stamp_transmit=int(rng.integers(0, 1 << 62)),
        precision_seconds=int(rng.integers(0, 1 << 32)) if version >= Version(4, 1) else 0,
        precision_fraction=int(rng.integers(0, 1 << 32)) if version >= Version(4, 1) else 0,
        params=int(rng.integers(0, 1 << 16)),
    )


def their_version(v: Version) -> TheirVersion:
    return TheirVersion(*v)  # always four parts (see the reference notes)


def their_decode(pkt: bytes, cls: type, v: Version) -> object:
    buf = PacketBuffer(pkt)
    buf.read_uint16()
    buf.read_uint16()
    return cls.read_from_buffer(buf, their_version(v))


def assert_records_equal(ours: np.ndarray, theirs: object) -> None:
    assert len(ours) == len(theirs)  # type: ignore[arg-type]
    for a, b in zip(ours, theirs, strict=True):  # type: ignore[call-overload]
        assert int(a["id"]) == b.id_num
        assert tuple(a["pos"].tolist()) == pytest.approx(b.pos, rel=0, abs=0)
        if hasattr(b, "rot"):
            assert tuple(a["rot"].tolist()) == pytest.approx(b.rot, rel=0, abs=0)


@pytest.mark.parametrize("version", SUPPORTED_VERSIONS, ids=str)
def test_frames_round_trip_and_match_the_independent_decoder(version: Version) -> None:
    rng = np.random.default_rng(int(version.major * 10 + version.minor))
    for _ in range(5):
        f = random_frame(rng, version)
        pkt = encode_frame(f, version)
        g = decode_frame(split_header(pkt)[1], version)
        assert g.frame_number == f.frame_number
        assert [n for n, _ in g.marker_sets] == ["body", "all"]
        np.testing.assert_array_equal(g.marker_sets[0][1], f.marker_sets[0][1])
        np.testing.assert_array_equal(g.other_markers, f.other_markers)
        np.testing.assert_array_equal(g.rigid_bodies, f.rigid_bodies)
        for a, b in zip(g.skeletons, f.skeletons, strict=True):
            assert a.id == b.id
            np.testing.assert_array_equal(a.bones, b.bones)
        np.testing.assert_array_equal(g.labeled_markers, f.labeled_markers)
        assert len(g.assets) == len(f.assets)
        assert [(i, [c.tolist() for c in ch]) for i, ch in g.force_plates] == [
            (i, [c.tolist() for c in ch]) for i, ch in f.force_plates
        ]
        assert (g.timestamp, g.stamp_transmit, g.params, g.precision_seconds) == (
            f.timestamp,
            f.stamp_transmit,
            f.params,
            f.precision_seconds,
        )
        theirs = their_decode(pkt, DataFrame, version)
        assert theirs.prefix.frame_number == f.frame_number  # type: ignore[attr-defined]
        assert_records_equal(f.rigid_bodies, theirs.rigid_bodies)  # type: ignore[attr-defined]
        for a, b in zip(f.skeletons, theirs.skeletons, strict=True):  # type: ignore[attr-defined]
            assert a.id == b.id_num
            assert_records_equal(a.bones, b.rigid_bodies)
        assert_records_equal(f.labeled_markers, theirs.labeled_markers)  # type: ignore[attr-defined]
        assert theirs.suffix.timestamp == f.timestamp  # type: ignore[attr-defined]
        if version < Version(4, 1):  # it skips the 4.1 precision stamp: flags misread there
            assert theirs.suffix.param == f.params  # type: ignore[attr-defined]


def skeleton_defs() -> ModelDefinitions:
    bones = tuple(
        RigidBodyDescription(
            name=f"Performer_{n}",
            id=i + 1,
            parent_id=i,
            offset=(0.125 * i, 0.25, -0.0625 * i),  # exact in float32
            rest_rotation=(0.0, 0.0, 0.0, 1.0),
            marker_offsets=((0.01, 0.02, 0.03),) if i == 0 else (),
            marker_labels=(5,) if i == 0 else (),
            marker_names=("Marker1",) if i == 0 else (),
        )
        for i, n in enumerate(["Hip", "Ab", "Chest", "Neck", "Head"])
    )
    return ModelDefinitions(
        marker_sets=(MarkerSetDescription("Performer", ("Marker1", "Marker2")),),
        rigid_bodies=(RigidBodyDescription("Wand", 7, -1, (0.0, 0.0, 0.0)),),
        skeletons=(SkeletonDescription("Performer", 1, bones),),
    )


@pytest.mark.parametrize("version", SUPPORTED_VERSIONS, ids=str)
def test_model_definitions_match_the_independent_decoder(version: Version) -> None:
    defs = skeleton_defs()
    pkt = encode_model_definitions(defs, version)
    back = decode_model_definitions(split_header(pkt)[1], version)
    expected_names = defs.skeletons[0].bones[0].marker_names if version >= Version(4, 0) else ()
    assert back.skeletons[0].bones[0].marker_names == expected_names
    assert back.skeletons[0].bones[1:] == defs.skeletons[0].bones[1:]
    assert back.marker_sets == defs.marker_sets
    assert back.rigid_bodies[0].name == "Wand"
    theirs = their_decode(pkt, DataDescriptions, version)
    (sk,) = theirs.skeletons  # type: ignore[attr-defined]
    assert sk.name == "Performer"
    assert sk.id_num == 1
    for ours, them in zip(defs.skeletons[0].bones, sk.rigid_body_descriptions, strict=True):
        assert (them.name, them.id_num, them.parent_id) == (ours.name, ours.id, ours.parent_id)
        assert them.pos == pytest.approx(ours.offset, abs=1e-7)


def test_server_info_and_connect() -> None:
    info = ServerInfo("Duet replay", Version(0, 1), Version(4, 2), 10**9, 1511, True, "239.1.2.3")
    pkt = encode_server_info(info)
    assert len(pkt) == 283
    assert decode_server_info(split_header(pkt)[1]) == info
    theirs = their_decode(pkt, TheirServerInfo, Version(4, 2))
    assert theirs.nat_net_protocol_version == TheirVersion(4, 2, 0, 0)  # type: ignore[attr-defined]
    assert theirs.application_name == "Duet replay"  # type: ignore[attr-defined]
    hello = split_header(encode_connect(requested=Version(4, 0)))[1]
    assert len(hello) == 269
    assert requested_version(hello) == Version(4, 0)


def test_decoding_never_trusts_the_packet() -> None:
    """Truncation at every length, random bytes and bit flips of valid packets give
    DecodeError (or a frame), never another exception, a hang or a huge allocation."""
    rng = np.random.default_rng(5)
    rnd = random.Random(5)
    for version in SUPPORTED_VERSIONS:
        pkt = encode_frame(random_frame(rng, version), version)
        defs = encode_model_definitions(skeleton_defs(), version)
        for good in (pkt, defs):
            for cut in range(len(good)):
                with pytest.raises(DecodeError):
                    split_header(good[:cut])
                body = good[4:cut]
                with pytest.raises(DecodeError):
                    (decode_frame if good is pkt else decode_model_definitions)(body, version)
            for _ in range(300):
                bad = bytearray(good)
                for _ in range(rnd.randint(1, 6)):
                    i = rnd.randrange(4, len(bad))
                    bad[i] = (
                        rnd.randrange(256)
                        if rnd.random() < 0.5
                        else bad[i] ^ (1 << rnd.randrange(8))
                    )
                with contextlib.suppress(DecodeError):
                    (decode_frame if good is pkt else decode_model_definitions)(bad[4:], version)
        for _ in range(300):
            junk = bytes(rnd.randrange(256) for _ in range(rnd.randrange(0, 400)))
            for fn in (decode_frame, decode_model_definitions):
                with contextlib.suppress(DecodeError):
                    fn(junk, version)
    # A count that claims more than the packet holds is refused before allocating.
    huge = struct.pack("<ii", 1, 2**31 - 1)
    with pytest.raises(DecodeError, match="bad marker set count"):
        decode_frame(huge, Version(3, 0))
    with pytest.raises(ValueError, match="not supported"):
        decode_frame(b"", Version(2, 9))
