"""BVH reading, writing and FK through the Python API, against an independent reference."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pyengine
from pyengine import BvhError, load_bvh, loads_bvh, save_bvh

from .reference import quat_to_matrix, reference_fk

if TYPE_CHECKING:
    from pathlib import Path

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def mixed_file(order_root: str = "ZYX", order_child: str = "XZY") -> str:
    """Every convention at once: per-joint orders, 6-channel non-root joints, 1- and 2-axis
    joints, a 0-channel joint, names with ':' and spaces, tabs, trailing spaces, exponents."""
    rc = " ".join(f"{a}rotation" for a in order_root)
    cc = " ".join(f"{a}rotation" for a in order_child)
    return (
        "HIERARCHY\nROOT mixamorig:Hips\n{\n\tOFFSET 0 0 0 \n"
        f"\tCHANNELS 6 Xposition Yposition Zposition {rc}\n"
        "\tJOINT Left_Up-Leg.L\n\t{\n\t\tOFFSET 0.1 -0.05 0\n"
        f"\t\tCHANNELS 6 Xposition Yposition Zposition {cc}\n"
        "\t\tJOINT knee\n\t\t{\n\t\t\tOFFSET 0 -0.4 0\n\t\t\tCHANNELS 1 Xrotation\n"
        "\t\t\tJOINT ankle\n\t\t\t{\n\t\t\t\tOFFSET 0 -0.4 0\n"
        "\t\t\t\tCHANNELS 2 Zrotation Xrotation\n"
        "\t\t\t\tEnd Site\n\t\t\t\t{\n\t\t\t\t\tOFFSET 0 -0.05 0.12\n\t\t\t\t}\n"
        "\t\t\t}\n\t\t}\n\t}\n"
        "\tJOINT Static\n\t{\n\t\tOFFSET 0 0.3 0\n\t\tCHANNELS 0\n"
        "\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 0.2 0\n\t\t}\n\t}\n}\n"
        "MOTION\nFrames: 3\nFrame Time: 0.0333333\n"
        "0.5 0.9 -0.2 10 20 30 0.1 -0.05 0 5 -15 25 40 3 -7\n"
        "0.6 0.91 -0.1\t-170 85 1e1 0.12 -0.05 0.01 -90 45 180 -2.5e+01 12 13\r\n"
        "0.7 0.92 0 370 -60 720 0.1 -0.06 0 0 0 0 0 -0 0 \n"
    )


@pytest.mark.parametrize(
    ("root", "child"), [(o, ORDERS[(i + 2) % 6]) for i, o in enumerate(ORDERS)]
)
def test_fk_matches_reference_for_every_order(root: str, child: str) -> None:
    text = mixed_file(root, child)
    m = loads_bvh(text, "mixed.bvh")
    names, ref_pos, ref_rot = reference_fk(text)
    assert m.joint_names == names == ["mixamorig:Hips", "Left_Up-Leg.L", "knee", "ankle", "Static"]
    np.testing.assert_allclose(m.global_positions(), ref_pos, atol=2e-6)
    np.testing.assert_allclose(quat_to_matrix(m.global_rotations()), ref_rot, atol=2e-6)
    # Local rotations: the product of each joint's channel rotations, nothing else.
    local = quat_to_matrix(m.local_rotations())
    for j in range(len(names)):
        p = int(m.parents[j])
        expect = ref_rot[:, j] if p < 0 else np.swapaxes(ref_rot[:, p], 1, 2) @ ref_rot[:, j]
        np.testing.assert_allclose(local[:, j], expect, atol=2e-6)


def test_joint_names_keep_inner_spaces() -> None:
    m = loads_bvh(mixed_file().replace("Left_Up-Leg.L", "  Left Up Leg  "))
    assert m.joint_names[1] == "Left Up Leg"


def test_motion_metadata_and_end_sites() -> None:
    m = loads_bvh(mixed_file(), "mixed.bvh")
    assert m.num_frames == len(m) == 3
    assert m.frame_time == 0.0333333
    assert m.parents.tolist() == [-1, 0, 1, 2, 0]
    assert m.offsets.shape == (5, 3)
    np.testing.assert_allclose(m.offsets[1], [0.1, -0.05, 0.0])
    assert m.joint_channels[2] == ["Xrotation"]
    assert m.joint_channels[4] == []
    assert m.end_site_parents.tolist() == [3, 4]
    e = m.end_site_positions()
    assert e.shape == (3, 2, 3)
    # The Static joint has no channels: its End Site is 0.5 above the root, rotated with it.
    _, ref_pos, ref_rot = reference_fk(mixed_file())
    expect = ref_pos[:, 0] + np.einsum("fab,b->fa", ref_rot[:, 0], [0.0, 0.5, 0.0])
    np.testing.assert_allclose(e[:, 1], expect, atol=2e-6)


def test_position_channels_replace_offsets_not_add() -> None:
    # The hips' moving translation sits on a child of a static dummy root; all joints have 6
    # channels and the non-root ones equal OFFSET. A parser that adds would put hips at 1.8 m.
    text = (
        "HIERARCHY\nROOT Dummy\n{\nOFFSET 0 0 0\n"
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        "JOINT Hips\n{\nOFFSET 0 0.9 0\n"
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        "End Site\n{\nOFFSET 0 -0.9 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n"
        "0 0 0 0 0 0 0.2 0.9 0.1 0 0 0\n"
    )
    m = loads_bvh(text)
    np.testing.assert_allclose(m.global_positions()[0, 1], [0.2, 0.9, 0.1], atol=1e-7)
    np.testing.assert_allclose(m.end_site_positions()[0, 0], [0.2, 0.0, 0.1], atol=1e-7)


def test_channels_are_a_read_only_view() -> None:
    m = loads_bvh(mixed_file())
    ch = m.channels
    assert ch.shape == (3, 15)
    assert ch.dtype == np.float64
    assert not ch.flags.writeable
    assert ch.base is not None
    with pytest.raises(ValueError, match="read-only"):
        ch[0, 0] = 1.0
    assert ch[1, 3] == -170.0
    # The view stays valid after the Motion object is dropped.
    del m
    assert ch[2, 5] == 720.0


def test_save_load_roundtrip_keeps_layout_and_values(tmp_path: Path) -> None:
    m = loads_bvh(mixed_file(), "mixed.bvh")
    out = tmp_path / "round.bvh"
    save_bvh(m, out)
    back = load_bvh(out)
    assert back == m
    assert back.joint_channels == m.joint_channels
    np.testing.assert_allclose(back.channels, m.channels, rtol=0, atol=1e-4)
    assert pyengine.dumps_bvh(back) == out.read_text()


def test_save_never_leaves_a_partial_file(tmp_path: Path) -> None:
    m = loads_bvh(mixed_file())
    target = tmp_path / "keep.bvh"
    target.write_text("precious")
    with pytest.raises(OSError, match="missing_dir"):
        save_bvh(m, tmp_path / "missing_dir" / "x.bvh")
    assert target.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.bvh"]


def test_forward_kinematics_function_matches_motion() -> None:
    m = loads_bvh(mixed_file())
    q = m.local_rotations()
    t = m.local_translations().astype(np.float32)
    pos, rot = pyengine.forward_kinematics(m.parents.tolist(), q, t)
    np.testing.assert_allclose(pos, m.global_positions(), atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(rot * m.global_rotations(), -1)), 1.0, atol=1e-6)
    with pytest.raises(ValueError, match="parent must come before"):
        pyengine.forward_kinematics([1, -1, 0, 0, 0], q, t)
    with pytest.raises(ValueError, match="expected rotations"):
        pyengine.forward_kinematics([-1, 0], q, t)


BAD_CASES = {
    "truncated": (lambda s: s[: s.rindex("0.7")], 39, "unexpected end of file"),
    "wrong_count": (lambda s: s.replace("Frames: 3", "Frames: 2"), 40, "more values"),
    "non_number": (lambda s: s.replace("-170", "-1x70"), 39, "expected a number for channel"),
    "unknown_keyword": (
        lambda s: s.replace("CHANNELS 0", "SCALE 2"),
        28,
        "unknown keyword 'SCALE'",
    ),
    "unbalanced": (
        lambda s: s.replace("\t}\n}\nMOTION", "\t}\nMOTION"),
        34,
        "unknown keyword 'MOTION'",
    ),
    "nan": (lambda s: s.replace("-170", "nan"), 39, "finite number"),
    "infinite": (lambda s: s.replace("-170", "-inf"), 39, "finite number"),
    "empty": (lambda s: "", 1, "empty file"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_raises_bvh_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    make, line, needle = BAD_CASES[case]
    path = tmp_path / f"{case}.bvh"
    path.write_text(make(mixed_file()))
    with pytest.raises(BvhError) as info:
        load_bvh(path)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert msg.startswith(f"{path}:{line}: "), msg
    assert needle in msg


def test_binary_file_raises(tmp_path: Path) -> None:
    path = tmp_path / "image.bvh"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)) * 4)
    with pytest.raises(BvhError, match=r"image\.bvh:1: expected 'HIERARCHY'"):
        load_bvh(path)


def test_missing_file_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(OSError, match=r"nope\.bvh"):
        load_bvh(tmp_path / "nope.bvh")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_raise_only_bvh_error(data: bytes) -> None:
    with contextlib.suppress(BvhError):
        loads_bvh(data, "fuzz")


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2000), st.integers(0, 255), st.sampled_from(["replace", "delete", "cut"]))
def test_mutated_files_raise_only_bvh_error(at: int, byte: int, how: str) -> None:
    data = bytearray(mixed_file().encode())
    i = at % len(data)
    if how == "replace":
        data[i] = byte
    elif how == "delete":
        del data[i]
    else:
        del data[i:]
    try:
        m = loads_bvh(bytes(data), "fuzz")
    except BvhError:
        return
    assert np.isfinite(m.global_positions()).all()


@pytest.mark.salsa
def test_salsa_matches_peer_reference(salsa_dir: Path) -> None:
    for name in ["60_10_scaled.bvh", "61_10_scaled.bvh", "60_01_scaled.bvh"]:
        path = salsa_dir / name
        m = load_bvh(path)
        names, ref_pos, _ = reference_fk(path.read_text())
        assert m.joint_names == names
        assert m.num_joints == 43
        assert len(m.end_site_parents) == 14
        assert m.frame_time == 0.008333
        assert m.detect_units() == "m"
        err = np.abs(m.global_positions() - ref_pos).max()
        assert err < 2e-5, f"{name}: max FK error {err} m"


@pytest.mark.salsa
def test_salsa_roundtrip(salsa_dir: Path, tmp_path: Path) -> None:
    m = load_bvh(salsa_dir / "61_10_scaled.bvh")
    save_bvh(m, tmp_path / "x.bvh")
    back = load_bvh(tmp_path / "x.bvh")
    assert back == m
    np.testing.assert_allclose(back.global_positions(), m.global_positions(), rtol=1e-6, atol=0)
