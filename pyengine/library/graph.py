"""Frame distances and motion graphs: the Python face of the core's graph builder.

The distance (Kovar, Gleicher and Pighin 2002) compares the ``k`` frames starting at ``A_i``
with the ``k`` frames ending at ``B_j`` as weighted clouds of joint positions, after the
rotation about the vertical axis and the floor translation that align them best:

    D = min over theta, x0, z0 of  sum_i w_i |p_i - T(p'_i)|^2

in the motions' own units (squared). Weights are per joint, by name; see `joint_weights`.

Thresholds (`build_graph`):

- a number is **absolute**: keep candidates with ``D <= threshold``;
- a string ``"N%"`` is **relative**: keep candidates below the N-th percentile of the
  distances of all valid frame pairs (free graphs: every pair outside the trivial band;
  measure-synchronous graphs: every pair of measure boundaries);
- ``"coverage"`` (or ``"coverage:85%"``) picks the **lowest threshold whose graph plays** that
  share of the database's frames (default `pyengine._core.DEFAULT_COVERAGE`, 90%) in its
  largest strongly connected component: what a single long clip needs, where a percentile
  keeps only the transitions of its most self-similar stretch.

`MotionGraph.threshold` reports the value used either way, and `MotionGraph.report` also
gives it as an RMS point distance in meters, ``sqrt(D / (k * sum of weights))``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from pyengine import _core
from pyengine._core import (
    BUILD_STAGES,
    DEFAULT_COVERAGE,
    TRANSITION_METHODS,
    GraphFileError,
    Motion,
    default_joint_weight,
    dumps_graph,
    save_graph,
)
from pyengine.library.database import Database, DatabaseError, Music
from pyengine.records import Edge, Placement, Pruned, Qualities, ThresholdRule, Transition

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    import numpy.typing as npt


class MotionGraph(_core.MotionGraph):
    """A motion graph (the core's, shared, not copied), its records read as the
    `pyengine.records` types: the binding hands their fields over as plain values and they
    become records here, so each record is defined once, on this side."""

    def edge(self, index: int) -> Edge:
        """One edge and its annotations."""
        d = self.edge_fields(index)
        d["align"] = Placement(*d["align"])
        d["tail"] = tuple(d["tail"])
        d["displacement"] = tuple(d["displacement"])
        d["head_end"] = tuple(d["head_end"])
        d["qualities"] = Qualities(**d["qualities"])
        return Edge(**d)

    def transition(self, index: int) -> Transition:
        """One kept transition."""
        d = self.transition_fields(index)
        d["align"] = Placement(*d["align"])
        return Transition(**d)

    @property
    def threshold_rule(self) -> ThresholdRule:
        """The threshold rule asked for."""
        return ThresholdRule(*self.threshold_fields)

    @property
    def pruned(self) -> Pruned:
        """What pruning to the largest strongly connected component removed."""
        return Pruned(**self.pruned_fields)


def as_graph(graph: _core.MotionGraph) -> MotionGraph:
    """``graph`` as a `MotionGraph` (itself when it is one; else a view sharing its data)."""
    return graph if isinstance(graph, MotionGraph) else MotionGraph(graph)


def loads_graph(data: bytes, name: str = "<bytes>") -> MotionGraph:
    """A graph from a graph file's bytes (`dumps_graph`); ``name`` appears in errors."""
    return MotionGraph(_core.loads_graph(data, name))


DEFAULT_WINDOW_SECONDS = 1.0 / 3.0
"""Kovar's window, about a third of a second."""

DEFAULT_THRESHOLD = "0.5%"
"""Free graphs: the 0.5th percentile of all pair distances (about 2 cm RMS on the default
data, 7 cm on the CMU salsa takes)."""

DEFAULT_MEASURE_THRESHOLD = "10%"
"""Measure-synchronous graphs: the 10th percentile of the boundary-pair distances (fewer,
better-matched pairs, since boundaries are chosen by the music, not by the motion)."""

STAGES: tuple[str, ...] = tuple(BUILD_STAGES)
"""The stages a build reports to its progress callback, in order (named by the core)."""


class FrameDistance(NamedTuple):
    """A windowed distance and the alignment of the B window that achieves it."""

    distance: float
    align: Placement
    """Turns and moves the B window onto the A window."""


def frames_in_window(frame_time: float, seconds: float = DEFAULT_WINDOW_SECONDS) -> int:
    """The window length in frames for ``seconds`` at ``frame_time`` (at least 2)."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"the window must be a positive number of seconds, got {seconds}")
    frames = seconds / frame_time
    if not math.isfinite(frames):
        raise ValueError(f"a window of {seconds:g} s is not a number of frames")
    return max(2, round(frames))


def joint_weights(
    joint_names: Sequence[str],
    weights: Mapping[str, float] | None = None,
    carrier: int = 0,
    parents: Sequence[int] | None = None,
) -> list[float]:
    """Per-joint distance weights: name-based defaults, overridden by ``weights``.

    Defaults: the root 2, hips and legs 1.5, fingers, toes and eyes 0.1, everything else 1.
    With a ``carrier`` below a dummy root (`pyengine._core.carrier_joint`), the carrier
    weighs as the root and the joints above it (``parents`` gives them) weigh 0: a point that
    never moves would only penalise the alignment's floor shift.
    A name in ``weights`` that is not a joint is an error (a typo would silently do nothing).
    """
    out = [default_joint_weight(n, i == carrier) for i, n in enumerate(joint_names)]
    if carrier and parents is not None:
        j = int(parents[carrier])
        while j >= 0:
            out[j] = 0.0
            j = int(parents[j])
    if weights:
        index = {n: i for i, n in enumerate(joint_names)}
        unknown = [n for n in weights if n not in index]
        if unknown:
            raise ValueError(
                f"weights name joints the skeleton does not have: {', '.join(map(repr, unknown))}"
            )
        for name, w in weights.items():
            if not (math.isfinite(w) and w >= 0):
                raise ValueError(f"weight of joint {name!r} must be a number >= 0, got {w}")
            out[index[name]] = float(w)
    if sum(out) <= 0:
        raise ValueError("all joint weights are zero")
    return out


def frame_distance(
    a: Motion,
    i: int,
    b: Motion,
    j: int,
    window_frames: int | None = None,
    weights: Mapping[str, float] | None = None,
) -> FrameDistance:
    """``D(a_i, b_j)``: the ``window_frames`` frames starting at frame ``i`` of ``a`` against
    the ``window_frames`` frames ending at frame ``j`` of ``b``, with the aligning
    placement of ``b``.

    The window defaults to a third of a second at ``a``'s rate. Units are the motions' own.
    """
    k = window_frames if window_frames is not None else frames_in_window(a.frame_time)
    w = joint_weights(a.joint_names, weights)
    d, placement = _core.frame_distance(a, i, b, j, k, w)
    return FrameDistance(d, Placement(*placement))


_MATRIX_LIMIT = 1 << 27


def distance_matrix(
    a: Motion,
    b: Motion | None = None,
    window_frames: int | None = None,
    weights: Mapping[str, float] | None = None,
) -> npt.NDArray[np.float64]:
    """The full distance matrix of ``a`` against ``b`` (default: ``a`` itself).

    Element ``[i, c]`` is ``D(a_i, b_{c + k - 1})``: rows are windows starting at frame ``i``,
    columns windows ending at frame ``c + k - 1``; shape ``(Fa - k + 1, Fb - k + 1)``. For
    inputs small enough to hold it (at most 2**27 elements); `build_graph` streams instead.
    """
    other = a if b is None else b
    k = window_frames if window_frames is not None else frames_in_window(a.frame_time)
    cells = max(0, a.num_frames - k + 1) * max(0, other.num_frames - k + 1)
    if cells > _MATRIX_LIMIT:
        raise ValueError(
            f"a {a.num_frames} x {other.num_frames}-frame distance matrix has {cells} elements, "
            f"more than {_MATRIX_LIMIT}; use build_graph, which never holds the whole matrix"
        )
    return _core.distance_matrix(a, other, k, joint_weights(a.joint_names, weights))


def parse_threshold(threshold: float | str) -> ThresholdRule:
    """The one threshold grammar (the API and the command line read it): a
    number (an absolute distance), a percentile like ``"0.5%"``, or ``"coverage"`` with an
    optional share like ``"coverage:90%"``. A bad one is a `ValueError` saying the forms."""
    if isinstance(threshold, str):
        text = threshold.strip()
        if text.lower().startswith("coverage"):
            share = text[len("coverage") :].strip().lstrip(":").strip()
            if not share:
                return ThresholdRule("coverage", DEFAULT_COVERAGE)
            try:
                c = float(share[:-1]) / 100.0 if share.endswith("%") else float(share)
            except ValueError:
                c = math.nan
            if not 0 < c <= 1:
                raise ValueError(
                    f"threshold {threshold!r}: the coverage must be a share of the frames in "
                    "(0, 100%], like 'coverage:90%'"
                )
            return ThresholdRule("coverage", c)
        if not text.endswith("%"):
            return parse_threshold(_absolute(threshold, text))
        try:
            q = float(text[:-1]) / 100.0
        except ValueError:
            raise ValueError(f"threshold {threshold!r} is not a percentage") from None
        if not 0 < q <= 1:
            raise ValueError(f"threshold {threshold!r}: the percentile must be in (0, 100]")
        return ThresholdRule("quantile", q)
    value = float(threshold)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"an absolute threshold must be a finite distance >= 0, got {threshold}")
    return ThresholdRule("absolute", value)


def _absolute(threshold: str, text: str) -> float:
    """A threshold's text that is neither a percentile nor a coverage, as a distance."""
    try:
        return float(text)
    except ValueError:
        raise ValueError(
            f"threshold {threshold!r}: give a number (absolute), a percentile like '1%' "
            "or a coverage like 'coverage:90%'"
        ) from None


def _measure_spec(
    database: Database, measure: bool | int | Music | None
) -> tuple[int, int | None, list[int]] | None:
    if measure is None or measure is False:
        return None
    ft = database.frame_time
    if isinstance(measure, bool):
        missing = [c.name for c in database if c.music is None]
        if missing:
            raise DatabaseError(
                "measure-synchronous graphs need every clip's tempo; no music for "
                + ", ".join(missing)
                + " (give bpm in the manifest",
                python=", or pass measure=Music(...))",
                command=": `duet database TAKES --write-manifest OUT.toml` writes one with the "
                "tempo the takes' count-in claps give)",
            )
        musics = [c.music for c in database if c.music is not None]
    elif isinstance(measure, Music):
        musics = [measure] * len(database)
    else:
        if measure < 2:
            raise ValueError(f"a measure must be at least 2 frames, got {measure}")
        return (int(measure), None, [0] * len(database))
    sizes = [m.frames_per_measure(ft) for m in musics]
    frames = round(sizes[0])
    beats = musics[0].beats_per_measure
    for clip, size, music in zip(database, sizes, musics, strict=True):
        if round(size) != frames:
            raise DatabaseError(
                f"clip {clip.name!r} has {size:.2f} frames per measure, the first clip "
                f"{sizes[0]:.2f}; a measure-synchronous graph needs one measure length"
            )
        if music.beats_per_measure != beats:
            raise DatabaseError(
                f"clip {clip.name!r} has {music.beats_per_measure} beats per measure, the "
                f"first clip {beats}; a measure-synchronous graph needs one meter"
            )
    downbeats = [round(m.first_downbeat / ft) for m in musics]
    return (frames, beats, downbeats)


class _Bar:
    """A rich progress bar on stderr for a build, one task per stage."""

    def __init__(self) -> None:
        self.progress = Progress(
            TextColumn("[bold]{task.description:<12}"),
            BarColumn(),
            TaskProgressColumn(),
            TimeElapsedColumn(),
            TextColumn("eta"),
            TimeRemainingColumn(),
            console=Console(file=sys.stderr),
        )
        self.task: TaskID | None = None
        self.stage = ""

    def __call__(self, done: int, total: int, stage: str) -> None:
        if self.task is None:
            self.progress.start()
        if stage != self.stage:
            self._finish_task()
            self.task = self.progress.add_task(stage, total=max(total, 1))
            self.stage = stage
        if self.task is not None:
            self.progress.update(self.task, completed=done, total=max(total, 1))

    def _finish_task(self) -> None:
        if self.task is not None:
            t = self.progress.tasks[-1]
            self.progress.update(self.task, completed=t.total)

    def close(self, ok: bool) -> None:
        if self.task is not None:
            if ok:
                self._finish_task()
            self.progress.stop()


def build_graph(
    database: Database,
    window: float = DEFAULT_WINDOW_SECONDS,
    threshold: float | str | None = None,
    weights: Mapping[str, float] | None = None,
    measure: bool | int | Music | None = None,
    band: float | None = None,
    progress: bool | Callable[[int, int, str], None] = True,
    transition: str = TRANSITION_METHODS[0],
    cluster: str | None = None,
    workers: int | None = None,
    analysis_rate: float | None = None,
) -> MotionGraph:
    """Build the motion graph of a database.

    - ``window``: seconds (default 1/3); also the length of every blend.
    - ``threshold``: absolute ``D`` or a percentile string (module docs); default
      `DEFAULT_THRESHOLD`, or `DEFAULT_MEASURE_THRESHOLD` for measure-synchronous graphs.
    - ``weights``: per-joint overrides of the default weights (`joint_weights`).
    - ``measure``: ``True`` for a measure-synchronous graph from each clip's `Music`, a
      `Music` for all clips, or a number of frames per measure (downbeat at frame 0).
    - ``band``: seconds around the trivial diagonal of a clip with itself that are not
      candidates (default: the window).
    - ``transition``: how transitions play, one of `pyengine._core.TRANSITION_METHODS`:
      ``"blend"`` (Kovar's ease-in/out blend, the default) or ``"inertialize"`` (Holden's:
      the destination at once, the difference decaying over the window).
    - ``cluster``: the address of a Dask scheduler (``tcp://host:8786``) whose workers run
      the all-pairs search of a free graph; ``workers``: run it on a local cluster of that
      many processes instead. The graph is identical to a build without them
      (`pyengine.library.distributed`).
    - ``analysis_rate``: frames per second to search distances at (a free graph of a
      high-rate database: 30 for 120 fps takes searches every 4th frame, about 1/16 of the
      pairs); the minima found are refined at the full rate, where the threshold, the
      alignments and the blends are computed. Some transitions the full search finds are
      missed (`analysis_report` counts them). ``None``: every frame.
    - ``progress``: ``True`` for a progress bar on stderr, ``False`` for none, or a callable
      ``(done, total, stage)``. Ctrl-C stops the build with `KeyboardInterrupt`.
    """
    if len(database) == 0:
        raise DatabaseError("the database is empty: add clips before building a graph")
    if workers is not None:
        from pyengine.library.distributed import check_workers

        check_workers(workers)  # before any work
    ft = database.frame_time
    k = frames_in_window(ft, window)
    longest = max(database.clips, key=lambda c: c.num_frames)
    if k > longest.num_frames:
        # Every pair would be refused window by window after minutes of work; say it now.
        raise ValueError(
            f"a window of {window:g} s ({k} frames) is longer than every clip (the longest, "
            f"{longest.name!r}, is {longest.duration:.3g} s): use a shorter window"
        )
    spec = _measure_spec(database, measure)
    rule = parse_threshold(
        threshold
        if threshold is not None
        else (DEFAULT_MEASURE_THRESHOLD if spec else DEFAULT_THRESHOLD)
    )
    band_frames = k if band is None else max(0, round(band / ft))
    stride = analysis_stride(database.frame_rate, analysis_rate, k)
    names = database.joint_names
    carrier = names.index(database.carrier)
    w = joint_weights(names, weights, carrier, database.reference.parents.tolist())
    clips = [(c.name, c.motion) for c in database]
    bar: _Bar | None = None
    callback: Callable[[int, int, str], None] | None = None
    if progress is True:
        bar = _Bar()
        callback = bar
    elif callable(progress):
        callback = progress

    ok = False
    try:
        named = carrier if database.root is not None else None
        styles = [c.style for c in database]
        found = None
        if cluster is not None or workers is not None:
            if spec is not None:
                raise ValueError(
                    "a measure-synchronous graph compares measure boundaries only, which "
                    "is quick: build it without a cluster"
                )
            if stride > 1:
                raise ValueError(
                    "an analysis rate searches 1/stride² of the pairs on this machine; give "
                    "it or a cluster, not both"
                )
            from pyengine.library import distributed

            motions = [m for _, m in clips]
            found = distributed.search(
                motions, w, k, band_frames, cluster=cluster, workers=workers, progress=callback
            )
        graph = _core.build_graph(
            clips,
            k,
            w,
            rule,
            band_frames,
            spec,
            callback,
            transition,
            named,
            styles,
            found,
            stride,
        )
        ok = True
        return MotionGraph(graph)
    finally:
        if bar is not None:
            bar.close(ok)


def analysis_stride(frame_rate: float, analysis_rate: float | None, window: int) -> int:
    """Every how many frames a search at ``analysis_rate`` fps looks (1 for ``None``)."""
    if analysis_rate is None:
        return 1
    if not (math.isfinite(analysis_rate) and analysis_rate > 0):
        raise ValueError(f"an analysis rate must be a positive number of fps, got {analysis_rate}")
    stride = max(1, round(frame_rate / analysis_rate))
    if stride > window // 2:
        raise ValueError(
            f"an analysis rate of {analysis_rate:g} fps is too coarse for a {window}-frame "
            f"window at {frame_rate:.6g} fps (at least {frame_rate / (window // 2):.3g} fps)"
        )
    return stride


@dataclass(frozen=True)
class AnalysisReport:
    """What a search at an analysis rate found against the search of every frame, both with
    the full search's threshold (`analysis_report`)."""

    full_seconds: float
    coarse_seconds: float
    stride: int
    threshold: float
    full: int
    """Transitions under the threshold the full-rate search finds (before pruning)."""
    kept: int
    """Of those, the ones the coarse search finds too (the same frame pair)."""
    near: int
    """Of the missed, those the coarse search finds within a frame of the pair."""
    extra: int
    """Transitions under the threshold the coarse search finds that the full one does not."""

    @property
    def missed(self) -> int:
        return self.full - self.kept

    @property
    def kept_share(self) -> float:
        return self.kept / max(self.full, 1)

    @property
    def speedup(self) -> float:
        return self.full_seconds / max(self.coarse_seconds, 1e-9)

    def lines(self) -> list[str]:
        return [
            f"full rate: {self.full_seconds:.3f} s; every {_ordinal(self.stride)} frame: "
            f"{self.coarse_seconds:.3f} s ({self.speedup:.1f}x faster)",
            f"threshold D <= {self.threshold:.6g}: the full search finds {self.full} "
            f"transitions, the coarse one keeps {self.kept} ({self.kept_share:.1%}) and "
            f"misses {self.missed} ({self.near} of them within a frame); "
            f"{self.extra} it finds are not among the full search's",
        ]


def _under(graph: MotionGraph, threshold: float) -> set[tuple[int, int]]:
    """The frame pairs of the candidates under ``threshold`` whose destination goes on."""
    found = graph.search_candidates()
    if found is None:
        raise ValueError("the graph keeps no candidates (a measure-synchronous graph?)")
    ends = np.cumsum([graph.clip_motion(c).num_frames for c in range(len(graph.clip_names))])
    m = found.minima()
    keep = m[:, 2] <= threshold
    to = m[:, 1].astype(np.int64)
    clip_end = ends[np.searchsorted(ends, to, side="right")]
    keep &= to + 1 < clip_end
    return {(int(a), int(b)) for a, b in m[keep, :2]}


def analysis_report(
    database: Database, analysis_rate: float, threshold: float | str | None = None
) -> AnalysisReport:
    """Build ``database``'s free graph at the full rate and at ``analysis_rate`` (the latter
    with the former's resolved threshold, as an absolute one) and compare the transitions
    each finds under that threshold, before pruning."""
    import time

    t = time.perf_counter()
    full = build_graph(database, threshold=threshold, progress=False)
    full_seconds = time.perf_counter() - t
    t = time.perf_counter()
    coarse = build_graph(
        database, threshold=full.threshold, progress=False, analysis_rate=analysis_rate
    )
    coarse_seconds = time.perf_counter() - t
    a, b = _under(full, full.threshold), _under(coarse, full.threshold)
    missed = a - b
    near = sum(
        1 for i, j in missed if any((i + di, j + dj) in b for di in (-1, 0, 1) for dj in (-1, 0, 1))
    )
    return AnalysisReport(
        full_seconds=full_seconds,
        coarse_seconds=coarse_seconds,
        stride=coarse.analysis_stride,
        threshold=full.threshold,
        full=len(a),
        kept=len(a & b),
        near=near,
        extra=len(b - a),
    )


def takes_for(graph: MotionGraph, *sources: str | Path, unit: str | None = None) -> Database:
    """New takes (BVH files, folders or a manifest) as a database that fits ``graph``: in
    meters, resampled to its rate, mapped onto its skeleton, ready for `extend_graph`."""
    base = Database(graph.frame_time, reference=graph.clip_motion(0), root=graph.carrier)
    db = Database.load(*sources, unit=unit, into=base)
    clash = sorted(set(graph.clip_names) & {c.name for c in db})
    if clash:
        raise DatabaseError(
            f"the graph already has clips named {', '.join(map(repr, clash))}; "
            "rename the new takes (a manifest's name = ...)"
        )
    return db


def extend_graph(
    graph: MotionGraph,
    database: Database,
    progress: bool | Callable[[int, int, str], None] = True,
) -> MotionGraph:
    """``graph`` with the clips of ``database`` added (make it with `takes_for`).

    The result is exactly the graph `build_graph` gives for the graph's clips and the new
    ones with the graph's own window, weights, band, threshold rule and transition method:
    only the new pairs (the new clips against every clip and themselves) are searched; the
    stored candidates are merged with them, then the threshold, the transitions, pruning and
    the annotations of the edges that changed are done again. Measure-synchronous graphs,
    and files from before graph format 5, are built again instead (the error says so).
    ``progress`` as for `build_graph`.
    """
    if len(database) == 0:
        raise DatabaseError("no takes to add")
    if abs(database.frame_time - graph.frame_time) > 1e-9 * graph.frame_time:
        raise DatabaseError(
            f"the takes are at {database.frame_rate:.6g} fps, the graph at "
            f"{1 / graph.frame_time:.6g} fps (load them with takes_for)"
        )
    clips = [(c.name, c.motion) for c in database]
    styles = [c.style for c in database]
    bar = _Bar() if progress is True else None
    callback = bar if bar is not None else (progress if callable(progress) else None)
    ok = False
    try:
        extended = _core.extend_graph(graph, clips, styles, callback)
        ok = True
        return MotionGraph(extended)
    finally:
        if bar is not None:
            bar.close(ok)


def load_graph(path: str | Path) -> MotionGraph:
    """Read a graph file written by `save_graph` (raises `GraphFileError` if bad)."""
    return MotionGraph(_core.load_graph(Path(path)))


def _ordinal(x: float) -> str:
    """``1st``, ``2nd``, ``0.5th``, ``12th``: English ordinals of a percentile."""
    text = f"{x:g}"
    if x != int(x):
        return text + "th"
    n = int(x)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return text + suffix


def graph_summary(graph: MotionGraph) -> dict[str, Any]:
    """The graph's figures as plain data (``duet info --json``; `graph_report` says them)."""
    k = graph.window_frames
    rms = math.sqrt(graph.threshold / (k * sum(graph.weights))) if graph.threshold > 0 else 0.0
    rule, value = graph.threshold_rule
    pruned = graph.pruned
    styles: dict[str, int] = {}
    for st in graph.clip_styles:
        if st is not None:
            styles[st] = styles.get(st, 0) + 1
    return {
        "nodes": graph.num_nodes,
        "edges": graph.num_edges,
        "transitions": graph.num_transitions,
        "measure_frames": graph.measure_frames or None,
        "beats_per_measure": graph.measure_beats or None,
        "clips": list(graph.clip_names),
        "database_frames": graph.database_frames,
        "frame_rate": 1 / graph.frame_time,
        "window_frames": k,
        "window_seconds": k * graph.frame_time,
        "band_frames": graph.band,
        "transition_method": graph.transition_method,
        "threshold": graph.threshold,
        "threshold_rule": {"rule": rule, "value": value},
        "rms_point_distance_m": rms,
        "candidates": graph.candidates,
        "pairs": graph.pairs,
        "transitions_before_pruning": graph.transitions_before_pruning,
        "analysis_stride": graph.analysis_stride,
        "pruned": {
            "nodes": pruned.nodes,
            "edges": pruned.edges,
            "transitions": pruned.transitions,
            "frames": pruned.frames,
        },
        "playable_share": playable_share(graph),
        "longest_without_choice_s": longest_without_choice(graph),
        "styles": styles,
    }


def graph_report(graph: MotionGraph) -> list[str]:
    """Human-readable lines of `graph_summary`: size, threshold (also as an RMS distance),
    pruning."""
    g = graph_summary(graph)
    k = g["window_frames"]
    rule = g["threshold_rule"]
    how = {
        "quantile": f"{_ordinal(rule['value'] * 100)} percentile",
        "coverage": f"the lowest playing {rule['value']:.0%} of the frames",
    }.get(rule["rule"], "absolute")
    pruned = g["pruned"]
    frames = g["database_frames"]
    playable = g["playable_share"]
    meter = f", {g['beats_per_measure']} beats" if g["beats_per_measure"] else ""
    stride = g["analysis_stride"]
    kind = (
        f"measure-synchronous, {g['measure_frames']} frames per measure{meter}"
        if g["measure_frames"]
        else "free"
    )
    return [
        f"{g['nodes']} nodes, {g['edges']} edges, {g['transitions']} transitions ({kind})",
        f"database: {len(g['clips'])} clips, {frames} frames at {g['frame_rate']:.6g} fps",
        f"window {k} frames ({g['window_seconds']:.3f} s), trivial band {g['band_frames']} "
        f"frames, transitions {g['transition_method']}",
        f"threshold D <= {g['threshold']:.6g} ({how}; RMS point distance "
        f"{g['rms_point_distance_m'] * 100:.2f} cm)",
        f"candidates {g['candidates']} from {g['pairs']} frame pairs, "
        f"{g['transitions_before_pruning']} under the threshold",
        *(
            [
                f"searched at {g['frame_rate'] / stride:.3g} fps (every "
                f"{_ordinal(stride)} frame), minima refined at the full rate"
            ]
            if stride > 1
            else []
        ),
        f"pruned to the largest strongly connected component: {pruned['nodes']} nodes, "
        f"{pruned['edges']} edges, {pruned['transitions']} transitions, {pruned['frames']} "
        f"of {frames} database frames ({100 * pruned['frames'] / max(frames, 1):.1f}%)",
        f"frames playable {playable:.1%}; longest stretch without a choice "
        f"{g['longest_without_choice_s']:.2f} s",
        *_styles_line(graph),
        *(
            [
                f"fewer than {DEFAULT_COVERAGE:.0%} of the frames are playable: "
                "try --threshold coverage"
            ]
            if playable < DEFAULT_COVERAGE
            else []
        ),
    ]


def _styles_line(graph: MotionGraph) -> list[str]:
    """``styles: arms (2 clips), steps (5 clips)``, or nothing when no clip is tagged."""
    counts: dict[str, int] = {}
    for s in graph.clip_styles:
        if s is not None:
            counts[s] = counts.get(s, 0) + 1
    if not counts:
        return []
    untagged = len(graph.clip_styles) - sum(counts.values())
    parts = [f"{s} ({n} clip{'s' * (n != 1)})" for s, n in sorted(counts.items())]
    return [f"styles: {', '.join(parts)}" + (f"; {untagged} untagged" if untagged else "")]


def playable_share(graph: MotionGraph) -> float:
    """The share of the database's frames that some edge of the graph plays."""
    return 1.0 - graph.pruned.frames / max(graph.database_frames, 1)


def longest_without_choice(graph: MotionGraph) -> float:
    """Seconds of the longest run of edges a walk must play without a choice (each starting
    at a node with one way on)."""
    table = graph.edge_table()
    out_degree = np.bincount(table[:, 0], minlength=graph.num_nodes)
    only = {int(n): e for e, n in enumerate(table[:, 0]) if out_degree[n] == 1}
    best = 0
    for start in range(graph.num_edges):
        frames, node, seen = int(table[start, 2]), int(table[start, 1]), {start}
        while node in only and only[node] not in seen:
            e = only[node]
            seen.add(e)
            frames += int(table[e, 2])
            node = int(table[e, 1])
        best = max(best, frames)
    return best * graph.frame_time


__all__ = [
    "DEFAULT_MEASURE_THRESHOLD",
    "DEFAULT_THRESHOLD",
    "DEFAULT_WINDOW_SECONDS",
    "STAGES",
    "AnalysisReport",
    "FrameDistance",
    "GraphFileError",
    "MotionGraph",
    "analysis_report",
    "analysis_stride",
    "build_graph",
    "distance_matrix",
    "dumps_graph",
    "extend_graph",
    "frame_distance",
    "frames_in_window",
    "graph_report",
    "joint_weights",
    "load_graph",
    "loads_graph",
    "longest_without_choice",
    "playable_share",
    "save_graph",
    "takes_for",
]
