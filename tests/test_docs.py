"""The documentation's examples run as written."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import pytest

from pyengine.engine.modes import unregister_mode

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.DOTALL)


def run_guide_block(index: int, mode: str) -> Any:
    """Run the guide's ``index``-th Python block, which registers ``mode``; its engine."""
    blocks = python_blocks(ROOT / "docs" / "writing-a-mode.md")
    assert len(blocks) > index
    try:
        scope: dict[str, object] = {}
        with warnings.catch_warnings():
            # A decision late on a loaded machine warns (and the random walk makes it); the
            # plugin still decides the rest, as the last decision's mode shows.
            warnings.filterwarnings("ignore", f"mode '{mode}' took over", RuntimeWarning)
            warnings.filterwarnings("ignore", f"mode '{mode}' is still busy", RuntimeWarning)
            exec(compile(blocks[index], "writing-a-mode.md", "exec"), scope)
        return scope["engine"]
    finally:
        unregister_mode(mode)


def test_the_writing_a_mode_guide_runs() -> None:
    engine = run_guide_block(0, "stay-left")
    assert engine.snapshot.decision.mode == "stay-left"


def test_the_guides_qualities_mode_runs() -> None:
    snap = run_guide_block(1, "rising").snapshot
    assert snap.decision.mode == "rising"
    assert snap.performer.qualities is not None


def test_the_guides_keep_clear_mode_slides_away() -> None:
    engine = run_guide_block(2, "wander")
    assert engine.mode == "wander"
    sx, _ = engine.snapshot.slide
    assert sx < -0.1, engine.snapshot.slide  # away from the performer half a meter off at +x


def _pictures() -> Any:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_pictures", ROOT / "docs" / "make_pictures.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _shows_what_its_caption_says(path: Path) -> None:
    """Both dancers (the frontends' pink and blue) and the target (yellow) are in the picture;
    in the ensemble's, each of the three dancers' colours and the performer's blue."""
    import numpy as np
    import pygame

    from pyengine.records import DANCER_COLOURS

    img = np.transpose(pygame.surfarray.array3d(pygame.image.load(str(path))), (1, 0, 2))
    rgb = img.astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    if path.name == "ensemble.png":
        for i, colour in enumerate(DANCER_COLOURS[:3]):
            near = np.abs(rgb - np.array(colour)).sum(axis=2) < 40
            assert int(near.sum()) > 100, f"{path.name} shows no dancer {i + 1}"
        assert int(((b > 180) & (r < 120) & (g > 140)).sum()) > 20, f"{path.name}: no performer"
        return
    dancer = (r > 180) & (g < 120) & (b > 100)
    performer = (b > 180) & (r < 120) & (g > 140)
    target = (r > 180) & (g > 150) & (b < 80)
    for what, mask in (("dancer", dancer), ("performer", performer), ("target", target)):
        assert int(mask.sum()) > 20, f"{path.name} shows no {what}"


def test_the_readme_pictures_show_what_their_captions_say(tmp_path: Path) -> None:
    pytest.importorskip("pygame")
    pytest.importorskip("moderngl")
    pictures = _pictures()
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name, caption in pictures.CAPTIONS.items():
        assert f"![{caption}](docs/img/{name})" in readme, name
        _shows_what_its_caption_says(ROOT / "docs" / "img" / name)
    # The script draws them anew, and what it draws passes the same check.
    for path in pictures.make(tmp_path):
        _shows_what_its_caption_says(path)


def test_the_tablet_pages_picture_shows_what_its_caption_says(tmp_path: Path) -> None:
    """Drawn by the tests' browser (skipped without one): the committed picture and a new one
    show the dancer, the performer and the target at a tablet's size."""
    pytest.importorskip("pygame")
    pytest.importorskip("websockets")
    import pygame

    from tests import browser

    pictures = _pictures()
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert f"![{pictures.WEB_CAPTION}](docs/img/{pictures.WEB_PICTURE})" in readme
    committed = ROOT / "docs" / "img" / pictures.WEB_PICTURE
    assert pygame.image.load(str(committed)).get_size() == browser.TABLET
    _shows_what_its_caption_says(committed)
    if browser.available() is not None:
        pytest.skip(browser.available())
    drawn = pictures.web_picture(tmp_path / pictures.WEB_PICTURE)
    assert pygame.image.load(str(drawn)).get_size() == browser.TABLET
    _shows_what_its_caption_says(drawn)


def test_the_foot_lock_picture_shows_the_slide_and_the_lock(tmp_path: Path) -> None:
    pytest.importorskip("pygame")
    import numpy as np
    import pygame

    pictures = _pictures()
    doc = (ROOT / "docs" / "motion-quality.md").read_text(encoding="utf-8")
    assert f"![{pictures.FOOT_LOCK_CAPTION}](img/{pictures.FOOT_LOCK_PICTURE})" in doc
    travel = pictures.foot_lock_picture(tmp_path / "footlock.png")
    # Unlocked, the planted ankle slides centimetres in the blend; locked, not at all.
    assert travel["off"] > 0.03
    assert travel["blends"] < 1e-3
    for path in (tmp_path / "footlock.png", ROOT / "docs" / "img" / pictures.FOOT_LOCK_PICTURE):
        img = np.transpose(pygame.surfarray.array3d(pygame.image.load(str(path))), (1, 0, 2))
        rgb = img.astype(int)
        half = rgb.shape[1] // 2

        def columns(colour: tuple[int, int, int], part: np.ndarray) -> int:
            mask = np.all(np.abs(part - np.array(colour)) < 30, axis=2)
            return int(mask.any(axis=0).sum())

        red = columns(pictures.OFF_COLOUR, rgb[:, :half])
        green = columns(pictures.ON_COLOUR, rgb[:, half:])
        # The red trail is wider than the green dot: the slide shows.
        assert red > green + 10, (red, green)
        assert green > 0


def test_the_readme_lists_every_built_in_mode_in_the_stage_views_key_order() -> None:
    import dataclasses

    from frontends.stage import MODE_KEY_COUNT, mode_keys
    from pyengine.engine.modes import BUILTIN, available_modes
    from tests.conftest import telemetry

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Modes", 1)[1].split("\n## ", 1)[0]
    listed = re.findall(r"^- `([a-z]+)`:", section, re.MULTILINE)
    assert listed == list(BUILTIN), listed
    # The keys are the engine's first modes: its built-ins come first.
    keyed = mode_keys(dataclasses.replace(telemetry(), modes=tuple(available_modes())))
    assert listed[:MODE_KEY_COUNT] == keyed
    assert f"number keys (1 to {MODE_KEY_COUNT}, in this order)" in section


def test_the_architecture_page_s_tree_is_the_tree() -> None:
    # Every source file is named in ARCHITECTURE.md's tree, and every file it names exists:
    # the page a newcomer reads first cannot drift from the rooms.
    text = (ROOT / "ARCHITECTURE.md").read_text()
    start = text.index("The tree is the same picture")
    block = text[text.index("```", start) + 3 :]
    block = block[: block.index("```")]
    named = set(re.findall(r"[\w.]+\.(?:rs|pyi|py|js|html|css)\b", block))
    sources = [
        p
        for base in ("rust/core/src", "rust/py/src", "pyengine", "frontends")
        for p in (ROOT / base).rglob("*")
        if p.suffix in (".rs", ".py", ".js", ".html", ".css") and "default_data" not in p.parts
    ]
    quiet = {"mod.rs", "__init__.py", "__main__.py", "build.rs"}
    missing = sorted(
        str(p.relative_to(ROOT)) for p in sources if p.name not in named and p.name not in quiet
    )
    assert missing == [], f"not in ARCHITECTURE.md's tree: {missing}"
    have = {p.name for p in sources} | {
        p.name for p in ROOT.glob("*/*.py*") if p.parts[-2] in ("docs", "data", "pyengine")
    }
    assert named <= have, f"named in the tree, not in the repository: {sorted(named - have)}"
    for folder in re.findall(r"^\s*(\w+)/", block, flags=re.M):
        assert (
            any(p.parent.name == folder or folder in p.parts for p in sources)
            or (ROOT / folder).exists()
        ), folder
