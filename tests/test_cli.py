"""The ``duet`` command line: output on stdout, one-line errors on stderr, exit codes."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from pyengine.cli import main

if TYPE_CHECKING:
    from pathlib import Path


def test_database_reports_the_default_data(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["database"]) == 0
    out = capsys.readouterr().out
    assert "5 clips, 5005 frames (50.1 s) at 100 fps, 20 joints, meters" in out
    assert "salsa: 1001 frames, 10.00 s, source 100 fps in cm (given), 120 BPM 4/4" in out


def test_bad_file_is_one_line_on_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\nOFFSET 0 0 zero\n")
    assert main(["database", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"duet: error: {bad}:4: expected a number for OFFSET of joint 'a'")


def test_missing_path_and_usage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["database", str(tmp_path / "nothing")]) == 1
    assert "no such file or folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["no-such-command"])
    assert e.value.code == 2
