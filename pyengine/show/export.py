"""A rehearsal's takes and tables from its log (`duet export FILE`): the show run again
(`pyengine.show.replay`, so every tick is the one the audience saw) between two times, and
written as

- ``<dancer>.bvh``: each virtual dancer on the database's skeleton, a frame a tick (the
  core's streaming writer, as ``--record`` writes them): it loads back and builds into a
  graph, so a rehearsal can feed the database;
- ``performer.bvh``: the performer as Motive sent them, on their own skeleton, a frame a
  tick (the frame the engine had), from the first tick they were seen;
- ``beats.csv``: every beat of the show's clock (its engine time, wall-clock time, beat of
  the measure, tempo);
- ``ticks.csv``: a row a tick and dancer (where, facing where, in which mode, clip, edge and
  measure, the target and the performer, and Motive's timecode of the performer frame).
"""

from __future__ import annotations

import csv
import datetime
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pyengine.show.log import LogError, PerformerBody, PerformerFrame, ShowLog, Tick
from pyengine.show.replay import Mismatch, Replayer, compare

if TYPE_CHECKING:
    from pyengine._core import BvhWriter
    from pyengine.records import TickSnapshot
    from pyengine.show.log import Record

TICK_COLUMNS = (
    "tick",
    "time",
    "wall",
    "dancer",
    "x",
    "z",
    "heading",
    "mode",
    "clip",
    "edge",
    "frame",
    "measure",
    "beat",
    "target_x",
    "target_z",
    "performer_x",
    "performer_z",
    "timecode",
)
BEAT_COLUMNS = ("time", "wall", "tick", "beat", "downbeat", "bpm")


def parse_when(text: str, started: float) -> float:
    """Seconds since the show's start for ``text``: a number of seconds or ``+[H:]MM:SS``
    since the start, or ``HH:MM[:SS]`` the wall clock (local time) on the show's day."""
    t = text.strip()
    relative = t.startswith("+")
    t = t.removeprefix("+")
    try:
        return float(t)
    except ValueError:
        pass
    m = re.fullmatch(r"(\d+):(\d\d)(?::(\d\d(?:\.\d*)?))?", t)
    if m is None:
        raise ValueError(
            f"time {text!r}: give seconds, +[H:]MM:SS since the start, or HH:MM[:SS] on the "
            "show's clock"
        )
    a, b, c = int(m.group(1)), int(m.group(2)), m.group(3)
    if relative:
        return a * 60.0 + b if c is None else a * 3600.0 + b * 60.0 + float(c)
    day = datetime.datetime.fromtimestamp(started)
    at = day.replace(hour=a, minute=b, second=0, microsecond=0)
    seconds = at.timestamp() + (0.0 if c is None else float(c))
    if seconds < started - 12 * 3600:
        seconds += 24 * 3600  # past midnight: the show's next day
    return seconds - started


@dataclass
class Exported:
    """What an export wrote."""

    paths: list[Path] = field(default_factory=list)
    ticks: int = 0
    beats: int = 0
    performer_frames: int = 0
    timecode: str = ""
    """Motive's timecode of the performer take's first frame (empty without one)."""
    mismatch: Mismatch | None = None
    """Where the replay differed from the show (the takes are the replay's), or None."""


def _wall(t: float) -> str:
    return datetime.datetime.fromtimestamp(t).isoformat(timespec="milliseconds")


def export(
    log: ShowLog, out: Path, start: float | None = None, end: float | None = None
) -> Exported:
    """Write the takes and tables of ``log`` between ``start`` and ``end`` (seconds since
    the show's start; None: its start, its end) into the folder ``out``."""
    from pyengine._core import BvhWriter, global_to_local

    replayer = Replayer(log)
    graph = replayer.graph
    dt = graph.frame_time
    first = 0 if start is None else math.ceil(start / dt)
    last = math.inf if end is None else math.floor(end / dt)
    if last < first:
        raise ValueError(f"nothing to export: the end ({end} s) is before the start ({start} s)")
    out.mkdir(parents=True, exist_ok=True)
    done = Exported()
    ref = graph.clip_motion(0)
    parents = [int(p) for p in ref.parents]
    dancers: dict[str, BvhWriter] = {}
    body: list[PerformerBody] = []
    latest: list[PerformerFrame] = []
    performer: list[BvhWriter] = []
    ticks_file = (out / "ticks.csv").open("w", newline="", encoding="utf-8")
    beats_file = (out / "beats.csv").open("w", newline="", encoding="utf-8")
    rows, beats = csv.writer(ticks_file), csv.writer(beats_file)
    rows.writerow(TICK_COLUMNS)
    beats.writerow(BEAT_COLUMNS)
    last_beat: list[int | None] = [None]

    def on_input(record: Record) -> None:
        if isinstance(record, PerformerBody):
            body[:] = [record]
        elif isinstance(record, PerformerFrame):
            latest[:] = [record]

    def on_tick(snap: TickSnapshot, logged: Tick) -> None:
        if done.mismatch is None:
            done.mismatch = compare(snap, logged)  # said, and the replay's takes written
        if not first <= snap.tick <= last:
            return
        done.ticks += 1
        for d in snap.dancers:
            writer = dancers.get(d.dancer)
            if writer is None:
                writer = dancers[d.dancer] = BvhWriter(out / f"{d.dancer}.bvh", ref, dt)
            rot, trans = global_to_local(
                parents, d.positions.astype(np.float64), d.rotations.astype(np.float64)
            )
            writer.append_local(rot.astype(np.float64), trans.astype(np.float64))
            rows.writerow(_row(snap, d, logged, dt, latest[0] if latest else None))
        _performer_frame(out, dt, body, latest, performer, done)
        c = snap.clock
        if c is not None and c.bpm > 0:
            k = math.floor(c.beat)
            at = c.time - (c.beat - k) * 60.0 / c.bpm
            if k != last_beat[0] and at >= first * dt - 1e-9:  # a beat, not one begun before
                last_beat[0] = k
                beats.writerow(
                    (
                        f"{at:.4f}",
                        _wall(logged.wall - (snap.tick * dt - at)),
                        snap.tick,
                        k + 1,
                        int(k == 0),
                        f"{c.bpm:.3f}",
                    )
                )
                done.beats += 1

    try:
        replayer.run(on_tick=on_tick, on_input=on_input, check=False)
    finally:
        for w in (*dancers.values(), *performer):
            w.close()
        ticks_file.close()
        beats_file.close()
    if not done.ticks:
        raise LogError(f"{log.path}: no tick between {start} and {end} s")
    done.paths = [
        *(Path(w.path) for w in dancers.values()),
        *(Path(w.path) for w in performer),
        out / "beats.csv",
        out / "ticks.csv",
    ]
    return done


def _performer_frame(
    out: Path,
    dt: float,
    body: list[PerformerBody],
    latest: list[PerformerFrame],
    performer: list[BvhWriter],
    done: Exported,
) -> None:
    """The tick's performer frame (the latest the engine had) into their take."""
    from pyengine._core import BvhWriter

    if not body or not latest or body[0].offsets is None or not body[0].parents:
        return
    f = latest[0]
    if f.rotations is None or f.translations is None:
        return
    if not performer:
        b = body[0]
        performer.append(
            BvhWriter.from_bones(
                out / "performer.bvh",
                list(b.names),
                list(b.parents),
                np.asarray(b.offsets, dtype=np.float64),
                dt,
            )
        )
    if len(f.rotations) != len(body[0].names):
        return  # a frame of another skeleton (a restart): the next body starts anew
    performer[0].append_local(
        np.asarray(f.rotations, dtype=np.float64), np.asarray(f.translations, dtype=np.float64)
    )
    if done.performer_frames == 0:
        from pyengine.natnet.protocol import timecode_text

        done.timecode = timecode_text(f.timecode, f.subframe)
    done.performer_frames += 1


def _row(
    snap: TickSnapshot, d: TickSnapshot, logged: Tick, dt: float, frame: PerformerFrame | None
) -> tuple[Any, ...]:
    from pyengine.natnet.protocol import timecode_text

    p = d.performer
    return (
        snap.tick,
        f"{snap.tick * dt:.4f}",
        _wall(logged.wall),
        d.dancer,
        f"{d.root[0]:.4f}",
        f"{d.root[2]:.4f}",
        f"{d.heading:.4f}",
        d.mode,
        d.clip,
        d.edge,
        d.frame,
        "" if d.measure is None else d.measure,
        "" if d.beat is None else d.beat,
        "" if d.target is None else f"{d.target[0]:.4f}",
        "" if d.target is None else f"{d.target[1]:.4f}",
        "" if p is None else f"{p.position[0]:.4f}",
        "" if p is None else f"{p.position[1]:.4f}",
        "" if frame is None else timecode_text(frame.timecode, frame.subframe),
    )
