"""Gestures made on a real take's skeleton, for the gesture tests and benchmark.

A gesture is made from one frame of a take: the body holds that pose while the upper arms
turn about the shoulders (the rest of each arm follows), so it is the take's own skeleton and
pose, with a key movement of a known start and end. Made here with numpy from the take's local
rotations, independent of the core's spotter. Three gestures:

- ``arms_up``: both arms raised sideways over the head and lowered (1.2 s);
- ``right_up``: the right arm alone raised forward to overhead and lowered (1.0 s);
- ``clap``: both arms brought forward, the hands meeting twice in front of the chest (1.2 s).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pyengine import _core
from tests.reference import qmul, rest_of

if TYPE_CHECKING:
    from collections.abc import Iterable
    from pathlib import Path

    from pyengine.library.database import Clip

GESTURES = {"arms_up": 1.2, "right_up": 1.0, "clap": 1.2}
"""Each gesture's duration at its own speed, seconds."""


def qinv(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    return np.concatenate([a * math.sin(angle / 2), [math.cos(angle / 2)]])


def _joint(names: list[str], *keys: str) -> int:
    for i, n in enumerate(names):
        low = n.lower()
        if all(k in low for k in keys) and not any(f in low for f in ("thumb", "index")):
            return i
    raise LookupError(keys)


@dataclass
class Arms:
    """The joints a gesture moves: each side's upper arm (the hand's grandparent) and hand."""

    upper: dict[str, int]
    hand: dict[str, int]

    @classmethod
    def of(cls, names: list[str], parents: list[int]) -> Arms:
        hand = {}
        for side, marks in (("left", ("lefthand", "lhand")), ("right", ("righthand", "rhand"))):
            hand[side] = next(i for i, n in enumerate(names) if n.lower() in marks)
        upper = {s: parents[parents[h]] for s, h in hand.items()}
        return cls(upper, hand)


def _smooth(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3 - 2 * u)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest turn taking direction ``a`` to ``b`` (unit vectors), xyzw."""
    c = np.cross(a, b)
    q = np.concatenate([c, [1.0 + float(np.dot(a, b))]])
    n = np.linalg.norm(q)
    return q / n if n > 1e-9 else np.array([0.0, 0.0, 0.0, 1.0])


def _toward(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """The direction ``w`` of the way from ``a`` to ``b`` (spherical)."""
    omega = math.acos(min(max(float(np.dot(a, b)), -1.0), 1.0))
    if omega < 1e-6:
        return a
    return _unit((math.sin((1 - w) * omega) * a + math.sin(w * omega) * b) / math.sin(omega))


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return qmul(qmul(q, np.concatenate([v, [0.0]])), qinv(q))[:3]


def gesture_frames(
    m: _core.Motion, frame: int, name: str, seconds: float, amplitude: float = 1.0
) -> np.ndarray:
    """Global positions (F, J, 3) of `gesture_locals`."""
    rots, trans = gesture_locals(m, frame, name, seconds, amplitude)
    out, _ = _core.forward_kinematics([int(p) for p in m.parents], rots, trans)
    return out


def gesture_locals(
    m: _core.Motion, frame: int, name: str, seconds: float, amplitude: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (F, J, 4) and translations (F, J, 3) of gesture ``name`` made from
    ``m``'s pose at ``frame``, lasting ``seconds`` (at ``m``'s frame rate), reaching
    ``amplitude`` of the way to its key pose. Each moved upper arm and forearm turns (the
    shortest way) towards the gesture's direction for it (a raised arm straightens, whatever
    its bend in the dance)."""
    names, parents = m.joint_names, [int(p) for p in m.parents]
    arms = Arms.of(names, parents)
    local = m.local_rotations()[frame].astype(np.float64)
    trans = m.local_translations()[frame].astype(np.float32)
    pos, glob = _core.forward_kinematics(parents, local[None].astype(np.float32), trans[None])
    p0, g0 = pos[0].astype(np.float64), glob[0].astype(np.float64)
    up = np.array([0.0, 1.0, 0.0])
    lr = p0[arms.upper["right"]] - p0[arms.upper["left"]]
    front = _unit(np.cross(up, [lr[0], 0.0, lr[2]]))
    # Each side's horizontal outward direction (away from the body's centre).
    outward = {}
    for s in ("left", "right"):
        v = p0[arms.upper[s]] - p0[0]
        outward[s] = _unit(v - np.dot(v, up) * up - np.dot(v, front) * front)
    n = max(2, round(seconds / m.frame_time))
    frames = []
    for k in range(n):
        u = k / (n - 1)
        # (side, upper arm direction, forearm direction or None, weight)
        goals: list[tuple[str, np.ndarray, np.ndarray | None, float]] = []
        if name == "arms_up":
            w = amplitude * math.sin(math.pi * u)
            for s in ("left", "right"):
                d = _unit(up + 0.35 * outward[s])
                goals.append((s, d, d, w))
        elif name == "right_up":
            w = amplitude * math.sin(math.pi * u)
            d = _unit(up + 0.3 * front)
            goals = [("right", d, d, w)]
        elif name == "clap":
            w = amplitude * _smooth(u / 0.25) * _smooth((1.0 - u) / 0.25)
            # The hands swing in to meet and out again, twice, while the arms are forward.
            phase = min(max((u - 0.2) / 0.6, 0.0), 1.0)
            close = 0.5 - 0.5 * math.cos(4 * math.pi * phase)
            for s in ("left", "right"):
                fore = _unit(front + (0.2 + 1.3 * close) * -outward[s])
                goals.append((s, _unit(front + 0.6 * outward[s] - 0.5 * up), fore, w))
        else:
            raise KeyError(name)
        rot = local.copy()
        for s, upper_dir, fore_dir, w in goals:
            j, h = arms.upper[s], arms.hand[s]
            e = parents[h]  # the elbow
            d_u = _unit(p0[e] - p0[j])
            q_u = _arc(d_u, _toward(d_u, upper_dir, w))
            g_u = qmul(q_u, g0[j])
            rot[j] = qmul(qinv(g0[parents[j]]), g_u)
            if fore_dir is not None:
                d_f = _unit(_rotate(q_u, p0[h] - p0[e]))
                r = _arc(d_f, _toward(d_f, fore_dir, w))
                rot[e] = qmul(qinv(g_u), qmul(r, qmul(q_u, g0[e])))
        frames.append(rot)
    return np.array(frames, dtype=np.float32), np.repeat(trans[None], n, axis=0)


def splice(
    m: _core.Motion, rng: np.random.Generator, every: float, margin: float = 3.0
) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    """``m``'s global positions with gestures spliced in about every ``every`` seconds: at
    each splice the take stops, a random gesture is made from the pose there (its speed
    0.8x to 1.25x, its size 0.85 to 1), and the take goes on where it stopped. Returns the
    positions and each gesture's ``(name, start, end)`` seconds."""
    pos = m.global_positions()
    ft = m.frame_time
    out, truth = [], []
    at = 0
    t = 0.0
    while True:
        gap = round(rng.uniform(0.7, 1.3) * every / ft)
        nxt = at + gap
        if nxt >= len(pos) - round(margin / ft):
            out.append(pos[at:])
            break
        out.append(pos[at:nxt])
        t += (nxt - at) * ft
        name = str(rng.choice(list(GESTURES)))
        seconds = GESTURES[name] * rng.uniform(0.8, 1.25)
        g = gesture_frames(m, nxt, name, seconds, rng.uniform(0.85, 1.0))
        out.append(g)
        truth.append((name, t, t + (len(g) - 1) * ft))
        t += len(g) * ft
        at = nxt
    return np.concatenate(out), truth


def templates(m: _core.Motion, frame: int) -> list[_core.GestureTemplate]:
    """One template of each gesture, made from ``m``'s pose at ``frame`` at its own speed."""
    return [
        _core.GestureTemplate(
            name, m.joint_names, rest_of(m), gesture_frames(m, frame, name, s), m.frame_time
        )
        for name, s in GESTURES.items()
    ]


def score(
    found: list[dict[str, object]], truth: list[tuple[str, float, float]], within: float = 0.5
) -> tuple[float, int, list[float]]:
    """The share of gestures recognised (the right name firing within ``within`` seconds
    after its end, or during it), the false triggers (any other firing) and the delays."""
    hit = [False] * len(truth)
    false = 0
    delays = []
    for d in found:
        t = float(d["time"])  # type: ignore[arg-type]
        k = next(
            (
                i
                for i, (n, s, e) in enumerate(truth)
                if not hit[i] and n == d["name"] and s <= t <= e + within
            ),
            None,
        )
        if k is None:
            false += 1
        else:
            hit[k] = True
            delays.append(t - truth[k][2])
    return (sum(hit) / max(len(truth), 1), false, delays)


def write_take_with_gestures(
    m: _core.Motion, path: Path, at: list[tuple[int, str]]
) -> list[tuple[str, float, float]]:
    """Write ``m`` as a BVH take with gesture ``name`` made at each ``(frame, name)`` (the take
    stopping there, as in `splice`); returns each gesture's ``(name, start, end)`` seconds."""
    rots = m.local_rotations()
    trans = m.local_translations()
    ft = m.frame_time
    parts_r, parts_t, truth, done, t = [], [], [], 0, 0.0
    for frame, name in sorted(at):
        parts_r.append(rots[done:frame])
        parts_t.append(trans[done:frame])
        t += (frame - done) * ft
        r, tr = gesture_locals(m, frame, name, GESTURES[name])
        parts_r.append(r)
        parts_t.append(tr)
        truth.append((name, t, t + (len(r) - 1) * ft))
        t += len(r) * ft
        done = frame
    parts_r.append(rots[done:])
    parts_t.append(trans[done:])
    with _core.BvhWriter(path, m) as w:
        for r, tr in zip(np.concatenate(parts_r), np.concatenate(parts_t), strict=True):
            w.append_local(r.astype(np.float64), tr.astype(np.float64))
    return truth


@dataclass
class Trial:
    """What the spotter made of gestures spliced into takes, and of the takes without."""

    hits: list[float]
    """Per gesture made, the share of its take's gestures recognised."""
    false: int
    """Firings in the spliced takes that match no gesture."""
    delays: list[float]
    """Seconds from each recognised gesture's end to its firing."""
    clean: int
    """Firings in the takes without gestures (as danced, mirrored, backwards)."""
    minutes: float
    """Minutes of takes without gestures read."""
    seconds: float
    """Seconds the spotter took over the spliced takes."""
    frames: int
    """Frames of the spliced takes."""


def trial(
    db: Iterable[Clip], templates: list[_core.GestureTemplate], skip: str, seeds: int = 4
) -> Trial:
    """Every take of ``db`` but ``skip`` (the recordings' own), ``seeds`` times with gestures
    spliced about every 5 s, then as danced, mirrored and played backwards without."""
    out = Trial([], 0, [], 0, 0.0, 0.0, 0)
    for t in db:
        if t.name == skip:
            continue
        m = t.motion
        for seed in range(seeds):
            pos, truth = splice(m, np.random.default_rng([seed, *map(ord, t.name)]), 5.0)
            sp = _core.GestureSpotter(m.joint_names, rest_of(m), templates)
            start = time.perf_counter()
            found = sp.observe_all(pos, m.frame_time)
            out.seconds += time.perf_counter() - start
            out.frames += len(pos)
            r, f, d = score(found, truth)
            out.hits += [r] * len(truth)
            out.false += f
            out.delays += d
        plain = m.global_positions()
        # Mirrored, the left and right joints trade places: the body is a mirror image.
        mirrored = plain * np.array([-1.0, 1.0, 1.0], dtype=np.float32)
        for take in (plain, mirrored, plain[::-1].copy(), mirrored[::-1].copy()):
            sp = _core.GestureSpotter(m.joint_names, rest_of(m), templates)
            out.clean += len(sp.observe_all(take, m.frame_time))
            out.minutes += m.duration / 60
    return out
