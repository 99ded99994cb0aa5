"""Show logs for a user's own script: ``pyengine.log.open(FILE)`` reads one (`ShowLog`: its
header, its records in order, its ticks' snapshots), and the record types say what each
holds (docs/log-format.md). `pyengine.show.log` writes them; `duet replay` runs them again."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pyengine.show.log import (
    KINDS,
    ClockRead,
    Command,
    End,
    Event,
    LogError,
    LogHeader,
    Note,
    Paused,
    PerformerBody,
    PerformerFrame,
    Record,
    ShowLog,
    Tick,
    open_log,
)

if TYPE_CHECKING:
    from pathlib import Path

__all__ = [
    "KINDS",
    "ClockRead",
    "Command",
    "End",
    "Event",
    "LogError",
    "LogHeader",
    "Note",
    "Paused",
    "PerformerBody",
    "PerformerFrame",
    "Record",
    "ShowLog",
    "Tick",
    "open",
]


def open(path: str | Path) -> ShowLog:
    """The show log at ``path``; LogError if it is not one."""
    return open_log(path)
