"""The documentation's examples run as written."""

from __future__ import annotations

import re
from pathlib import Path

from pyengine.modes import unregister_mode

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.DOTALL)


def test_the_writing_a_mode_guide_runs() -> None:
    blocks = python_blocks(ROOT / "docs" / "writing-a-mode.md")
    assert blocks
    try:
        scope: dict[str, object] = {}
        exec(compile(blocks[0], "writing-a-mode.md", "exec"), scope)
        engine = scope["engine"]
        assert engine.snapshot.decision.mode == "stay-left"  # type: ignore[attr-defined]
    finally:
        unregister_mode("stay-left")
