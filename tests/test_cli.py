"""The ``duet`` command line: output on stdout, one-line errors on stderr, exit codes."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

import pyengine
from pyengine.cli import main

if TYPE_CHECKING:
    from pathlib import Path


def test_database_reports_the_default_data(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["database"]) == 0
    out = capsys.readouterr().out
    assert "7 clips, 7407 frames (74.1 s) at 100 fps, 20 joints, meters" in out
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


def test_build_then_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "default.duetgraph"
    assert main(["build", "-q", "-o", str(out), "--threshold", "1%"]) == 0
    built = capsys.readouterr().out
    assert f"wrote {out}" in built
    assert "threshold D <= " in built
    assert "(1st percentile;" in built
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    # The same statistics, read back from the file.
    assert built.splitlines()[1:] == info.splitlines()[1:]


def test_quality_report_and_new_build_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "q.duetgraph"
    args = ["build", "-q", "-o", str(out), "--threshold", "coverage", "--transition", "inertialize"]
    assert main([*args, str(pyengine.default_data_dir() / "waves.bvh")]) == 0
    built = capsys.readouterr().out
    assert "the lowest playing 90% of the frames" in built
    assert "transitions inertialize" in built
    assert "frames playable 100.0%" in built
    assert main(["info", str(out), "--quality", "--minutes", "0.5", "--seed", "2"]) == 0
    report = capsys.readouterr().out
    for figure in (
        "foot sliding, cm per contact frame",
        "contact steps above 0.3 m/s",
        "rotation jumps inside blends",
        "peak joint speed",
        "glitches:",
        "frames playable",
        "off stage:",
        "back-to-back repeats",
    ):
        assert figure in report, figure
    assert "seed 2" in report
    with pytest.raises(SystemExit):
        main(["info", str(out), "--quality", "--minutes", "-1"])
    with pytest.raises(SystemExit):
        main(["build", "--transition", "crossfade"])
    # The one threshold grammar refuses it as the options are read (a usage error).
    with pytest.raises(SystemExit) as bad:
        main(["build", "-q", "-o", str(out), "--threshold", "coverage:150%"])
    assert bad.value.code == 2
    assert "coverage must be a share" in capsys.readouterr().err


def test_measure_build_and_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.duetgraph"
    assert main(["build", "-q", "--measure", "-o", str(out), "--weight", "Head=0.5"]) == 0
    assert "200 frames per measure" in capsys.readouterr().out
    assert main(["build", "-q", "-o", str(out), "--weight", "Nose=1"]) == 1
    assert "'Nose'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["build", "--threshold", "lots"])
    bad = tmp_path / "bad.duetgraph"
    bad.write_bytes(b"DUETGRPH\x01\0\0\0")
    assert main(["info", str(bad)]) == 1
    assert "truncated" in capsys.readouterr().err


@pytest.mark.salsa
def test_ctrl_c_during_build_writes_nothing(salsa_dir: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "salsa.duetgraph"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pyengine", "build", "-q", str(salsa_dir), "-o", str(out)],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(2.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert list(tmp_path.iterdir()) == []


def test_one_threshold_grammar_for_the_api_and_the_command_line() -> None:
    from pyengine.cli import build_parser
    from pyengine.library.graph import parse_threshold
    from pyengine.records import ThresholdRule

    table = {
        "0.8": ThresholdRule("absolute", 0.8),
        " 2 ": ThresholdRule("absolute", 2.0),
        "0.5%": ThresholdRule("quantile", 0.005),
        "coverage": ThresholdRule("coverage", pyengine._core.DEFAULT_COVERAGE),
        "coverage:85%": ThresholdRule("coverage", 0.85),
        "Coverage:0.7": ThresholdRule("coverage", 0.7),
    }
    for text, rule in table.items():
        assert parse_threshold(text) == pytest.approx(rule), text
    assert parse_threshold(1.5) == ThresholdRule("absolute", 1.5)
    for bad in ("abc", "-1", "nan", "150%", "0%", "coverage:0", "coverage:2"):
        with pytest.raises(ValueError, match=r"threshold|absolute"):
            parse_threshold(bad)
    # The command line reads the same grammar: a distance stays a number, the rest its text.
    parse = build_parser().parse_args
    assert parse(["build", "--threshold", "0.8"]).threshold == 0.8
    assert parse(["build", "--threshold", "coverage:85%"]).threshold == "coverage:85%"
