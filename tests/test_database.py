"""The motion database: units, resampling, skeleton mapping, manifests, the default data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pyengine
from pyengine import Database, DatabaseError, Music, dumps_bvh, load_bvh, loads_bvh

ROOT = Path(__file__).resolve().parents[1]


def chain(
    scale: float = 1.0,
    frame_time: float = 0.01,
    frames: int = 11,
    order: str = "ZXY",
    names: tuple[str, str, str] = ("Hips", "Spine", "Head"),
    yaw_rate: float = 0.0,
) -> str:
    """A standing figure 1.7 * scale tall whose spine turns about Y by `yaw_rate` deg/frame."""
    rc = " ".join(f"{a}rotation" for a in order)
    rows = []
    for f in range(frames):
        ang = {"X": 0.0, "Y": yaw_rate * f, "Z": 0.0}
        vals = [0.1 * f * scale, 0.9 * scale, 0.0] + [0.0, 0.0, 0.0] + [ang[a] for a in order]
        vals += [0.0, 5.0 * f, 0.0]
        rows.append(" ".join(f"{v:.9g}" for v in vals))
    h, s, t = names
    return (
        f"HIERARCHY\nROOT {h}\n{{\nOFFSET 0 0 0\n"
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f"JOINT {s}\n{{\nOFFSET 0 {0.3 * scale} 0\nCHANNELS 3 {rc}\n"
        f"JOINT {t}\n{{\nOFFSET {0.1 * scale} {0.3 * scale} 0\n"
        "CHANNELS 3 Zrotation Xrotation Yrotation\n"
        f"End Site\n{{\nOFFSET 0 {0.2 * scale} 0\n}}\n}}\n}}\n"
        f"JOINT Foot\n{{\nOFFSET 0 {-0.9 * scale} 0\nCHANNELS 0\n}}\n}}\n"
        f"MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n" + "\n".join(rows) + "\n"
    )


def test_units_given_or_detected_and_converted_to_meters() -> None:
    db = Database()
    meters = db.add(loads_bvh(chain(), "m.bvh"))
    cm = db.add(loads_bvh(chain(scale=100.0), "cm.bvh"))
    inch = db.add(loads_bvh(chain(scale=1 / 0.0254 * 0.7), "in.bvh"), unit="in")
    assert (meters.unit, meters.unit_detected) == ("m", True)
    assert (cm.unit, cm.unit_detected) == ("cm", True)
    assert (inch.unit, inch.unit_detected) == ("in", False)
    np.testing.assert_allclose(
        cm.motion.global_positions(), meters.motion.global_positions(), atol=1e-6
    )
    np.testing.assert_allclose(
        inch.motion.global_positions(), 0.7 * meters.motion.global_positions(), atol=1e-6
    )
    assert "units detected as cm" in db.report()[1]


def test_undetectable_units_need_an_explicit_unit() -> None:
    db = Database()
    with pytest.raises(DatabaseError, match=r"'tiny'.*cannot tell its units.*unit='m'"):
        db.add(loads_bvh(chain(scale=0.01), "tiny.bvh"))
    db.add(loads_bvh(chain(scale=0.01), "tiny.bvh"), unit="mm")
    with pytest.raises(DatabaseError, match="unknown unit 'furlong'"):
        db.add(loads_bvh(chain(), "x.bvh"), unit="furlong")


def test_resampling_to_the_database_rate_uses_slerp() -> None:
    # 100 fps database; a 120 fps clip whose spine turns 6 deg/frame about one axis, so slerp is
    # exactly linear in angle: 720 deg/s, and the root moves 12 m/s.
    db = Database(frame_time=0.01)
    clip = db.add(loads_bvh(chain(frame_time=1 / 120, frames=121, yaw_rate=6.0), "fast.bvh"))
    m = clip.motion
    assert m.frame_time == 0.01
    assert m.num_frames == 101  # one second kept
    t = np.arange(101) * 0.01
    np.testing.assert_allclose(m.channels[:, 0], 0.1 * 120 * t, atol=1e-9)
    np.testing.assert_allclose(m.channels[:, 8], 720.0 * t, atol=1e-6)  # spine Y, unwrapped
    ref = loads_bvh(chain(frame_time=0.01, frames=101, yaw_rate=7.2), "ref.bvh")
    np.testing.assert_allclose(m.channels[:, 6:9], ref.channels[:, 6:9], atol=1e-6)
    assert any("resampled from 120 to 100 fps" in n for n in clip.notes)


def test_resampling_general_rotation_matches_numpy_slerp() -> None:
    text = chain(frame_time=1 / 30, frames=4).replace("0 0 0 0 0 0 0 0 0 0 0 0", "x")
    rows = [
        "0 0.9 0 0 0 0 10 20 30 0 0 0",
        "0 0.9 0 0 0 0 80 -40 120 0 0 0",
        "0 0.9 0 0 0 0 -60 70 -150 0 0 0",
        "0 0.9 0 0 0 0 5 5 5 0 0 0",
    ]
    head, _ = text.split("Frame Time:")
    src = loads_bvh(head + "Frame Time: 0.0333333333333\n" + "\n".join(rows) + "\n")
    out = src.resampled(0.01)
    q_src = src.local_rotations()[:, 1].astype(np.float64)
    q_out = out.local_rotations()[:, 1].astype(np.float64)
    for k in range(out.num_frames):
        u = k * 0.01 / src.frame_time
        i = min(int(u), src.num_frames - 2)
        a = u - i
        q0, q1 = q_src[i], q_src[i + 1]
        if np.dot(q0, q1) < 0:
            q1 = -q1
        omega = np.arccos(np.clip(np.dot(q0, q1), -1, 1))
        expect = (
            q0
            if omega < 1e-9
            else (np.sin((1 - a) * omega) * q0 + np.sin(a * omega) * q1) / np.sin(omega)
        )
        assert abs(abs(np.dot(expect, q_out[k])) - 1) < 1e-6, k


def test_skeleton_mapping_reorders_renames_and_converts_orders() -> None:
    db = Database(rename={"Chest": "Spine", "Skull": "Head"})
    ref = db.add(loads_bvh(chain(yaw_rate=3.0), "ref.bvh"))
    # Same figure, other joint names, other rotation order on the spine.
    other = db.add(
        loads_bvh(chain(order="YXZ", names=("Hips", "Chest", "Skull"), yaw_rate=3.0), "other.bvh")
    )
    assert other.motion.joint_names == ref.motion.joint_names
    assert other.motion.joint_channels == ref.motion.joint_channels
    np.testing.assert_allclose(
        other.motion.global_positions(), ref.motion.global_positions(), atol=1e-6
    )
    assert any("skeleton mapped" in n for n in other.notes)


def test_skeleton_mismatch_is_a_clear_error() -> None:
    db = Database()
    db.add(loads_bvh(chain(), "ref.bvh"))
    with pytest.raises(
        DatabaseError, match=r"clip 'bad'.*joint 'Spine' of the reference skeleton is missing"
    ):
        db.add(loads_bvh(chain(names=("Hips", "Torso", "Head")), "bad.bvh"))
    reparented = chain().replace("JOINT Foot\n{\nOFFSET 0 -0.9 0\nCHANNELS 0\n}\n", "")
    reparented = reparented.replace(
        "End Site\n{\nOFFSET 0 0.2 0\n}\n", "JOINT Foot\n{\nOFFSET 0 0.2 0\nCHANNELS 0\n}\n"
    )
    with pytest.raises(
        DatabaseError, match=r"joint 'Foot' has parent 'Head' but the reference skeleton has 'Hips'"
    ):
        # (A foot on the head is no human figure: the unit is given, the skeleton is tested.)
        db.add(loads_bvh(reparented, "reparented.bvh"), unit="m")
    with pytest.raises(DatabaseError, match="already loaded"):
        db.add(loads_bvh(chain(), "ref.bvh"))
    assert len(db) == 1


def test_manifest_and_folder_loading(tmp_path: Path) -> None:
    (tmp_path / "a.bvh").write_text(chain(scale=100.0))
    (tmp_path / "b.bvh").write_text(chain(scale=100.0, frame_time=0.02, frames=6))
    (tmp_path / "manifest.toml").write_text(
        '[database]\nframe_rate = 50\n\n[[clip]]\nfile = "a.bvh"\nunit = "cm"\nbpm = 96\n'
        'beats_per_measure = 3\nfirst_downbeat = 0.25\n\n[[clip]]\nfile = "b.bvh"\nname = "bee"\n'
    )
    db = Database.load(tmp_path)
    assert [c.name for c in db] == ["a", "bee"]
    assert db.frame_rate == 50
    assert db["a"].music == Music(96.0, 3, 0.25)
    assert db["a"].music is not None
    assert db["a"].music.frames_per_measure(0.02) == pytest.approx(93.75)
    assert db["a"].num_frames == 6
    assert db["bee"].num_frames == 6
    folder = Database.load(tmp_path / "a.bvh", tmp_path / "b.bvh")
    assert folder.frame_rate == 100
    assert len(folder) == 2
    with pytest.raises(DatabaseError, match="no such file or folder"):
        Database.load(tmp_path / "missing")
    (tmp_path / "bad.toml").write_text("[[clip]]\nname = 'x'\n")
    with pytest.raises(DatabaseError, match="has no 'file'"):
        Database.load(tmp_path / "bad.toml")
    with pytest.raises(DatabaseError, match="tempo must be a positive"):
        Music(bpm=0)


def test_default_database_is_dance_like_and_loops() -> None:
    db = pyengine.load_default_database()
    assert len(db) >= 4
    assert db.frame_rate == 100
    assert all(c.unit == "cm" and c.music is not None and c.music.bpm == 120 for c in db)
    assert db.joint_names[:4] == ["Hips", "Spine1", "Neck", "Head"]
    assert len(db.joint_names) == 20
    seed = ROOT.parent / "shared" / "reference" / "seed-skeleton.bvh"
    if seed.is_file():
        np.testing.assert_allclose(db[0].motion.offsets, load_bvh(seed).offsets * 0.01, atol=1e-8)
    starts, ends = [], []
    for c in db:
        m = c.motion
        p = m.global_positions()
        top = max(p[..., 1].max(), m.end_site_positions()[..., 1].max())
        assert 1.4 < top < 1.8, "a standing adult in meters"
        toes = m.end_site_positions()[:, 3:, 1]
        assert toes.min() > -0.04, "feet stay on the floor"
        speed = np.linalg.norm(np.diff(p, axis=0), axis=2) / m.frame_time
        assert speed.max() < 6.0, "no teleporting joints"
        # Pose relative to the root, in the root's heading: the same neutral stance at every
        # take's start and end (the hips' Z and X channels are zero there, Y is the heading).
        for f, out in ((0, starts), (-1, ends)):
            yaw = np.radians(m.channels[f, 5])
            c, s = np.cos(yaw), np.sin(yaw)
            undo = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
            out.append((p[f] - p[f, :1]) @ undo.T)
        travel = np.linalg.norm(p[-1, 0, [0, 2]] - p[0, 0, [0, 2]])
        yaw = m.channels[:, 5]
        assert travel > 0.2 or np.ptp(yaw) > 90, f"{c.name}: the dancer travels or turns"
    for a in starts + ends:
        assert np.abs(a - starts[0]).max() < 0.02


def test_default_data_is_reproducible(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    for name in ("generate_default.py", "music.py"):
        (tmp_path / "data" / name).write_text((ROOT / "data" / name).read_text())
    subprocess.run([sys.executable, str(tmp_path / "data" / "generate_default.py")], check=True)
    made = tmp_path / "pyengine" / "default_data"
    shipped = sorted(f for f in (ROOT / "data" / "default").rglob("*") if f.is_file())
    assert {f.relative_to(made) for f in made.rglob("*") if f.is_file()} == {
        f.relative_to(ROOT / "data" / "default") for f in shipped
    }
    for f in shipped:
        rel = f.relative_to(ROOT / "data" / "default")
        assert (made / rel).read_bytes() == f.read_bytes(), rel


@pytest.mark.salsa
def test_salsa_database(salsa_dir: Path) -> None:
    db = Database.load(salsa_dir)
    assert len(db) == 16
    assert db.total_frames > 29_000
    assert all(c.unit == "m" and c.unit_detected for c in db)
    assert db.frame_rate == pytest.approx(1 / 0.008333)
    small = Database(frame_time=0.01)
    clip = small.add(salsa_dir / "60_10_scaled.bvh")
    assert clip.num_frames == int(1196 * 0.008333 / 0.01 + 1e-9) + 1
    # Resampled positions stay on the original trajectory (hips at matching times).
    orig = load_bvh(salsa_dir / "60_10_scaled.bvh").global_positions()[:, 0]
    t = np.arange(clip.num_frames) * 0.01 / 0.008333
    i = np.minimum(t.astype(int), len(orig) - 2)
    a = (t - i)[:, None]
    expect = (1 - a) * orig[i] + a * orig[i + 1]
    np.testing.assert_allclose(clip.motion.global_positions()[:, 0], expect, atol=1e-5)
    assert "hip" in dumps_bvh(clip.motion)[:40]
