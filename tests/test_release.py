"""The release workflow (it runs on GitHub only): every platform a theatre has, every action
pinned to a commit, and each wheel smoke-tested on its own runner."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORKFLOW = ROOT / ".github" / "workflows" / "release.yml"


def test_every_action_is_pinned_to_a_commit() -> None:
    uses = re.findall(r"uses:\s*(\S+)(.*)", WORKFLOW.read_text())
    assert uses
    for action, comment in uses:
        assert re.fullmatch(r"[\w.-]+/[\w.-]+@[0-9a-f]{40}", action), action
        assert re.search(r"# v\d+\.\d+\.\d+", comment), f"{action}: say its tag"


def test_the_wheels_cover_the_platforms_and_are_each_smoke_tested() -> None:
    text = WORKFLOW.read_text()
    platforms = re.findall(r"platform: ([\w-]+)", text)
    assert platforms == [
        "linux-x86_64",
        "linux-aarch64",
        "macos-x86_64",
        "macos-arm64",
        "windows-x64",
    ]
    assert '"2014"' in text  # manylinux2014: a 2014-era glibc installs the Linux wheels
    assert '"$bin/duet" demo --seconds 5 --frontend none' in text
    assert "command: sdist" in text


def test_the_core_is_built_for_the_stable_abi() -> None:
    cargo = (ROOT / "Cargo.toml").read_text()
    assert re.search(r'pyo3 = \{[^}]*"abi3-py311"', cargo)
    assert '"generate-import-lib"' in cargo
    assert 'requires-python = ">=3.11"' in (ROOT / "pyproject.toml").read_text()
