"""Reading a TOML file (a show's setup file, a database manifest) into a table, with every
way it can fail said in one line that names the file."""

from __future__ import annotations

import tomllib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path


class TomlFileError(ValueError):
    """The file could not be read, or is not TOML; the message names the file."""


def read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise TomlFileError(f"{path}: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        raise TomlFileError(f"{path}: not valid TOML: not UTF-8 text ({e.reason})") from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise TomlFileError(f"{path}: not valid TOML: {e}") from e
    except RecursionError:
        # tomllib recurses once per level of nested arrays or inline tables.
        raise TomlFileError(f"{path}: not valid TOML: arrays or tables nested too deeply") from None
