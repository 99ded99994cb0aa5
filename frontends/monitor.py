"""The rich terminal monitor (`duet monitor`): a live dashboard of the walk.

`render` turns one snapshot and its telemetry into a renderable sized for the console: the
whole dashboard in 80 x 24 (tick rate, mode and parameters, clip, edge and frame, the last
decision with its candidates and scores, both dancers and their distance, target, measure and
beat, NatNet statistics and a top-down map of the stage), and less of it in a smaller one (the
map goes first, then the candidates). `run` refreshes it several times a second from any source
of snapshots: an engine in this process or one over the network.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.table import Table
from rich.text import Text

from frontends import drawable_stage, grid_lines, until

LOCKED_WITHIN = 0.02
"""Seconds of phase error within which the monitor calls the dancer locked to the music."""

SLIDING = 0.05
"""Meters a second of slide (`TickSnapshot.slide`) from which the monitor shows it: below, a
slide starting or ending."""

if TYPE_CHECKING:
    from collections.abc import Callable

    from pyengine.records import Telemetry, TickSnapshot

    Source = Callable[[], tuple[TickSnapshot, Telemetry] | None]


def _xz(p: tuple[float, ...] | None) -> str:
    return "-" if p is None else f"({p[0]:+.2f}, {p[-1] if len(p) == 2 else p[2]:+.2f})"


_MARKS = "123456789abcdefghijklmnopqrstuvwxyz"
"""An ensemble's dancers on the map, in order."""


def stage_map(snap: TickSnapshot, stage: tuple[float, float], cols: int, rows: int) -> list[str]:
    """A top-down character map: ``D`` the dancer (an ensemble's ``1``, ``2``, ... in
    order), ``P`` the performer, ``X`` the target, ``+`` the one-meter grid, the border the
    stage's edge. +X to the right, +Z down."""
    w, d = stage if drawable_stage(stage) else (1.0, 1.0)
    grid = [[" "] * cols for _ in range(rows)]

    def cell(x: float, z: float) -> tuple[int, int] | None:
        u, v = (x / w + 0.5) * (cols - 1), (z / d + 0.5) * (rows - 1)
        if not (math.isfinite(u) and math.isfinite(v)):
            return None
        c, r = round(u), round(v)
        return (r, c) if 0 <= c < cols and 0 <= r < rows else None

    for gx in grid_lines(w):
        for gz in grid_lines(d):
            at = cell(gx, gz)
            if at is not None:
                grid[at[0]][at[1]] = "+"
    for r in range(rows):
        grid[r][0] = grid[r][cols - 1] = "|"
    for c in range(cols):
        grid[0][c] = grid[rows - 1][c] = "-"
    dancers = snap.dancers
    marks: list[tuple[tuple[float, float] | None, str]] = [
        (snap.target, "X"),
        (None if snap.performer is None else snap.performer.position, "P"),
    ]
    for i, dn in enumerate(dancers):
        mark = "D" if len(dancers) == 1 else _MARKS[i % len(_MARKS)]
        marks.append(((dn.root[0], dn.root[2]), mark))
    for pos, ch in marks:
        if pos is not None:
            at = cell(pos[0], pos[1])
            if at is not None:
                grid[at[0]][at[1]] = ch
    return ["".join(row) for row in grid]


def _params(snap: TickSnapshot) -> str:
    parts = []
    for k, v in snap.mode_params.items():
        parts.append(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}")
    return " ".join(parts)


def render(
    snap: TickSnapshot,
    tel: Telemetry,
    width: int = 80,
    height: int = 24,
    connection: str | None = None,
) -> RenderableType:
    """The dashboard for one snapshot, fitted to ``width`` x ``height`` characters; the stage
    and the meter are the engine's, from the telemetry."""
    state = "PAUSED" if tel.paused else "live"
    pb = tel.playback
    if pb is not None:
        what = "what if" if pb.what_if else "replay"
        state = f"{what} {pb.tick}/{pb.ticks}" + (" paused" if pb.paused else f" x{pb.speed:g}")
    head = Text.assemble(
        ("Duet ", "bold magenta"),
        (f"{state}  ", "bold red" if tel.paused else "bold green"),
        f"tick {snap.tick}  t {snap.time:7.2f} s  ",
        (f"{tel.actual_rate:5.1f}/{tel.target_rate:g} Hz", "cyan"),
        # First where nobody can miss it: the map only loses the dancer.
        (f"  OFF STAGE {snap.off_stage[0]:.2f} m", "bold red") if snap.off_stage[0] > 0 else "",
        f"  {connection}" if connection else "",
    )
    head.truncate(width, overflow="ellipsis")
    mode = Text.assemble(("mode ", "bold"), (snap.mode, "bold yellow"), f"  {_params(snap)}")
    mode.truncate(width, overflow="ellipsis")
    walk = Table.grid(padding=(0, 1))
    walk.add_column(style="bold", no_wrap=True, min_width=len("phase lock"))
    walk.add_column(no_wrap=True, overflow="ellipsis")
    walk.add_row("clip", f"{snap.clip}  edge {snap.edge}  frame {snap.frame}")
    if snap.measure is not None:
        if snap.beat is not None and tel.beats_per_measure:
            beat = f"beat {snap.beat + 1} of {tel.beats_per_measure}"
        else:
            beat = f"{100 * (snap.measure_phase or 0.0):.0f}% through"
        walk.add_row("measure", f"{snap.measure + 1}  {beat}")
    if snap.clock is not None:
        c = snap.clock
        walk.add_row(
            "clock",
            f"{c.source} {c.bpm:.1f} BPM {c.beats_per_measure}/4  beat "
            f"{int(c.beat) + 1}  confidence {c.confidence:.2f}",
        )
        if snap.phase_error is not None:
            if not snap.phase_locked:
                state, style = "recorded tempo", "dim"
            elif abs(snap.phase_error) <= LOCKED_WITHIN:
                state, style = "locked", "green"
            else:
                state, style = "locking", "yellow"
            walk.add_row(
                "phase lock",
                Text.assemble(
                    (state, style),
                    f"  rate {100 * snap.warp:.1f}%  dancer {1000 * snap.phase_error:+.0f} ms",
                ),
            )
        if c.loudness is not None:
            walk.add_row("music", f"{c.loudness:.0f} dBFS  {c.onset_rate or 0.0:.1f} onsets/s")
    slide = math.hypot(*snap.slide)
    _, worst, seconds = snap.off_stage
    walk.add_row(
        "dancer",
        Text.assemble(
            f"{_xz(snap.root)}  heading {math.degrees(snap.heading):+5.0f}°",
            (f"  sliding {slide:.2f} m/s", "yellow") if slide >= SLIDING else "",
        ),
    )
    if seconds > 0:
        walk.add_row("off stage", Text(f"{seconds:.1f} s, at most {worst:.2f} m past", "red"))
    if snap.performer is not None:
        p = snap.performer
        dist = math.dist((snap.root[0], snap.root[2]), p.position)
        stale = Text(" STALE", style="bold red") if p.stale else Text("")
        walk.add_row("performer", Text.assemble(f"{_xz(p.position)}  distance {dist:.2f} m", stale))
        if p.qualities is not None:
            q = p.qualities
            walk.add_row(
                "moving",
                f"energy {q.energy:.2f}/s  expansion {q.expansion:.2f}  level {q.level:.2f}  "
                f"symmetry {q.symmetry:.2f}  tempo {q.tempo:.1f}/s",
            )
        if snap.facing is not None:
            them = "" if p.facing is None else f"  performer {math.degrees(p.facing):3.0f}° off"
            walk.add_row("facing", f"dancer {math.degrees(snap.facing):3.0f}° off{them}")
        if snap.answer is not None:
            a = snap.answer
            state = "answering with" if a.joined is not None else "on the way to"
            walk.add_row("echo", f"{state} {a.clip} {a.start}-{a.end}  (distance {a.distance:.2f})")
        if snap.gesture is not None:
            g = snap.gesture
            did = f": {g.action}" if g.action else ""
            ago = snap.time - g.time
            failed = Text(f"  FAILED {g.error}", style="bold red") if g.error else Text("")
            walk.add_row(
                "gesture",
                Text.assemble(
                    f"#{g.number} {g.name} ({g.confidence:.2f}) {ago:.1f} s ago{did}",
                    failed,
                ),
            )
        if snap.style is not None:
            walk.add_row("style", f"{snap.style.style}  (confidence {snap.style.confidence:.2f})")
    else:
        walk.add_row("performer", "none")
    if snap.target is not None:
        tgt = math.dist((snap.root[0], snap.root[2]), snap.target)
        arrived = "  arrived" if snap.arrived else ""
        walk.add_row("target", f"{_xz(snap.target)}  {tgt:.2f} m away{arrived}")
    d = snap.decision
    decision: list[RenderableType] = []
    if d is not None:
        reason = Text.assemble(("decision ", "bold"), f"@{d.tick}: {d.reason}")
        reason.truncate(width, overflow="ellipsis")
        decision.append(reason)
        if height >= 20:
            cands = Table(box=None, padding=(0, 1), show_edge=False, header_style="dim")
            cands.add_column("", width=1)
            cands.add_column("edge", justify="right")
            cands.add_column("score", justify="right")
            order = sorted(range(len(d.candidates)), key=lambda i: -d.scores[i])[:5]
            if d.chosen not in order:
                order = [d.chosen, *order[:4]]
            for i in order:
                mark = ">" if i == d.chosen else ""
                style = "bold green" if i == d.chosen else ""
                cands.add_row(mark, str(d.candidates[i]), f"{d.scores[i]:.3f}", style=style)
            if len(d.candidates) > len(order):
                cands.add_row("", f"+{len(d.candidates) - len(order)}", "", style="dim")
            decision.append(cands)
    net = Text.assemble(("natnet ", "bold"), tel.source)
    net.truncate(width, overflow="ellipsis")
    n = tel.natnet
    net_stats = None
    if n is not None:
        lat = "-" if n.latency_ms is None else f"{n.latency_ms:.1f} ms"
        age = "-" if n.age is None else f"{n.age:.2f} s"
        link = Text("live", style="green") if n.connected else Text("SILENT", style="bold red")
        net_stats = Text.assemble(
            "       ",
            link,
            f"  {n.fps:.0f} fps  drops {n.drops}  errors {n.decode_errors}  "
            f"rejected {n.rejected}  NaN {n.non_finite}  latency {lat}  last frame {age}",
        )
        net_stats.truncate(width, overflow="ellipsis")
    left: list[RenderableType] = [walk, *decision]
    body: RenderableType
    if width >= 70 and height >= 16:
        cols = max(20, min(34, width - 46))
        rows = max(7, min(13, height - 11))
        grid = Text("\n".join(stage_map(snap, tel.stage, cols, rows)), style="dim", no_wrap=True)
        for ch, style in (("D", "bold magenta"), ("P", "bold cyan"), ("X", "bold yellow")):
            grid.highlight_regex(ch, style)
        grid.highlight_regex(r"[1-9a-z]", "bold magenta")
        table = Table.grid(padding=(0, 2))
        table.add_column(width=width - cols - 2, no_wrap=True)
        table.add_column(width=cols, no_wrap=True)
        table.add_row(Group(*left), grid)
        body = table
    else:
        body = Group(*left)
    parts: list[RenderableType] = [head, mode, body]
    if len(snap.dancers) > 1:
        parts.append(ensemble_table(snap, max(2, height - 22)))
    parts.append(net)
    if net_stats is not None:
        parts.append(net_stats)
    for o in tel.outputs:
        bad = Text(f"  dropped {o.dropped}", style="bold red" if o.dropped else "")
        line = Text.assemble(
            ("out ", "bold"), f"{o.kind} {o.target}  {o.rate:.0f}/s  {o.bundles} ticks", bad
        )
        if o.failures:
            line.append(f"  FAILED {o.failures}x", style="bold red")
        if o.last_error:
            line.append(f"  ({o.last_error})", style="red")
        line.truncate(width, overflow="ellipsis")
        parts.append(line)
    if snap.note:
        parts.append(Text(f"note: {snap.note}", style="bold red", overflow="ellipsis"))
    return Group(*parts)


def ensemble_table(snap: TickSnapshot, rows: int) -> Table:
    """Every dancer of an ensemble on one line (as many as ``rows`` allow): its mark on the
    map, name, mode, place, distances to the performer and to the nearest other dancer, and
    its clip."""
    crew = Table(box=None, padding=(0, 1), show_edge=False, header_style="dim")
    for name, justify in (
        ("", "left"),
        ("dancer", "left"),
        ("mode", "left"),
        ("at", "left"),
        ("performer", "right"),
        ("nearest", "right"),
        ("clip", "left"),
    ):
        crew.add_column(name, justify=justify, no_wrap=True)  # type: ignore[arg-type]
    dancers = snap.dancers
    floor = [(d.root[0], d.root[2]) for d in dancers]
    perf = snap.performer
    for i, dn in enumerate(dancers[:rows]):
        others = [math.dist(floor[i], q) for k, q in enumerate(floor) if k != i]
        near = min(others)
        to_perf = "-" if perf is None else f"{math.dist(floor[i], perf.position):.2f} m"
        crew.add_row(
            _MARKS[i % len(_MARKS)],
            dn.dancer,
            dn.mode,
            _xz(dn.root),
            to_perf,
            Text(f"{near:.2f} m", style="bold red" if near < 0.8 else ""),
            dn.clip,
        )
    if len(dancers) > rows:
        crew.add_row("", f"+{len(dancers) - rows} more", "", "", "", "", "", style="dim")
    return crew


def run(
    source: Source,
    *,
    seconds: float | None = None,
    refresh: float = 8.0,
    console: Console | None = None,
    connection: str | Callable[[], str] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> int:
    """Refresh the dashboard from ``source`` until ``seconds`` pass, ``should_stop()`` or
    Ctrl-C. Returns the number of frames drawn."""
    console = console or Console()
    drawn = 0
    going = until(seconds, should_stop)
    waiting = Text("waiting for the engine's first tick...", style="dim")
    with Live(waiting, console=console, refresh_per_second=refresh, transient=False) as live:
        while going():
            latest = source()
            if latest is not None:
                snap, tel = latest
                label = connection() if callable(connection) else connection
                live.update(render(snap, tel, console.width, console.height, label))
                drawn += 1
            time.sleep(1.0 / refresh)
    return drawn
