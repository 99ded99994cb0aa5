"""Generate the embedded default takes: procedural dance on the original lab's skeleton.

Run from the repository root: ``python data/generate_default.py``. It rewrites
``pyengine/default_data/`` (``data/default`` links there), which ships inside the wheel.

The skeleton is the seed report's (Hips, Spine1, Neck, Head, shoulders, arms, hands, legs,
feet, toes; centimeters; 100 fps; ZXY rotation channels). Each take is a sequence of one-measure
moves at 120 BPM in 4/4 (200 frames per measure). Every move starts and ends in the same neutral
stance with zero joint velocity, and moves share phrases (steps, weight shifts, arm swings), so a
motion graph built from the takes connects them at measure boundaries and inside moves alike.
The output is deterministic: the same script writes the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

FPS = 100
BPM = 120.0
BEATS = 4
MEASURE = round(FPS * 60.0 / BPM * BEATS)  # 200 frames
HIP_HEIGHT = 81.197263

# (name, parent, offset) in centimeters, file order.
SKELETON: list[tuple[str, int, tuple[float, float, float]]] = [
    ("Hips", -1, (0.0, 0.0, 0.0)),
    ("Spine1", 0, (0.0, 26.239704, 0.0)),
    ("Neck", 1, (0.0, 19.126398, 1.738763)),
    ("Head", 2, (0.0, 12.010013, -1.715716)),
    ("LeftShoulder", 1, (3.450920, 17.462563, -0.165682)),
    ("LeftArm", 4, (9.874601, 0.0, 0.0)),
    ("LeftForeArm", 5, (28.338211, 0.0, 0.0)),
    ("LeftHand", 6, (21.230946, 0.0, 0.0)),
    ("RightShoulder", 1, (-3.411501, 17.462563, -0.165682)),
    ("RightArm", 8, (-9.874601, 0.0, 0.0)),
    ("RightForeArm", 9, (-28.338211, 0.0, 0.0)),
    ("RightHand", 10, (-21.230946, 0.0, 0.0)),
    ("LeftUpLeg", 0, (8.578581, 0.0, 0.0)),
    ("LeftLeg", 12, (0.0, -34.842335, 0.0)),
    ("LeftFoot", 13, (0.0, -40.778851, 0.0)),
    ("LeftToeBase", 14, (0.0, -5.576077, 12.867871)),
    ("RightUpLeg", 0, (-8.578581, 0.0, 0.0)),
    ("RightLeg", 16, (0.0, -34.842335, 0.0)),
    ("RightFoot", 17, (0.0, -40.778851, 0.0)),
    ("RightToeBase", 18, (0.0, -5.576077, 12.867871)),
]
END_SITES: dict[int, tuple[float, float, float]] = {
    3: (0.0, 21.446451, 0.0),
    7: (12.867871, 0.0, 0.0),
    11: (-12.867871, 0.0, 0.0),
    15: (0.0, 0.0, 3.431432),
    19: (0.0, 0.0, 3.431432),
}
J = {name: i for i, (name, _, _) in enumerate(SKELETON)}

# The neutral stance every move starts and ends in: arms relaxed down at the sides, slight
# knee bend. Angles in degrees as (Z, X, Y) per joint.
NEUTRAL = np.zeros((len(SKELETON), 3))
NEUTRAL[J["LeftArm"]] = (-70.0, 0.0, 0.0)
NEUTRAL[J["RightArm"]] = (70.0, 0.0, 0.0)
NEUTRAL[J["LeftForeArm"]] = (0.0, 0.0, -15.0)
NEUTRAL[J["RightForeArm"]] = (0.0, 0.0, 15.0)
NEUTRAL[J["LeftUpLeg"]] = (0.0, -6.0, 0.0)
NEUTRAL[J["RightUpLeg"]] = (0.0, -6.0, 0.0)
NEUTRAL[J["LeftLeg"]] = (0.0, 12.0, 0.0)
NEUTRAL[J["RightLeg"]] = (0.0, 12.0, 0.0)
NEUTRAL[J["LeftFoot"]] = (0.0, -6.0, 0.0)
NEUTRAL[J["RightFoot"]] = (0.0, -6.0, 0.0)
KNEE_DROP = 0.4  # cm the hips sit lower in the neutral stance (toes on the floor)


def smoothstep(x: np.ndarray) -> np.ndarray:
    """C2 ramp from 0 to 1 on [0, 1] (zero first and second derivatives at the ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def bump(u: np.ndarray, a: float, b: float) -> np.ndarray:
    """Smooth bump: 0 outside [a, b], 1 at the middle, zero slope at both ends."""
    x = np.clip((u - a) / (b - a), 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


class Frame:
    """Offsets from the neutral stance for one measure."""

    def __init__(self, frames: int = MEASURE) -> None:
        # frames + 1 samples: the last one (u = 1) is the end state, the next measure's start.
        n = frames + 1
        self.u = np.arange(n) / frames
        self.angles = np.zeros((n, len(SKELETON), 3))
        self.move = np.zeros((n, 2))  # root travel (side x, forward z) in the move's frame, cm
        self.lift = np.zeros(n)  # root height change, cm
        self.turn = np.zeros(n)  # yaw change, degrees

    def rot(self, joint: str, axis: str, values: np.ndarray) -> None:
        self.angles[:, J[joint], "ZXY".index(axis)] += values


def step(f: Frame, leg: str, a: float, b: float, forward: float, side: float, amp: float) -> None:
    """One step with `leg` between phases a and b: the foot lifts and swings, the body follows."""
    other = "Right" if leg == "Left" else "Left"
    lift = bump(f.u, a, b)
    f.rot(f"{leg}UpLeg", "X", -28.0 * amp * lift - 12.0 * forward / 30.0 * lift)
    f.rot(f"{leg}Leg", "X", 45.0 * amp * lift)
    f.rot(f"{leg}Foot", "X", -12.0 * amp * lift)
    f.rot(f"{other}Leg", "X", 2.0 * amp * lift)
    f.rot("Hips", "Z", (4.0 if leg == "Left" else -4.0) * amp * lift)
    ramp = smoothstep((f.u - a) / (b - a))
    f.move[:, 0] += side * ramp
    f.move[:, 1] += forward * ramp
    f.lift += -0.4 * amp * lift


def arm_swing(f: Frame, amp: float, beats: float = 2.0, phase: float = 0.0) -> None:
    """Counter-swinging arms (shoulder flexion), fading in and out with the measure."""
    env = bump(f.u, 0.0, 1.0)
    s = np.sin(2 * np.pi * (beats * f.u + phase))
    f.rot("LeftArm", "Y", 25.0 * amp * env * s)
    f.rot("RightArm", "Y", 25.0 * amp * env * s)
    f.rot("LeftForeArm", "Y", -20.0 * amp * env * (1 + s) / 2)
    f.rot("RightForeArm", "Y", 20.0 * amp * env * (1 - s) / 2)


def breathe(f: Frame, amp: float) -> None:
    """Spine and head sway on the beat."""
    env = bump(f.u, 0.0, 1.0)
    f.rot("Spine1", "X", 4.0 * amp * env * np.sin(2 * np.pi * BEATS * f.u))
    f.rot("Spine1", "Y", 6.0 * amp * env * np.sin(2 * np.pi * 2 * f.u))
    f.rot("Head", "Y", -5.0 * amp * env * np.sin(2 * np.pi * 2 * f.u))


def move_side_steps(f: Frame, amp: float) -> None:
    step(f, "Right", 0.0, 0.25, 0.0, -30.0 * amp, amp)
    step(f, "Left", 0.25, 0.5, 0.0, 30.0 * amp, amp)
    step(f, "Left", 0.5, 0.75, 0.0, 30.0 * amp, amp)
    step(f, "Right", 0.75, 1.0, 0.0, -30.0 * amp, amp)
    arm_swing(f, 0.6 * amp)
    breathe(f, amp)


def move_walk(f: Frame, amp: float) -> None:
    for k, leg in enumerate(["Left", "Right", "Left", "Right"]):
        step(f, leg, k / 4, (k + 1) / 4, 32.0 * amp, 0.0, amp)
    arm_swing(f, amp)
    breathe(f, 0.5 * amp)


def move_turn(f: Frame, amp: float, degrees: float) -> None:
    for k, leg in enumerate(["Right", "Left", "Right", "Left"]):
        step(f, leg, k / 4, (k + 1) / 4, 4.0, 0.0, 0.6 * amp)
    f.turn += degrees * smoothstep(f.u * 1.05)
    env = bump(f.u, 0.0, 1.0)
    f.rot("LeftArm", "Z", 55.0 * amp * env)
    f.rot("RightArm", "Z", -55.0 * amp * env)
    f.rot("Head", "Y", -0.15 * degrees * bump(f.u, 0.0, 0.5))


def move_arm_wave(f: Frame, amp: float) -> None:
    env = bump(f.u, 0.0, 1.0)
    wave = np.sin(2 * np.pi * 2 * f.u)
    f.rot("LeftArm", "Z", 95.0 * amp * env + 15.0 * amp * env * wave)
    f.rot("RightArm", "Z", -95.0 * amp * env + 15.0 * amp * env * wave)
    f.rot("LeftForeArm", "Z", 30.0 * amp * env * np.sin(2 * np.pi * 2 * f.u + 1.0))
    f.rot("RightForeArm", "Z", 30.0 * amp * env * np.sin(2 * np.pi * 2 * f.u + 1.0))
    f.rot("LeftHand", "Z", 25.0 * amp * env * np.sin(2 * np.pi * 4 * f.u))
    f.rot("RightHand", "Z", 25.0 * amp * env * np.sin(2 * np.pi * 4 * f.u))
    f.rot("Hips", "Z", 5.0 * amp * env * wave)
    f.rot("Spine1", "Z", -8.0 * amp * env * wave)
    breathe(f, 0.5 * amp)


def move_bounce(f: Frame, amp: float) -> None:
    env = bump(f.u, 0.0, 1.0)
    beat = np.sin(np.pi * BEATS * f.u) ** 2
    f.lift += -7.0 * amp * env * beat
    for side in ("Left", "Right"):
        f.rot(f"{side}UpLeg", "X", -14.0 * amp * env * beat)
        f.rot(f"{side}Leg", "X", 28.0 * amp * env * beat)
        f.rot(f"{side}Foot", "X", -14.0 * amp * env * beat)
    pump = env * np.sin(2 * np.pi * BEATS / 2 * f.u)
    f.rot("LeftArm", "Y", 50.0 * amp * pump)
    f.rot("RightArm", "Y", 50.0 * amp * pump)
    f.rot("LeftForeArm", "Y", -60.0 * amp * env)
    f.rot("RightForeArm", "Y", 60.0 * amp * env)
    f.rot("Head", "X", 6.0 * amp * env * beat)


def move_salsa_basic(f: Frame, amp: float) -> None:
    # Forward on 1, replace on 2, back on 3, replace on 4: the body rocks, ending where it began.
    step(f, "Left", 0.0, 0.25, 22.0 * amp, 0.0, amp)
    step(f, "Right", 0.25, 0.5, -22.0 * amp, 0.0, 0.7 * amp)
    step(f, "Right", 0.5, 0.75, -22.0 * amp, 0.0, amp)
    step(f, "Left", 0.75, 1.0, 22.0 * amp, 0.0, 0.7 * amp)
    env = bump(f.u, 0.0, 1.0)
    f.rot("Hips", "Y", 10.0 * amp * env * np.sin(2 * np.pi * 2 * f.u))
    f.rot("Spine1", "Y", -14.0 * amp * env * np.sin(2 * np.pi * 2 * f.u))
    f.rot("LeftArm", "Z", 40.0 * amp * env)
    f.rot("RightArm", "Z", -40.0 * amp * env)
    f.rot("LeftForeArm", "Y", -50.0 * amp * env)
    f.rot("RightForeArm", "Y", 50.0 * amp * env)


def bend(f: Frame) -> None:
    """Re-express the travel so each increment goes along the heading the body has then."""
    d = np.diff(f.move, axis=0)
    t = np.radians(f.turn[:-1])
    c, s = np.cos(t), np.sin(t)
    rotated = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
    f.move = np.concatenate([np.zeros((1, 2)), np.cumsum(rotated, axis=0)])


def move_curve(f: Frame, amp: float, degrees: float) -> None:
    """Walk an arc: four steps forward while the heading turns by ``degrees``."""
    for k, leg in enumerate(["Left", "Right", "Left", "Right"]):
        step(f, leg, k / 4, (k + 1) / 4, 28.0 * amp, 0.0, amp)
    f.turn += degrees * smoothstep(f.u)
    bend(f)
    arm_swing(f, 0.8 * amp)
    f.rot("Spine1", "Y", 0.08 * degrees * bump(f.u, 0.0, 1.0))


def move_quarter(f: Frame, amp: float, degrees: float) -> None:
    """A quarter turn on the spot with a step out, arms opening."""
    for k, leg in enumerate(["Left", "Right"] if degrees > 0 else ["Right", "Left"]):
        step(f, leg, k / 2, (k + 1) / 2, 8.0 * amp, 0.0, 0.8 * amp)
    f.turn += degrees * smoothstep(f.u)
    bend(f)
    env = bump(f.u, 0.0, 1.0)
    f.rot("LeftArm", "Z", 35.0 * amp * env)
    f.rot("RightArm", "Z", -35.0 * amp * env)
    breathe(f, 0.5 * amp)


def move_side_travel(f: Frame, amp: float, direction: float) -> None:
    """Chassé: close-and-step four times to one side, travelling about a meter."""
    lead, trail = ("Left", "Right") if direction > 0 else ("Right", "Left")
    for k in range(4):
        step(f, lead, k / 4, k / 4 + 0.125, 0.0, 18.0 * amp * direction, amp)
        step(f, trail, k / 4 + 0.125, (k + 1) / 4, 0.0, 14.0 * amp * direction, 0.7 * amp)
    arm_swing(f, 0.5 * amp, beats=4.0)
    breathe(f, amp)


def move_walk_back(f: Frame, amp: float) -> None:
    for k, leg in enumerate(["Right", "Left", "Right", "Left"]):
        step(f, leg, k / 4, (k + 1) / 4, -22.0 * amp, 0.0, 0.8 * amp)
    arm_swing(f, 0.6 * amp, phase=0.5)
    breathe(f, 0.5 * amp)


MOVES: dict[str, Callable[[Frame, float], None]] = {
    "side": move_side_steps,
    "walk": move_walk,
    "turn_left": lambda f, a: move_turn(f, a, 180.0),
    "turn_right": lambda f, a: move_turn(f, a, -180.0),
    "spin": lambda f, a: move_turn(f, a, 360.0),
    "wave": move_arm_wave,
    "bounce": move_bounce,
    "basic": move_salsa_basic,
    "curve_left": lambda f, a: move_curve(f, a, 90.0),
    "curve_right": lambda f, a: move_curve(f, a, -90.0),
    "quarter_left": lambda f, a: move_quarter(f, a, 90.0),
    "quarter_right": lambda f, a: move_quarter(f, a, -90.0),
    "chasse_left": lambda f, a: move_side_travel(f, a, 1.0),
    "chasse_right": lambda f, a: move_side_travel(f, a, -1.0),
    "walk_back": move_walk_back,
}

TAKES: dict[str, list[str]] = {
    "steps_and_turns": ["side", "walk", "turn_left", "walk", "basic"],
    "waves": ["wave", "side", "wave", "bounce", "turn_right"],
    "travel": ["walk", "walk", "turn_right", "walk", "turn_left"],
    "salsa": ["basic", "basic", "spin", "side", "basic"],
    "party": ["bounce", "wave", "walk", "spin", "bounce"],
    "wander": ["curve_left", "walk", "quarter_right", "chasse_left", "curve_right", "walk_back"],
    "promenade": ["quarter_left", "walk", "curve_right", "chasse_right", "walk", "quarter_right"],
}

# Each take's dance style, for the `style` mode: the takes led by the arms (waves, bounces)
# against those led by the feet (steps, walks, turns), the split the qualities of movement
# tell apart best in these takes (85% of 4 s windows, each take left out of the model).
STYLES: dict[str, str] = {
    "steps_and_turns": "steps",
    "waves": "arms",
    "travel": "steps",
    "salsa": "steps",
    "party": "arms",
    "wander": "steps",
    "promenade": "steps",
}

# Takes in a second tempo (the music database, ``default_data/music``): a beat's lead-in, a
# count-in of claps on all eight beats of two measures, then dance. 220 frames per measure.
MUSIC_MEASURE = 220
MUSIC_BPM = FPS * 60.0 * BEATS / MUSIC_MEASURE  # 109.09 BPM: a beat is 0.55 s
MUSIC_TAKES: dict[str, list[str]] = {
    "clap_and_walk": ["walk", "side", "turn_left", "walk", "basic"],
    "clap_and_bounce": ["bounce", "wave", "bounce", "spin", "bounce"],
}
MUSIC_TRACK = "clap_and_walk"  # the take the generated drum track sits beside (same name)
TRACK_RATE = 16000
TRACK_MEASURES = 8


def count_in(measure: int) -> Frame:
    """A beat's lead-in (the arms rise forward), claps on the eight beats of two measures,
    the arms back down in the last beat: hands strike together on every beat."""
    beat = measure // BEATS
    f = Frame(beat + 2 * measure)  # the dance goes on from the third downbeat
    b = f.u * (len(f.u) - 1) / beat  # beats since the start
    rise = smoothstep(np.clip(b / 0.7, 0.0, 1.0))
    lower = 1.0 - smoothstep(np.clip((b - 8.3) / 0.7, 0.0, 1.0))
    k = b - 1.0  # claps at k = 0 .. 7
    near = np.abs(k - np.round(k))
    apart = np.where((k > -0.5) & (k < 7.5), np.minimum(1.0, near / 0.3), 1.0)
    # Arms level (shoulder Z) and swung forward (Y) from 70 degrees open to 98 (touching).
    held = rise * lower
    swing = -(98.0 - 28.0 * apart) * held
    f.rot("LeftArm", "Z", 70.0 * held)
    f.rot("RightArm", "Z", -70.0 * held)
    f.rot("LeftArm", "Y", swing)
    f.rot("RightArm", "Y", -swing)
    # A little knee bounce on every beat.
    bounce = held * np.sin(np.pi * b) ** 2
    for leg in ("Left", "Right"):
        f.rot(f"{leg}Leg", "X", 6.0 * bounce)
        f.rot(f"{leg}UpLeg", "X", -3.0 * bounce)
    f.lift += -1.0 * bounce
    return f


def render_take(
    moves: list[str], seed: int, measure: int = MEASURE, clapped: bool = False
) -> np.ndarray:
    """Channel values (frames, 63) for a take: ZXY angles, root position in cm on the floor;
    ``clapped`` takes start with a `count_in`."""
    rng = np.random.default_rng(seed)
    parts: list[Frame] = [count_in(measure)] if clapped else []
    pos = np.array([rng.uniform(-100, 100), rng.uniform(-100, 100)])
    for name in moves:
        f = Frame(measure)
        MOVES[name](f, float(rng.uniform(0.85, 1.15)))
        parts.append(f)
    frames = sum(len(p.u) - 1 for p in parts) + 1  # the final frame closes the last part
    angles = np.zeros((frames, len(SKELETON), 3))
    root = np.zeros((frames, 3))
    yaw = np.zeros(frames)
    heading = 0.0
    at = 0
    for f in parts:
        n = len(f.u) - 1
        sl = slice(at, at + n)
        # Travel is expressed in the move's starting heading (+Z forward, +X to the side).
        c0, s0 = math.cos(math.radians(heading)), math.sin(math.radians(heading))
        dx = c0 * f.move[:, 0] + s0 * f.move[:, 1]
        dz = -s0 * f.move[:, 0] + c0 * f.move[:, 1]
        angles[sl] = f.angles[:n]
        root[sl, 0] = pos[0] + dx[:n]
        root[sl, 2] = pos[1] + dz[:n]
        root[sl, 1] = f.lift[:n]
        yaw[sl] = heading + f.turn[:n]
        pos = pos + np.array([dx[-1], dz[-1]])
        heading += float(f.turn[-1])
        at += n
    # Closing frame: neutral stance at the final position and heading.
    root[-1] = (pos[0], 0.0, pos[1])
    yaw[-1] = heading
    angles += NEUTRAL
    out = np.zeros((frames, 6 + 3 * (len(SKELETON) - 1)))
    out[:, 0] = root[:, 0]
    out[:, 1] = HIP_HEIGHT - KNEE_DROP + root[:, 1]
    out[:, 2] = root[:, 2]
    out[:, 3] = angles[:, 0, 0]
    out[:, 4] = angles[:, 0, 1]
    out[:, 5] = angles[:, 0, 2] + yaw
    out[:, 6:] = angles[:, 1:, :].reshape(frames, -1)
    return np.round(out, 3) + 0.0  # + 0.0 turns -0.0 into 0.0


def write_takes(
    out_dir: Path, takes: dict[str, list[str]], seed: int, measure: int, clapped: bool
) -> list[str]:
    """Write each take's BVH; returns its manifest entries."""
    # Written by the core's BVH writer, the one every recording goes through.
    from pyengine._core import BvhWriter

    names = [name for name, _, _ in SKELETON]
    parents = [parent for _, parent, _ in SKELETON]
    offsets = np.array([off for _, _, off in SKELETON], dtype=np.float64)
    ends = list(END_SITES.items())
    bpm = FPS * 60.0 * BEATS / measure
    lead = (measure // BEATS) / FPS if clapped else 0.0
    entries = []
    for k, (name, moves) in enumerate(takes.items()):
        values = render_take(moves, seed + k, measure, clapped)
        path = out_dir / f"{name}.bvh"
        with BvhWriter.from_bones(path, names, parents, offsets, 1 / FPS, ends) as take:
            take.append_channels(values)
        entries += [
            "[[clip]]",
            f'file = "{name}.bvh"',
            'unit = "cm"',
            f"bpm = {round(bpm, 6):g}" if bpm == round(bpm) else f"bpm = {bpm:.6f}",
            f"beats_per_measure = {BEATS}",
            f"first_downbeat = {lead:g}" if lead else "first_downbeat = 0.0",
            *([f'style = "{STYLES[name]}"'] if name in STYLES else []),
            f"# moves: {', '.join((['count_in'] if clapped else []) + moves)}",
            "",
        ]
    return entries


def main() -> None:
    out_dir = Path(__file__).resolve().parent.parent / "pyengine" / "default_data"
    out_dir.mkdir(parents=True, exist_ok=True)
    header = ["[database]", f"frame_rate = {FPS}", ""]
    entries = write_takes(out_dir, TAKES, 1000, MEASURE, clapped=False)
    text = "# The embedded default motion database (generated by data/generate_default.py).\n"
    (out_dir / "manifest.toml").write_text(text + "\n".join(header + entries), encoding="ascii")
    # The music database: clapped takes at another tempo, and the drum track of one of them.
    music_dir = out_dir / "music"
    music_dir.mkdir(exist_ok=True)
    entries = write_takes(music_dir, MUSIC_TAKES, 2000, MUSIC_MEASURE, clapped=True)
    text = (
        "# Takes that start with claps on the beat, at another tempo than the default data's,\n"
        f"# and the drum track {MUSIC_TRACK}.wav beside one (data/generate_default.py).\n"
    )
    (music_dir / "manifest.toml").write_text(text + "\n".join(header + entries), encoding="ascii")
    write_track(music_dir / f"{MUSIC_TRACK}.wav")


def write_track(path: Path) -> None:
    """The drum track of the music takes: their tempo, its first downbeat where their count-in
    claps start (after a beat's pickup), a whole number of measures so that it loops."""
    import sys
    import wave

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from music import drum_track

    beat = 60.0 / MUSIC_BPM
    seconds = TRACK_MEASURES * BEATS * beat
    samples, _, _ = drum_track(MUSIC_BPM, seconds, TRACK_RATE, BEATS, first_downbeat=beat, seed=7)
    pcm = np.round(np.clip(samples, -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(TRACK_RATE)
        w.writeframes(pcm.tobytes())


if __name__ == "__main__":
    main()
