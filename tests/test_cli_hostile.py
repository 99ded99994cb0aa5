"""Every command on hostile input: one line on stderr naming the problem, exit code 1 (2 for
usage), never a traceback, a hang or a crash of the process."""

from __future__ import annotations

import subprocess
import sys
from typing import TYPE_CHECKING

import pytest

from pyengine.cli import main
from pyengine.paths import default_data_dir
from tests.ports import free_tcp_pair, free_udp_port

if TYPE_CHECKING:
    from pathlib import Path

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 90 0 0 0 0 0 0 0
0 91 0 0 0 0 0 0 0
"""


def files(tmp: Path) -> dict[str, Path]:
    """Hostile inputs on disk, by name."""
    out: dict[str, Path] = {}

    def put(name: str, data: str | bytes) -> None:
        p = tmp / name
        if isinstance(data, str):
            p.write_text(data)
        else:
            p.write_bytes(data)
        out[name] = p

    put("nul-name.bvh", BVH.replace("JOINT Spine", "JOINT Sp\0ine"))
    put("dup-name.bvh", BVH.replace("JOINT Spine", "JOINT Hips"))
    put("latin1-name.bvh", BVH.replace("JOINT Spine", "JOINT Spíne").encode("latin-1"))
    put("tiny-frame-time.bvh", BVH.replace("Frame Time: 0.01", "Frame Time: 1e-9"))
    put("huge-frame-time.bvh", BVH.replace("Frame Time: 0.01", "Frame Time: 1e300"))
    put("good.bvh", BVH)
    put("rate.toml", '[database]\nframe_rate = 1e9\n[[clip]]\nfile = "good.bvh"\n')
    put("rate-str.toml", '[database]\nframe_rate = "fast"\n[[clip]]\nfile = "good.bvh"\n')
    put("garbage.duetgraph", b"DUETGRPH" + bytes(range(256)) * 4)
    put("empty.duetgraph", b"")
    put("setup.toml", "[engine]\nplugin_budget_ms = -5\n")
    return out


def hostile_commands(tmp: Path) -> list[tuple[str, list[str], int, str]]:
    """``(id, argv, exit code, what stderr must say)``."""
    f = files(tmp)
    port = str(free_udp_port())
    tcp = f"127.0.0.1:{free_tcp_pair()}"
    cases = [
        ("database-nul", ["database", str(f["nul-name.bvh"])], 1, "control character"),
        ("database-dup", ["database", str(f["dup-name.bvh"])], 1, "a second joint named"),
        ("database-utf8", ["database", str(f["latin1-name.bvh"])], 1, "not UTF-8"),
        ("database-1e-9", ["database", str(f["tiny-frame-time.bvh"])], 1, "is outside"),
        ("database-1e300", ["database", str(f["huge-frame-time.bvh"])], 1, "is outside"),
        ("database-rate", ["database", str(f["rate.toml"])], 1, "frame_rate = 1000000000.0"),
        ("database-rate-str", ["database", str(f["rate-str.toml"])], 1, "frame_rate = 'fast'"),
        ("build-1e-9", ["build", str(f["tiny-frame-time.bvh"]), "-o", str(tmp / "g")], 1, ""),
        ("info-garbage", ["info", str(f["garbage.duetgraph"])], 1, "garbage.duetgraph"),
        ("info-empty", ["info", str(f["empty.duetgraph"])], 1, "empty.duetgraph"),
        ("serve-rate", ["natnet-serve", str(f["good.bvh"]), "--rate", "1e9"], 1, "is outside"),
        ("serve-1e-9", ["natnet-serve", str(f["tiny-frame-time.bvh"])], 1, "is outside"),
        ("repair-other", ["record", str(f["good.bvh"]), "--repair"], 1, "not a Duet recording"),
        (
            "record-nobody",
            ["record", str(tmp / "t.bvh"), "--command-port", port, "--timeout", "0.3"],
            1,
            "no NatNet server answered",
        ),
        ("run-horizon", ["run", "--mode", "seek", "--param", "horizon=1e300"], 1, "horizon"),
        ("run-mode", ["run", "--mode", "nope"], 1, "unknown mode 'nope'"),
        ("run-graph", ["run", str(f["garbage.duetgraph"])], 1, "garbage.duetgraph"),
        ("run-budget", ["run", "--plugin-budget", "-1"], 1, "plugin_budget"),
        ("run-setup", ["run", "--config", str(f["setup.toml"])], 1, "plugin_budget"),
        ("monitor-nobody", ["monitor", "--connect", tcp, "--timeout", "0.3"], 1, tcp),
        (
            "stage-nobody",
            ["stage", "--connect", tcp, "--timeout", "0.3", "--screenshot", "x.png"],
            1,
            tcp,
        ),
        ("view3d-bad", ["view3d", "--connect", "no:such:thing", "--timeout", "0.3"], 1, ""),
    ]
    for case in cases:
        if case[0].startswith("run-"):
            case[1].extend(["--no-publish", "--seconds", "0.2", "-q"])
    return cases


@pytest.mark.parametrize("case", range(22))
def test_no_command_prints_a_traceback_on_hostile_input(
    case: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name, argv, code, said = hostile_commands(tmp_path)[case]
    got = main(argv)
    err = capsys.readouterr().err
    assert got == code, f"{name}: {err}"
    assert "Traceback" not in err, name
    lines = [line for line in err.splitlines() if line.startswith("duet: error:")]
    assert len(lines) == 1, f"{name}: {err}"
    assert said in lines[0], f"{name}: {lines[0]}"


def test_every_hostile_case_runs() -> None:
    # The parametrisation above counts the cases: keep the two in step.
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        assert len(hostile_commands(Path(d))) == 22


def test_a_missing_frontend_dependency_names_the_extra(tmp_path: Path) -> None:
    script = (
        "import sys; sys.modules['moderngl'] = None\n"
        "from pyengine.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "demo",
            "--frontend",
            "view3d",
            "--seconds",
            "1",
            "--screenshot",
            str(tmp_path / "v.png"),
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=default_data_dir(),
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "needs moderngl, which is not installed: pip install 'duet[view3d]'" in proc.stderr
