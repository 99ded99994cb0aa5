"""The records that cross a boundary, each defined once: what the engine hands its
subscribers (`TickSnapshot` with its `Decision` and `PerformerState`), what a show adds for
frontends (`Telemetry`, with the NatNet client's `NatNetStats`), and what the native module
describes (`ParamSpec`, `ModeSpec`).

The native module returns records as dicts keyed by the core's field names and they are
built here with ``Record(**fields)``, so a field added on one side only fails at once; the
msgpack form of every record is derived from these definitions by `pyengine.show.codec`. This
module imports nothing but numpy: a frontend on another machine needs only it and the codec.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import MISSING, dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt


class Placement(NamedTuple):
    """A floor placement, in the one order used everywhere: turn by ``heading`` (radians,
    about +Y) and move to ``(x, z)`` meters. An edge's alignment, a walk's start and the
    engine's start are all placements."""

    x: float
    z: float
    heading: float


@dataclass(frozen=True)
class Qualities:
    """Qualities of movement (`rust/core/src/analysis/qualities.rs`), one definition for both
    dancers, each normalised by the body's standing height."""

    energy: float
    """Mean joint speed over the body's size, 1/s."""
    expansion: float
    """Mean distance of hands, feet and head from the body's centroid over its size."""
    level: float
    """Mean height of the pelvis and the head over the size (about 0.7 standing)."""
    symmetry: float
    """1 for a mirror-symmetric pose, less the more the two sides differ."""
    tempo: float
    """Accents of the movement (peaks of its speed) per second over the last 4 s."""


@dataclass(frozen=True)
class Edge:
    """One edge of a motion graph with its annotations (`MotionGraph.edge`)."""

    index: int
    from_node: int
    to_node: int
    kind: str
    """``"clip"`` (a piece of a clip) or ``"transition"`` (a blend into another clip)."""
    transition: int | None
    """The transition it plays (`MotionGraph.transition`), for a transition edge."""
    clip: int
    """The clip it ends in."""
    tail: tuple[int, int]
    """Frames ``[start, end)`` of that clip it plays after any blend."""
    align: Placement
    """Places the clip it ends in into the coordinates of the clip it starts in."""
    frames: int
    duration: float
    """Seconds."""
    displacement: tuple[float, float, float]
    """Root travel ``(x, z, heading change)`` in the edge's start frame, meters and radians."""
    speed_mean: float
    speed_max: float
    accel_mean: float
    accel_max: float
    head_end: tuple[float, ...]
    """The head's orientation (xyzw) at the end, in the start frame."""
    trajectory: npt.NDArray[np.float32]
    """Root ``(x, z, heading)`` at every frame and the end (F + 1, 3), start frame (read-only)."""
    energy: float
    """Mean joint speed, m/s."""
    extension: float
    """Mean distance of hands, feet and head from the root, meters."""
    qualities: Qualities
    """The qualities of movement over the frames it plays (the mean)."""

    def __post_init__(self) -> None:
        self.trajectory.flags.writeable = False


class ThresholdRule(NamedTuple):
    """How a graph's distance threshold was chosen: ``("absolute", D)``,
    ``("quantile", fraction)`` of the distances of all valid frame pairs, or
    ``("coverage", share)``: the lowest whose graph plays that share of the frames."""

    kind: str
    value: float


@dataclass(frozen=True)
class Pruned:
    """What pruning a graph to its largest strongly connected component removed."""

    nodes: int
    edges: int
    """Clip edges and transitions."""
    transitions: int
    frames: int
    """Database frames no kept edge plays."""


@dataclass(frozen=True)
class Transition:
    """A kept transition (`MotionGraph.transition`): from a frame of one clip into another."""

    index: int
    from_clip: int
    from_frame: int
    to_clip: int
    to_frame: int
    distance: float
    """Kovar's windowed distance (weighted squared meters)."""
    align: Placement
    """Places the destination clip into the coordinates of the source."""


@dataclass(frozen=True)
class Decision:
    """A mode's choice at a decision point."""

    tick: int
    mode: str
    candidates: tuple[int, ...]
    """Candidate edges."""
    scores: tuple[float, ...]
    """One per candidate, higher is better (the meaning is the mode's)."""
    chosen: int
    """Index into ``candidates``."""
    reason: str

    def __post_init__(self) -> None:
        # The binding hands lists; records hold tuples so they compare and hash by value.
        object.__setattr__(self, "candidates", tuple(int(c) for c in self.candidates))
        object.__setattr__(self, "scores", tuple(float(s) for s in self.scores))

    @property
    def edge(self) -> int:
        """The edge chosen."""
        return self.candidates[self.chosen]


@dataclass(frozen=True)
class PerformerState:
    """The performer as the engine knows it."""

    position: tuple[float, float]
    """Floor ``(x, z)``, meters."""
    velocity: tuple[float, float]
    """Floor velocity, m/s (given, or estimated by the core from the last two updates)."""
    age: float
    """Seconds since the last update."""
    stale: bool
    """No update for longer than the active mode's ``stale_after`` (decided by the core)."""
    pose: npt.NDArray[np.float32] | None
    """Global joint positions (J, 3) if a whole pose was given."""
    qualities: Qualities | None = None
    """How the performer moves (smoothed), when the engine knows its skeleton
    (`Engine.set_performer_body`)."""
    facing: float | None = None
    """Radians (0 to pi) the performer's front turns from facing the dancer, when their pose
    and skeleton tell their front."""
    heading: float | None = None
    """Which way the performer's front faces (radians about the vertical, as a dancer's
    ``heading``), when their pose and skeleton tell it."""


@dataclass(frozen=True)
class Answer:
    """What the `echo` mode answers the performer's last phrase with: a phrase of the
    database, nearest the one they danced."""

    clip: str
    """The take it is from."""
    start: int
    """Its first frame in that take."""
    end: int
    """Its last frame."""
    distance: float
    """How far it is from the performer's phrase (the phrase features' distance, in body
    sizes; 0 for the same movement)."""
    asked: float
    """When the performer's phrase ended, simulation seconds."""
    joined: int | None
    """The take's frame at which the dancer joined the phrase, once it has (until then it is
    on its way there)."""


@dataclass(frozen=True)
class RecognisedStyle:
    """The dance style the `style` mode recognises the performer dancing."""

    style: str
    """A style tag of the graph's clips."""
    confidence: float
    """0 halfway to the next style (or while a verdict for another style is not sure enough
    to switch), 1 on the style's centroid."""


@dataclass(frozen=True)
class GestureEvent:
    """A gesture the performer made, as the spotter recognised it."""

    name: str
    confidence: float
    """0 at the gesture's threshold, 1 for its recording itself."""
    time: float
    """Simulation seconds when it was recognised."""
    number: int
    """Gestures recognised since the engine started, this one included: a subscriber that
    missed snapshots tells a new gesture by a higher number."""
    seconds: float
    """How long the matched movement lasted."""
    action: str | None
    """What it did (an action's text, `pyengine.engine.gestures`), or None if it is not mapped or
    gesture actions are off."""
    error: str | None = None
    """Why its action failed, if it did."""


@dataclass(frozen=True)
class ClockState:
    """The beat clock at one tick (`pyengine.music.clock`): the live music's tempo, meter and phase,
    with times on the engine's clock."""

    source: str
    """Which clock: ``fixed``, ``tap``, ``performer``, ``audio`` (a file), ``live`` (a sound
    card) or ``link`` (Ableton Link)."""
    bpm: float
    beats_per_measure: int
    phase: float
    """Position within the current measure, 0..1, at ``time``."""
    downbeat: float
    """Engine seconds of the latest downbeat at or before ``time``."""
    confidence: float
    """0..1: how sure the clock is (0 until it has a tempo at all)."""
    time: float
    """Engine seconds of this reading."""
    loudness: float | None = None
    """The music's RMS level over the last half second, dBFS (an audio clock only)."""
    onset_rate: float | None = None
    """The music's onsets per second over the last two seconds (an audio clock only)."""

    @property
    def beat(self) -> float:
        """Beats since the downbeat (0 on it, fractional)."""
        return self.phase * self.beats_per_measure


@dataclass(frozen=True)
class TickSnapshot:
    """Everything about one tick, as copies: a subscriber may keep or mutate nothing shared."""

    tick: int
    time: float
    """Simulation seconds."""
    positions: npt.NDArray[np.float32]
    """Dancer's global joint positions (J, 3), meters, on the stage (read-only)."""
    rotations: npt.NDArray[np.float32]
    """Global joint rotations (J, 4) xyzw (read-only)."""
    root: tuple[float, float, float]
    """Root position, meters."""
    heading: float
    """Yaw of the root's +Z axis, radians."""
    velocity: tuple[float, float, float]
    """Root velocity, m/s."""
    performer: PerformerState | None
    target: tuple[float, float] | None
    """The choreographer's point ``(x, z)``, meters."""
    arrived: bool
    mode: str
    mode_params: Mapping[str, Any]
    """Every parameter of the active mode (built-in ones with their defaults filled in)."""
    decision: Decision | None
    edge: int
    frame: int
    clip: str
    measure: int | None
    """Measures completed since the start, in a measure-synchronous graph."""
    beat: int | None
    """The beat within the measure, 0 for the downbeat, when the graph knows its meter."""
    measure_phase: float | None
    """Position within the current measure, 0..1, in a measure-synchronous graph."""
    note: str | None
    """A warning for the operator (a plugin failed, the performer is stale), else None."""
    clock: ClockState | None = None
    """The beat clock's reading at this tick, when the show has one."""
    warp: float = 1.0
    """The playback rate: frames of the recording per tick (1 but under the phase lock)."""
    phase_locked: bool = False
    """The phase lock follows the music (a measure-synchronous graph, a confident clock)."""
    phase_error: float | None = None
    """Seconds the dancer's measure is ahead of the music's (negative: behind), in a
    measure-synchronous graph with a clock."""
    facing: float | None = None
    """Radians (0 to pi) the dancer's front turns from facing the performer, when there is
    one."""
    slide: tuple[float, float] = (0.0, 0.0)
    """How fast the dancer's path slides now on top of its moves, out of another body's way
    (the mode's ``steer`` at most) or back from the stage's edge: floor ``(x, z)`` m/s."""
    off_stage: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The stage kept: meters the root is past the stage's edge now (0 on the stage), the
    most it has ever been, and the seconds it has spent past it."""
    answer: Answer | None = None
    """What the `echo` mode is answering, while it is."""
    style: RecognisedStyle | None = None
    """The performer's style as the `style` mode recognises it, in that mode."""
    gesture: GestureEvent | None = None
    """The latest gesture recognised, if any (it stays until the next one)."""
    gestures_on: bool = False
    """Gestures are read and their actions applied (`Engine.set_gestures`)."""
    gestures_read: bool = False
    """Gestures are read (their actions on or off): there are recordings, and the
    performer's skeleton names a head, hands and feet."""
    dancer: str = "dancer"
    """The dancer's name: its OSC addresses, its recording, the control channel's."""
    others: tuple[TickSnapshot, ...] = ()
    """The rest of an ensemble at this tick, each a snapshot of its own (with no others)."""

    @property
    def dancers(self) -> tuple[TickSnapshot, ...]:
        """Every dancer at this tick, this one (the ensemble's first) first."""
        return (self, *self.others)

    @classmethod
    def assemble(cls, **fields: Any) -> TickSnapshot:
        """The snapshot of ``fields`` (every field without a default given), made at once:
        the engine makes one a dancer a tick, and a frozen dataclass's ``__init__`` sets its
        40 fields one ``object.__setattr__`` at a time (11 us on the reference machine,
        against 1 us)."""
        missing = _REQUIRED - fields.keys()
        unknown = fields.keys() - _FIELDS
        if missing or unknown:
            raise TypeError(f"TickSnapshot: missing {sorted(missing)}, unknown {sorted(unknown)}")
        snap = object.__new__(cls)
        snap.__dict__.update(_DEFAULTS)
        snap.__dict__.update(fields)
        return snap

    def with_others(self, others: tuple[TickSnapshot, ...]) -> TickSnapshot:
        """This snapshot with ``others`` as the rest of its ensemble."""
        snap = object.__new__(type(self))
        snap.__dict__.update(self.__dict__)
        snap.__dict__["others"] = others
        return snap


_FIELDS = frozenset(f.name for f in dataclasses.fields(TickSnapshot))
_DEFAULTS = {
    f.name: f.default for f in dataclasses.fields(TickSnapshot) if f.default is not MISSING
}
_REQUIRED = _FIELDS - _DEFAULTS.keys()


@dataclass(frozen=True)
class NatNetStats:
    """A NatNet client's counters at one moment."""

    connected: bool
    """A packet came from the server within the silence timeout."""
    server: str
    natnet_version: str
    multicast: bool
    frames: int
    """Frames decoded and accepted."""
    fps: float
    """Frames accepted over the last second."""
    drops: int
    """Frames missing from gaps in the frame numbers."""
    out_of_order: int
    duplicates: int
    decode_errors: int
    unknown_messages: int
    restarts: int
    """The server restarted, looped or seeked (frame numbers jumped), or answered a new hello
    after a quiet spell; each time the frame sequence and the skeleton are taken afresh."""
    model_requests: int
    latency_ms: float | None
    """Mean over the last second, from camera exposure to arrival here when the clocks are
    synchronised by echo (else the server's own system latency)."""
    latency_max_ms: float | None
    age: float | None
    """Seconds since the last frame."""
    last_error: str | None
    rejected: int = 0
    """Packets refused for coming from another address than the server's (forged or stray)."""
    non_finite: int = 0
    """Frames skipped for a NaN or infinite value in the performer's bones."""
    duet_frames: int = 0
    """Frames dropped for coming from a Duet NatNet output (never taken for the performer)."""


@dataclass(frozen=True)
class OutputState:
    """One stage output's counters (`pyengine.show.outputs`)."""

    kind: str
    """What it sends: ``osc/duet``."""
    target: str
    """Where: ``HOST:PORT``."""
    rate: float
    """Ticks sent over the last second."""
    bundles: int
    """Ticks sent whole."""
    datagrams: int
    dropped: int
    """Datagrams the network would not take, or that failed."""
    last_error: str | None = None
    failures: int = 0
    """Ticks on which the output itself failed (raised); the show went on without it."""


@dataclass(frozen=True)
class PlaybackState:
    """A replay's timeline (`duet replay LOG --frontend`): where it is, how fast it plays."""

    tick: int
    ticks: int
    """The log's ticks."""
    speed: float
    paused: bool
    what_if: bool = False
    """The dancers are not the show's: the same inputs with something changed."""


@dataclass(frozen=True)
class Telemetry:
    """What a frontend shows besides the snapshot: facts about the show, not the tick."""

    target_rate: float
    """Ticks per second the engine keeps (the graph's frame rate)."""
    actual_rate: float
    """Ticks per second over the last second."""
    paused: bool
    stage: tuple[float, float]
    """The engine's stage ``(width, depth)``, meters, centred at the origin."""
    beats_per_measure: int | None
    """The graph's meter, in a measure-synchronous graph built from music."""
    parents: tuple[int, ...]
    """The dancer's skeleton: parent index per joint (-1 for the root)."""
    performer_parents: tuple[int, ...] | None
    """The performer's skeleton, when a whole pose is known."""
    natnet: NatNetStats | None
    source: str
    """Where the performer comes from: "none", "natnet HOST:PORT", "replay TAKE"."""
    downstage: tuple[float, float]
    """Where the audience is, a unit direction ``(x, z)`` on the floor (the core's
    ``DOWNSTAGE``: +Z; stage left is then +X)."""
    outputs: tuple[OutputState, ...] = ()
    """The stage outputs the show sends to."""
    dancers: tuple[DancerInfo, ...] = ()
    """The virtual dancers, in the order they decide (their snapshots' order)."""
    modes: tuple[str, ...] = ()
    """The modes the engine can switch to: its built-ins in the registry's order, then its
    plugins (a view on another machine offers these, not its own)."""
    carrier: int = 0
    """The dancer's joint placed on the stage (the core's carrier): the joints above it are a
    dummy root that never moves, which no view draws as a bone."""
    playback: PlaybackState | None = None
    """A replay's timeline; None in a live show."""

    def colour(self, name: str) -> tuple[int, int, int]:
        """The colour dancer ``name`` is drawn in (the first dancer's default without one)."""
        for d in self.dancers:
            if d.name == name:
                return d.colour
        return DANCER_COLOURS[0]


DANCER_COLOURS: tuple[tuple[int, int, int], ...] = (
    (236, 72, 153),
    (251, 191, 36),
    (52, 211, 153),
    (167, 139, 250),
    (251, 146, 60),
    (248, 113, 113),
    (163, 230, 53),
    (226, 232, 240),
)
"""The colours dancers get unless the setup names theirs (sRGB, 0-255), in turn: none near
the performer's blue."""


@dataclass(frozen=True)
class DancerInfo:
    """One virtual dancer of the show: what it is called and how it is drawn."""

    name: str
    colour: tuple[int, int, int]
    """sRGB, 0 to 255."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a built-in mode, as the core's table defines it."""

    name: str
    unit: str
    """``m``, ``s`` or ``count``."""
    default: float
    min: float
    max: float
    integer: bool
    doc: str


@dataclass(frozen=True)
class ModeSpec:
    """A built-in mode: its name, what it does and its parameters (the core's table)."""

    name: str
    doc: str
    params: tuple[ParamSpec, ...]

    @property
    def defaults(self) -> dict[str, float | int]:
        """Every parameter at its default."""
        return {p.name: int(p.default) if p.integer else p.default for p in self.params}
