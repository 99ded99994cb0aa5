"""Units decided from the whole take (issue 13): a centimetre figure whose rest pose is short
(legs held straight out in front, as a seated capture's export has them) is still centimetres,
because it stands 1.6 m tall through the take; a height two units could explain is refused."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

import pyengine
from pyengine._core import BvhWriter
from tests.reference import qmul

if TYPE_CHECKING:
    from pathlib import Path

RAISED = np.array([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)])  # 90 degrees about X


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate([v, np.zeros((*v.shape[:-1], 1))], axis=-1)
    conj = q * np.array([-1.0, -1.0, -1.0, 1.0])
    return qmul(qmul(q, qv), conj)[..., :3]


def legs_raised_at_rest(m: pyengine.Motion, path: Path) -> None:
    """``m`` rewritten so that its rest pose holds both legs straight out (a short rest pose),
    with rotations that give exactly the same animated poses: every offset below a thigh is
    turned by R, the thigh's rotation becomes ``q R⁻¹`` and each joint below it ``R q R⁻¹``."""
    parents = [int(p) for p in m.parents]
    names = m.joint_names
    below: set[int] = set()
    thighs = [j for j, n in enumerate(names) if "UpLeg" in n]
    for j in range(len(names)):
        p = parents[j]
        if p >= 0 and (p in thighs or p in below):
            below.add(j)
    offsets = np.array(m.offsets, dtype=np.float64)
    for j in below:
        offsets[j] = rotate(RAISED, offsets[j])
    ends = []
    for parent, off in zip(m.end_site_parents, m.end_site_offsets, strict=True):
        o = np.array(off, dtype=np.float64)
        if int(parent) in below or int(parent) in thighs:
            o = rotate(RAISED, o)
        ends.append((int(parent), (float(o[0]), float(o[1]), float(o[2]))))
    rot = m.local_rotations().astype(np.float64)
    inverse = RAISED * np.array([-1.0, -1.0, -1.0, 1.0])
    for j in thighs:
        rot[:, j] = qmul(rot[:, j], inverse)
    for j in below:
        rot[:, j] = qmul(qmul(RAISED, rot[:, j]), inverse)
    tr = m.local_translations().astype(np.float64)
    tr[:, 1:] = offsets[1:]
    with BvhWriter.from_bones(path, list(names), parents, offsets, m.frame_time, ends) as w:
        for f in range(m.num_frames):
            w.append_local(rot[f], tr[f])


@pytest.fixture(scope="module")
def take() -> pyengine.Motion:
    """The embedded salsa take, in centimetres, one second of it."""
    return pyengine.load_bvh(pyengine.default_data_dir() / "salsa.bvh").slice(0, 100)


def test_a_short_rest_pose_is_still_centimetres(take: pyengine.Motion, tmp_path: Path) -> None:
    out = tmp_path / "raised.bvh"
    legs_raised_at_rest(take, out)
    m = pyengine.load_bvh(out)
    # The same dancer: every animated pose is the original's.
    np.testing.assert_allclose(m.global_positions(), take.global_positions(), atol=1e-3)
    # Its rest pose is short: the old rest-height rule read it as inches (a 2.4 m dancer).
    assert 70 < m.rest_height() < 100
    guess = m.unit_guess()
    assert guess["unit"] == "cm"
    assert 150 < guess["height"] < 170
    assert "over 100 frames" in guess["reasoning"]
    db = pyengine.Database()
    clip = db.add(out)
    assert clip.unit == "cm"
    assert any("units detected as cm: standing height" in n for n in clip.notes)
    head = m.joint_names.index("Head")
    assert float(clip.motion.global_positions()[:, head, 1].max()) < 2.0


def test_a_height_two_units_explain_is_refused_naming_both(
    take: pyengine.Motion, tmp_path: Path
) -> None:
    # The same take shrunk to 90 units tall: a child in centimetres or a tall adult in inches.
    small = take.scaled(90 / take.unit_guess()["height"])
    out = tmp_path / "small.bvh"
    pyengine.save_bvh(small, out)
    guess = pyengine.load_bvh(out).unit_guess()
    assert guess["unit"] is None
    assert guess["plausible"] == ["cm", "in"]
    with pytest.raises(pyengine.DatabaseError, match="cm and in all give a human size"):
        pyengine.Database().add(out)
    assert pyengine.Database().add(out, unit="cm").unit == "cm"


def test_millimetres_are_detected(take: pyengine.Motion, tmp_path: Path) -> None:
    # `--unit mm` existed, but detection never tried it: a Motive export in millimetres (a
    # 1.6 m dancer standing 1600 units tall) was "no unit gives a human size".
    cm = take.unit_guess()["height"]
    out = tmp_path / "mm.bvh"
    pyengine.save_bvh(take.scaled(10.0), out)
    guess = pyengine.load_bvh(out).unit_guess()
    assert guess["unit"] == "mm"
    assert guess["height"] == pytest.approx(10 * cm, rel=1e-3)
    clip = pyengine.Database().add(out)
    head = clip.motion.joint_names.index("Head")
    top = float(clip.motion.global_positions()[:, head, 1].max())
    assert top == pytest.approx(float(take.global_positions()[:, head, 1].max()) / 100, rel=1e-3)


def test_the_command_line_names_the_option_to_pass(
    take: pyengine.Motion, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pyengine.cli import main

    small = take.scaled(90 / take.unit_guess()["height"])
    out = tmp_path / "small.bvh"
    pyengine.save_bvh(small, out)
    with pytest.raises(pyengine.DatabaseError, match=r"give unit='m', 'cm', 'mm' or 'in'"):
        pyengine.Database().add(out)  # Python is told the argument
    assert main(["database", str(out)]) == 1
    err = capsys.readouterr().err
    assert "give --unit m, cm, mm or in" in err
    assert "unit=" not in err
    assert main(["database", str(out), "--unit", "cm"]) == 0
    capsys.readouterr()
    # A measure-synchronous build of takes without a tempo: the command that writes one.
    plain = tmp_path / "plain.bvh"
    pyengine.save_bvh(take, plain)
    graph = tmp_path / "g.duetgraph"
    assert main(["build", str(plain), "--measure", "-q", "-o", str(graph)]) == 1
    err = capsys.readouterr().err
    assert "duet database TAKES --write-manifest OUT.toml" in err
    assert "Music(" not in err
    with pytest.raises(pyengine.DatabaseError, match=r"measure=Music\(\.\.\.\)"):
        pyengine.build_graph(pyengine.Database.load(plain), measure=True, progress=False)
