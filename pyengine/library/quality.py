"""How good a graph looks when walked: the figures an audience would notice, measured on a
user's own database (`quality_report`, ``duet info GRAPH --quality``).

Everything is measured on what the engine shows: a long seeded random walk on the stage, its
poses taken tick by tick from the simulation (feet held as the chosen foot lock says), against
the database's own clips.

- **Foot sliding** during contacts (the core's contact rule, `pyengine._core.FOOT_RULE`): the
  ankle's horizontal travel per frame, in cm, over steps where the foot is planted in both
  frames; in the source clips and in the walk's blend frames (a blend frame's foot is planted
  when both of its source frames have it planted), with the share of those steps faster than
  the contact speed (``speed_on``).
- **Rotation jumps** inside blends: a joint whose local rotation turns, in one frame, more than
  `JUMP_DEGREES` beyond what either source motion turns it in the same frame.
- **Peak joint speeds**: the fastest joint step of the source clips outside their glitches, and
  the walk's fastest steps in blends, at edge boundaries and anywhere; the walk's steps faster
  than the source's peak.
- **Glitches** the core found, **frames playable** (database frames some kept edge plays) and
  the **longest stretch without a choice**.
- **Stage keeping and variety**: the time the root spends off the stage and how far it gets,
  and the time spent replaying a cycle of edges back to back.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from pyengine._core import DEFAULT_STAGE, FOOT_LOCK_MODES, FOOT_RULE, Sim
from pyengine.library.graph import as_graph, longest_without_choice, playable_share

if TYPE_CHECKING:
    import numpy.typing as npt

    from pyengine import _core

JUMP_DEGREES = 30.0
"""A blend frame turning a joint this much beyond both source motions is a rotation jump."""
SPEED_TOLERANCE = 1e-3
"""Relative: a walk step this close to the source's peak speed is the same frame replayed
(the engine's f32 pose differs from the clip's f64 channels in the last digits)."""
LONGEST_CYCLE = 12
"""Cycles of up to this many edges count as back-to-back repeats."""

# The targets, checked by `QualityReport.failures`.
SLIDE_RATIO_TARGET = 1.2
FAST_SHARE_TARGET = 0.05
OFF_STAGE_TARGET = 0.3
REPEAT_TARGET = 0.10
PLAYABLE_TARGET = 0.90


@dataclass(frozen=True)
class QualityReport:
    """The figures of `quality_report` (lengths in cm where named so, speeds in m/s)."""

    foot_lock: str
    seconds: float
    seed: int
    source_slide_cm: tuple[float, float]
    """Median and 95th percentile of a planted ankle's travel per frame in the source."""
    blend_slide_cm: tuple[float, float]
    """The same over the walk's blend frames where both source frames have the foot planted."""
    source_fast_share: float
    """Share of source contact steps faster than the contact speed."""
    blend_fast_share: float
    """Share of blend contact steps faster than the contact speed."""
    blend_contact_steps: int
    rotation_jumps: int
    """Joint steps inside blends turning more than `JUMP_DEGREES` beyond both sources."""
    blend_steps: int
    source_accel: float
    """95th percentile over source frames of the mean joint acceleration, m/s²."""
    blend_accel: float
    """The same over the walk's blend frames (how abruptly transitions move the body)."""
    source_peak_speed: float
    """The fastest joint step of the source clips outside their glitches, m/s."""
    blend_peak_speed: float
    boundary_peak_speed: float
    walk_peak_speed: float
    walk_fast_steps: int
    """Walk steps where some joint is faster than the source's non-glitch peak."""
    glitches: int
    glitch_frames: int
    playable_share: float
    """Database frames some kept edge plays."""
    longest_without_choice: float
    """Seconds, the longest run of edges whose start nodes offer one way on."""
    off_stage_share: float
    """Share of the walk's ticks with the root past the stage's edge."""
    off_stage_max: float
    """Meters, the furthest past the edge."""
    repeat_share: float
    """Share of the walk's time spent replaying a cycle of edges right after playing it."""

    def failures(self) -> list[str]:
        """The issue's targets this report misses, one line each (empty when all hold)."""
        out = []
        src95, blend95 = self.source_slide_cm[1], self.blend_slide_cm[1]
        if self.blend_contact_steps and blend95 > SLIDE_RATIO_TARGET * src95:
            out.append(
                f"blend foot sliding p95 {blend95:.2f} cm > {SLIDE_RATIO_TARGET}x the source's "
                f"{src95:.2f} cm"
            )
        if self.blend_fast_share > FAST_SHARE_TARGET:
            out.append(
                f"{self.blend_fast_share:.1%} of blend contact steps above the contact speed "
                f"(target {FAST_SHARE_TARGET:.0%})"
            )
        if self.rotation_jumps:
            out.append(f"{self.rotation_jumps} rotation jumps inside blends (target 0)")
        if self.walk_fast_steps:
            out.append(
                f"{self.walk_fast_steps} walk steps faster than the source's non-glitch peak "
                f"{self.source_peak_speed:.1f} m/s (target 0)"
            )
        if self.off_stage_max > OFF_STAGE_TARGET:
            out.append(
                f"root {self.off_stage_max:.2f} m past the stage edge (target {OFF_STAGE_TARGET} m)"
            )
        if self.repeat_share >= REPEAT_TARGET:
            out.append(
                f"{self.repeat_share:.1%} of the time in back-to-back repeats "
                f"(target {REPEAT_TARGET:.0%})"
            )
        if self.playable_share < PLAYABLE_TARGET:
            out.append(
                f"{self.playable_share:.1%} of the frames playable (target {PLAYABLE_TARGET:.0%})"
            )
        return out

    def lines(self) -> list[str]:
        """The report as lines of text, each figure with its target where there is one."""
        s, b = self.source_slide_cm, self.blend_slide_cm
        speed = FOOT_RULE["speed_on"]
        minutes = self.seconds / 60
        return [
            f"walk: {minutes:.3g} min, seed {self.seed}, random mode on the default stage, "
            f"foot lock {self.foot_lock}",
            f"foot sliding, cm per contact frame (median, p95): source {s[0]:.2f}, {s[1]:.2f}; "
            f"blends {b[0]:.2f}, {b[1]:.2f} (target p95 <= {SLIDE_RATIO_TARGET}x source)",
            f"contact steps above {speed:g} m/s: source {self.source_fast_share:.1%}, blends "
            f"{self.blend_fast_share:.1%} of {self.blend_contact_steps} "
            f"(target <= {FAST_SHARE_TARGET:.0%})",
            f"rotation jumps inside blends (> {JUMP_DEGREES:g} deg beyond both sources): "
            f"{self.rotation_jumps} in {self.blend_steps} blend steps (target 0)",
            f"mean joint acceleration p95, m/s^2: source {self.source_accel:.2f}, blends "
            f"{self.blend_accel:.2f}",
            f"peak joint speed, m/s: source {self.source_peak_speed:.2f} (outside glitches); "
            f"blends {self.blend_peak_speed:.2f}, boundaries {self.boundary_peak_speed:.2f}, "
            f"walk {self.walk_peak_speed:.2f}; {self.walk_fast_steps} walk steps above the "
            "source (target 0)",
            f"glitches: {self.glitches} ({self.glitch_frames} frames)",
            f"frames playable: {self.playable_share:.1%} (target >= {PLAYABLE_TARGET:.0%}); "
            f"longest stretch without a choice {self.longest_without_choice:.2f} s",
            f"off stage: {self.off_stage_share:.1%} of the time, at most "
            f"{self.off_stage_max:.2f} m past the edge (target <= {OFF_STAGE_TARGET} m)",
            f"back-to-back repeats: {self.repeat_share:.1%} of the time "
            f"(target < {REPEAT_TARGET:.0%})",
        ]

    def as_dict(self) -> dict[str, object]:
        """The figures by field name (for JSON)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _percentiles(x: npt.NDArray[np.float64]) -> tuple[float, float]:
    if x.size == 0:
        return (0.0, 0.0)
    return (float(np.percentile(x, 50)), float(np.percentile(x, 95)))


def _local_rotations(
    parents: npt.NDArray[np.int32], world: npt.NDArray[np.float32]
) -> npt.NDArray[np.float64]:
    """Local rotations ``conj(R_parent) R_j`` (xyzw) of world rotations (F, J, 4)."""
    w = world.astype(np.float64)
    out = w.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            out[:, j] = _mul(_conj(w[:, p]), w[:, j])
    return out


def _conj(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    out: npt.NDArray[np.float64] = q * np.array([-1.0, -1.0, -1.0, 1.0])
    return out


def _mul(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    out: npt.NDArray[np.float64] = np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
    return out


def _turn(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Degrees turned from rotation ``a`` to ``b`` (elementwise over leading axes)."""
    d = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    out: npt.NDArray[np.float64] = np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))
    return out


def _mean_accel(pos: npt.NDArray[np.float32], dt: float) -> npt.NDArray[np.float64]:
    """Per interior frame, the mean over joints of the acceleration magnitude, m/s²."""
    p = pos.astype(np.float64)
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / (dt * dt)
    out: npt.NDArray[np.float64] = np.linalg.norm(a, axis=2).mean(axis=1)
    return out


def _repeat_share(started: list[int], seconds: npt.NDArray[np.float64]) -> float:
    again = np.zeros(len(started), dtype=bool)
    for length in range(1, LONGEST_CYCLE + 1):
        for i in range(len(started) - 2 * length + 1):
            if started[i : i + length] == started[i + length : i + 2 * length]:
                again[i + length : i + 2 * length] = True
    t = seconds[started]
    return float(t[again].sum() / t.sum()) if t.sum() > 0 else 0.0


def quality_report(
    graph: _core.MotionGraph,
    *,
    seconds: float = 600.0,
    seed: int = 0,
    foot_lock: str = FOOT_LOCK_MODES[0],
    stage: tuple[float, float] = DEFAULT_STAGE,
) -> QualityReport:
    """Walk ``graph`` for ``seconds`` in random mode (seeded) on ``stage`` and measure it
    against its own clips (see the module's docstring for each figure)."""
    graph = as_graph(graph)
    dt = graph.frame_time
    ankles = [graph.joint_names.index(leg[2]) for leg in graph.legs]
    speed_on = FOOT_RULE["speed_on"]
    clips = [graph.clip_motion(i) for i in range(len(graph.clip_names))]
    parents = clips[0].parents

    # The source: contact sliding, rotation steps and joint speeds outside glitches.
    src_slide, src_peak, glitches, glitch_frames = [], 0.0, 0, 0
    src_accel = []
    src_rot = []
    for i, m in enumerate(clips):
        pos = m.global_positions()
        contacts = graph.contacts(i)
        for leg, a in enumerate(ankles):
            both = contacts[:-1, leg] & contacts[1:, leg]
            step = np.linalg.norm(np.diff(pos[:, a][:, [0, 2]], axis=0), axis=1)
            src_slide.append(step[both])
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1) / dt
        clean = np.ones(len(speed), dtype=bool)
        for start, stop, _, _ in m.glitches()[1]:
            glitches += 1
            glitch_frames += stop - start
            clean[max(start - 1, 0) : stop] = False
        if clean.any():
            src_peak = max(src_peak, float(speed[clean].max()))
        src_rot.append(m.local_rotations().astype(np.float64))
        acc = _mean_accel(pos, dt)
        keep = np.ones(len(acc), dtype=bool)
        for start, stop, _, _ in m.glitches()[1]:
            keep[max(start - 2, 0) : stop] = False
        src_accel.append(acc[keep])
    source_steps = np.concatenate(src_slide) if src_slide else np.zeros(0)

    # The walk, tick by tick as the engine shows it.
    sim = Sim(graph, seed, stage, (0.0, 0.0, 0.0))
    sim.set_mode("random", [])
    sim.foot_lock = foot_lock
    n = max(round(seconds / dt), 2)
    jn = len(parents)
    pos = np.empty((n, jn, 3), dtype=np.float32)
    rot = np.empty((n, jn, 4), dtype=np.float32)
    where = np.empty((n, 2), dtype=np.int64)
    half_w, half_d = stage[0] / 2, stage[1] / 2
    past = np.empty(n)
    started: list[int] = []
    for t in range(n):
        if t:
            sim.step(1)
        p, r, root, _ = sim.pose()
        pos[t], rot[t] = p, r
        edge, frame = sim.position
        where[t] = (edge, frame)
        if frame == 0:
            started.append(int(edge))
        past[t] = float(np.hypot(max(abs(root[0]) - half_w, 0.0), max(abs(root[2]) - half_d, 0.0)))

    table = graph.edge_table()
    k = graph.window_frames
    edge_info = {int(e): graph.edge_contacts(int(e)) for e in np.unique(where[:, 0])}
    blend = np.array([edge_info[int(e)][0][f] for e, f in where])
    contact = np.array([edge_info[int(e)][1][f] for e, f in where]).reshape(n, len(ankles))
    same_edge = where[1:, 0] == where[:-1, 0]
    boundary = ~same_edge
    in_blend = blend[:-1] & (blend[1:] | boundary)

    blend_slide, fast = [], 0
    for leg, a in enumerate(ankles):
        both = blend[:-1] & contact[:-1, leg] & contact[1:, leg]
        step = np.linalg.norm(np.diff(pos[:, a][:, [0, 2]], axis=0), axis=1)
        blend_slide.append(step[both])
    blend_steps_all = np.concatenate(blend_slide) if blend_slide else np.zeros(0)
    fast = int(np.sum(blend_steps_all / dt > speed_on))

    joint_speed = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1) / dt
    walk_accel = _mean_accel(pos, dt)
    # Acceleration at frame t + 1 uses frames t..t + 2: count it where the middle is a blend.
    accel_in_blend = walk_accel[blend[1:-1]]
    source_accel = np.concatenate(src_accel) if src_accel else np.zeros(0)

    # Rotation jumps: blend step p -> p + 1 of one edge against both source steps.
    local = _local_rotations(parents, rot)
    jumps = 0
    blend_steps = 0
    trans = {}
    for step in np.nonzero(blend[:-1] & blend[1:] & same_edge)[0]:
        e, bf = int(where[step, 0]), int(where[step, 1])
        ti = int(table[e, 3])
        if ti not in trans:
            trans[ti] = graph.transition(ti)
        tr = trans[ti]
        fa, fb = tr.from_frame + bf, tr.to_frame + 1 - k + bf
        ra, rb = src_rot[tr.from_clip], src_rot[tr.to_clip]
        walk_turn = _turn(local[step], local[step + 1])
        a_turn = _turn(ra[fa], ra[fa + 1])
        b_turn = _turn(rb[fb], rb[fb + 1])
        jumps += int(np.sum(walk_turn > np.maximum(a_turn, b_turn) + JUMP_DEGREES))
        blend_steps += 1

    seconds_of = (table[:, 2] * dt).astype(np.float64)
    return QualityReport(
        foot_lock=foot_lock,
        seconds=n * dt,
        seed=seed,
        source_slide_cm=_percentiles(source_steps * 100),
        blend_slide_cm=_percentiles(blend_steps_all * 100),
        source_fast_share=float(np.mean(source_steps / dt > speed_on) if source_steps.size else 0),
        blend_fast_share=fast / blend_steps_all.size if blend_steps_all.size else 0.0,
        blend_contact_steps=int(blend_steps_all.size),
        rotation_jumps=jumps,
        blend_steps=blend_steps,
        source_accel=float(np.percentile(source_accel, 95)) if source_accel.size else 0.0,
        blend_accel=float(np.percentile(accel_in_blend, 95)) if accel_in_blend.size else 0.0,
        source_peak_speed=src_peak,
        blend_peak_speed=float(joint_speed[in_blend].max()) if in_blend.any() else 0.0,
        boundary_peak_speed=float(joint_speed[boundary].max()) if boundary.any() else 0.0,
        walk_peak_speed=float(joint_speed.max()),
        walk_fast_steps=int(np.sum(joint_speed > src_peak * (1 + SPEED_TOLERANCE))),
        glitches=glitches,
        glitch_frames=glitch_frames,
        playable_share=playable_share(graph),
        longest_without_choice=longest_without_choice(graph),
        off_stage_share=float(np.mean(past > 0)),
        off_stage_max=float(past.max()),
        repeat_share=_repeat_share(started, seconds_of),
    )


__all__ = ["JUMP_DEGREES", "QualityReport", "quality_report"]
