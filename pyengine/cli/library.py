"""``duet database``, ``duet build``, ``duet info``: the motion library."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyengine._core import FOOT_LOCK_MODES, TRANSITION_METHODS
from pyengine.cli.args import add_sources, positive, positive_int, threshold, weight
from pyengine.library.database import ClapBeats, Database
from pyengine.library.graph import (
    DEFAULT_WINDOW_SECONDS,
    build_graph,
    extend_graph,
    graph_report,
    graph_summary,
    load_graph,
    save_graph,
    takes_for,
)
from pyengine.paths import default_data_dir

if TYPE_CHECKING:
    import argparse


def _cmd_database(args: argparse.Namespace) -> int:
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    if args.json:
        if args.detect_beats or args.write_manifest:
            args.parser.error(
                "--json lists the database; --detect-beats and --write-manifest report as text"
            )
        _print_json(_database_summary(db, list(sources)))
        return 0
    where = ", ".join(str(s) for s in sources)
    print(f"motion database from {where}")
    print(
        f"{len(db)} clips, {db.total_frames} frames ({db.total_frames * db.frame_time:.1f} s) "
        f"at {db.frame_rate:.6g} fps, {len(db.joint_names)} joints, meters"
    )
    for line in db.report():
        print(f"  {line}")
    if args.detect_beats or args.write_manifest:
        found = db.detect_beats()
        print("beats from claps (and the audio beside a take):")
        for b in found:
            if b.bpm is None or b.first_downbeat is None:
                print(f"  {b.clip}: no steady claps ({len(b.claps)} claps)")
            else:
                print(
                    f"  {b.clip}: {b.count_in} claps at {b.bpm:.2f} BPM, first downbeat "
                    f"{b.first_downbeat:.3f} s"
                )
            if b.audio_file is not None:
                name = Path(b.audio_file).name
                if b.audio is None:
                    print(f"    {name}: too few beats to track")
                else:
                    print(
                        f"    {name}: {b.audio.bpm:.2f} BPM, first downbeat "
                        f"{b.audio.first_downbeat:.3f} s ({len(b.audio.beats)} beats)"
                    )
                why = b.disagreement()
                if why is not None:
                    print(f"    DISAGREE: {why}; the manifest takes the claps")
                elif b.audio is not None and b.bpm is not None:
                    print("    claps and audio agree")
        if args.write_manifest:
            _write_manifest(db, found, args.write_manifest, args.beats_per_measure)
            print(f"wrote {args.write_manifest}")
    return 0


def _write_manifest(db: Database, found: list[ClapBeats], out: Path, beats: int) -> None:
    """A manifest of the database's clips with the music their claps give (a clip without a
    count-in keeps the music it had)."""
    lines = [
        "# Written by duet database --write-manifest: tempo and first downbeat from claps.",
        "[database]",
        f"frame_rate = {db.frame_rate:.9g}",
    ]
    if db.root is not None:
        lines.append(f"root = {_toml(db.root)}")
    for clip, beat in zip(db, found, strict=True):
        music = beat.music(beats) or clip.music
        rel = os.path.relpath(clip.source, out.resolve().parent)
        lines += ["", "[[clip]]", f"file = {_toml(rel)}", f"name = {_toml(clip.name)}"]
        lines.append(f"unit = {_toml(clip.unit)}")
        if clip.style is not None:
            lines.append(f"style = {_toml(clip.style)}")
        why = beat.disagreement()
        if why is not None:
            lines.append(f"# claps and audio disagree: {why}")
        if music is not None:
            lines += [
                f"bpm = {music.bpm:.6g}",
                f"beats_per_measure = {music.beats_per_measure}",
                f"first_downbeat = {music.first_downbeat:.6g}",
            ]
    # Atomic: a temporary file beside it, then a rename.
    fd, tmp = tempfile.mkstemp(dir=out.resolve().parent, prefix=f".{out.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("\n".join(lines) + "\n")
        Path(tmp).replace(out)
    except BaseException:
        with contextlib.suppress(OSError):
            Path(tmp).unlink()
        raise


def writable(path: Path) -> None:
    """OSError naming ``path`` unless a file can be written there (its folder exists, is a
    folder, and takes new files), checked before any long work that would end by writing it."""
    folder = path.resolve().parent
    if not folder.is_dir():
        raise OSError(f"cannot write {path}: the folder {folder} does not exist")
    if path.is_dir():
        raise OSError(f"cannot write {path}: it is a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.")
    except OSError as e:
        raise OSError(f"cannot write {path}: {e.strerror or e}") from None
    os.close(fd)
    Path(probe).unlink()


def _toml(text: str) -> str:
    """A TOML basic string."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'


def _cmd_build(args: argparse.Namespace) -> int:
    if args.add or args.to:
        return _add_takes(args)
    output = args.output or Path("motion.duetgraph")
    writable(output)  # before the work, not after it
    if args.workers is not None:
        from pyengine.library.distributed import check_workers

        check_workers(args.workers)
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    graph = build_graph(
        db,
        window=args.window,
        threshold=args.threshold,
        weights=dict(args.weight) if args.weight else None,
        measure=True if args.measure else None,
        progress=not args.quiet,
        transition=args.transition,
        cluster=args.cluster,
        workers=args.workers,
        analysis_rate=args.analysis_rate,
    )
    save_graph(graph, output)
    print(f"wrote {output}")
    for line in graph_report(graph):
        print(f"  {line}")
    return 0


def _add_takes(args: argparse.Namespace) -> int:
    """``duet build --add TAKES... --to GRAPH``: the graph with the takes added, searching
    only the new pairs; written over GRAPH unless ``-o`` names another file."""
    if not (args.add and args.to):
        raise ValueError("--add TAKES... and --to GRAPH go together")
    own = {
        "sources": bool(args.sources),
        "--window": args.window != DEFAULT_WINDOW_SECONDS,
        "--threshold": args.threshold is not None,
        "--weight": bool(args.weight),
        "--measure": args.measure,
        "--transition": args.transition != TRANSITION_METHODS[0],
        "--cluster": args.cluster is not None,
        "--workers": args.workers is not None,
        "--analysis-rate": args.analysis_rate is not None,
    }
    given = [name for name, set_ in own.items() if set_]
    if given:
        raise ValueError(
            f"--add: {', '.join(given)} cannot be given: the takes join the "
            f"graph with its own parameters (see duet info {args.to})"
        )
    output = args.output or args.to
    writable(output)
    graph = load_graph(args.to)
    takes = takes_for(graph, *args.add, unit=args.unit)
    extended = extend_graph(graph, takes, progress=not args.quiet)
    save_graph(extended, output)
    added = ", ".join(c.name for c in takes)
    print(f"wrote {output}: {len(takes)} take{'s' * (len(takes) != 1)} added ({added})")
    for line in graph_report(extended):
        print(f"  {line}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    graph = load_graph(args.graph)
    summary: dict[str, Any] = {"graph": str(args.graph), **graph_summary(graph)}
    if not args.json:
        print(f"{args.graph}")
        for line in graph_report(graph):
            print(f"  {line}")
    missed: list[str] = []
    if args.quality:
        from pyengine.library.quality import quality_report
        from pyengine.show.codec import to_plain

        report = quality_report(
            graph, seconds=args.minutes * 60, seed=args.seed, foot_lock=args.foot_lock
        )
        missed = report.failures()
        summary["quality"] = {**to_plain(report), "missed": missed}
        if not args.json:
            print("quality")
            for line in report.lines():
                print(f"  {line}")
            for line in missed:
                print(f"  missed: {line}")
    if args.json:
        _print_json(summary)
    return 1 if missed and args.strict else 0


def _print_json(data: Any) -> None:
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    print()


def _database_summary(db: Database, sources: list[Path]) -> dict[str, Any]:
    """The database as plain data (``duet database --json``; `Database.report` says it)."""
    return {
        "sources": [str(s) for s in sources],
        "frames": db.total_frames,
        "seconds": db.total_frames * db.frame_time,
        "frame_rate": db.frame_rate,
        "joints": list(db.joint_names),
        "carrier": db.carrier,
        "clips": [
            {
                "name": c.name,
                "frames": c.num_frames,
                "seconds": c.duration,
                "source_frame_rate": 1 / c.source_frame_time,
                "unit": c.unit,
                "unit_detected": c.unit_detected,
                "music": None
                if c.music is None
                else {
                    "bpm": c.music.bpm,
                    "beats_per_measure": c.music.beats_per_measure,
                    "first_downbeat": c.music.first_downbeat,
                },
                "style": c.style,
                "glitches": len(c.glitches),
                "notes": list(c.notes),
            }
            for c in db
        ],
    }


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register the library's commands."""
    d = sub.add_parser(
        "database",
        help="load a motion database and report its clips",
        description="Load BVH files, folders or a manifest.toml (default: the embedded data), "
        "convert them to meters and one frame rate, and report every clip.",
    )
    add_sources(d)
    d.add_argument(
        "--detect-beats",
        action="store_true",
        help="find each clip's count-in claps and report the tempo and first downbeat",
    )
    d.add_argument(
        "--write-manifest",
        type=Path,
        metavar="OUT.toml",
        help="write a manifest of these clips with the music their claps give",
    )
    d.add_argument(
        "--beats-per-measure",
        type=int,
        default=4,
        help="the meter written with detected tempos (default 4)",
    )
    d.add_argument("--json", action="store_true", help="print the database as JSON")
    d.set_defaults(func=_cmd_database, parser=d)
    b = sub.add_parser(
        "build",
        help="build a motion graph file from BVH files, folders or a manifest",
        description="Build the motion graph of a database (default: the embedded data) and "
        "save it, or add takes to a graph already built (--add TAKES... --to GRAPH: only the "
        "new pairs are searched, and the result is the graph a full build would give). Shows "
        "a progress bar; Ctrl-C stops it and writes nothing.",
    )
    add_sources(b)
    b.add_argument(
        "-o",
        "--output",
        type=Path,
        help="graph file to write (default motion.duetgraph, or the --to graph)",
    )
    b.add_argument(
        "--add",
        nargs="+",
        type=Path,
        metavar="TAKE",
        help="BVH files, folders or a manifest to add to the --to graph",
    )
    b.add_argument("--to", type=Path, metavar="GRAPH", help="the graph file --add extends")
    b.add_argument(
        "--analysis-rate",
        type=positive,
        metavar="FPS",
        help="search distances at this rate (30 for 120 fps takes: about 1/16 of the pairs), "
        "refining the minima at the full rate; a few transitions are missed",
    )
    where = b.add_mutually_exclusive_group()
    where.add_argument(
        "--cluster",
        metavar="tcp://HOST:8786",
        help="run the all-pairs search on this Dask scheduler's workers (the same graph)",
    )
    where.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="run the all-pairs search on a local Dask cluster of N processes (at most "
        "this machine's cores)",
    )
    b.add_argument(
        "--window",
        type=float,
        default=DEFAULT_WINDOW_SECONDS,
        help=f"window and blend length, seconds (default {DEFAULT_WINDOW_SECONDS:.3g})",
    )
    b.add_argument(
        "--threshold",
        type=threshold,
        help="absolute distance (0.8), percentile of all pair distances (0.5%%), or "
        "coverage[:90%%]: the lowest threshold whose graph plays that share of the frames",
    )
    b.add_argument(
        "--weight",
        type=weight,
        action="append",
        metavar="JOINT=W",
        help="override one joint's distance weight (repeatable)",
    )
    b.add_argument(
        "--measure",
        action="store_true",
        help="measure-synchronous graph from each clip's tempo (bpm in the manifest)",
    )
    b.add_argument(
        "--transition",
        choices=TRANSITION_METHODS,
        default=TRANSITION_METHODS[0],
        help="how transitions play: an ease-in/out blend of the two windows, or Holden's "
        "inertialization (default %(default)s)",
    )
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_build)
    i = sub.add_parser("info", help="report a graph file's statistics")
    i.add_argument("graph", type=Path, help="a graph file written by duet build")
    i.add_argument(
        "--quality",
        action="store_true",
        help="walk the graph and measure foot sliding, rotation jumps, speeds, coverage, "
        "stage keeping and repeats against the source",
    )
    i.add_argument("--minutes", type=positive, default=10.0, help="length of the walk (default 10)")
    i.add_argument("--seed", type=int, default=0, help="the walk's seed (default 0)")
    i.add_argument(
        "--foot-lock",
        choices=FOOT_LOCK_MODES,
        default=FOOT_LOCK_MODES[0],
        help="where the walk holds planted feet (default %(default)s)",
    )
    i.add_argument("--strict", action="store_true", help="exit 1 when a quality target is missed")
    i.add_argument("--json", action="store_true", help="print the figures as JSON")
    i.set_defaults(func=_cmd_info)
