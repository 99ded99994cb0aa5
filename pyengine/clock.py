"""The beat clock: the live music's tempo, meter and phase, read by the engine at every tick
(`ClockState` in each snapshot, shown by the monitor, given to plugin modes).

Sources, chosen with ``--clock SPEC`` or ``[engine] clock = "SPEC"`` (`parse_clock`):

- ``fixed:BPM[/BEATS]``: a fixed tempo and meter, its first downbeat when the show starts;
  a cue (``duet`` control ``cue``, `Engine.cue`) puts a downbeat on the moment it comes.
- ``tap[:BEATS]``: the operator taps the downbeats (control ``tap``, `Engine.tap`); the tempo
  is the median of the last taps' intervals, the phase runs from the last tap, and the
  confidence says how steady the taps were.

Every time is engine seconds (`Engine.time`), so a run is reproducible whatever the machine.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque

from pyengine.records import ClockState

CLOCK_SOURCES = ("fixed", "tap")
"""The clock sources `parse_clock` knows."""
TEMPO_RANGE = (20.0, 400.0)
"""Beats per minute a clock may have."""
TAP_WINDOW = 8
"""Taps the tap clock keeps (its tempo is the median of their intervals)."""
TAP_GAP = (0.25, 12.0)
"""Seconds a measure between two taps may last; a tap after a longer silence starts afresh."""


class ClockError(ValueError):
    """A clock that cannot be made or used; the message says which and why."""


class BeatClock(ABC):
    """A source of tempo and phase on the engine's clock."""

    name: str

    @abstractmethod
    def read(self, t: float) -> ClockState | None:
        """The clock at engine time ``t`` (None while it knows no tempo)."""

    def cue(self, t: float) -> None:
        """Put a downbeat at ``t``."""
        raise ClockError(f"the {self.name} clock takes no cue")

    def tap(self, t: float) -> None:
        """The operator tapped a downbeat at ``t``."""
        raise ClockError(f"the {self.name} clock takes no taps")


def _check_meter(beats: int) -> int:
    if not 1 <= beats <= 32:
        raise ClockError(f"a measure of {beats} beats: give 1 to 32")
    return beats


def _check_bpm(bpm: float) -> float:
    lo, hi = TEMPO_RANGE
    if not (math.isfinite(bpm) and lo <= bpm <= hi):
        raise ClockError(f"a tempo of {bpm} BPM is outside {lo:g} to {hi:g}")
    return bpm


def _state(name: str, bpm: float, beats: int, downbeat: float, t: float, conf: float) -> ClockState:
    measure = beats * 60.0 / bpm
    since = (t - downbeat) % measure
    return ClockState(
        source=name,
        bpm=bpm,
        beats_per_measure=beats,
        phase=since / measure,
        downbeat=t - since,
        confidence=conf,
        time=t,
    )


class FixedClock(BeatClock):
    """A fixed tempo and meter with a downbeat at ``downbeat`` (engine seconds)."""

    name = "fixed"

    def __init__(self, bpm: float, beats_per_measure: int = 4, downbeat: float = 0.0) -> None:
        self.bpm = _check_bpm(float(bpm))
        self.beats_per_measure = _check_meter(int(beats_per_measure))
        self.downbeat = float(downbeat)

    def read(self, t: float) -> ClockState:
        return _state(self.name, self.bpm, self.beats_per_measure, self.downbeat, t, 1.0)

    def cue(self, t: float) -> None:
        self.downbeat = float(t)


class TapClock(BeatClock):
    """Downbeats tapped by the operator: one tap per measure."""

    name = "tap"

    def __init__(self, beats_per_measure: int = 4) -> None:
        self.beats_per_measure = _check_meter(int(beats_per_measure))
        self.taps: deque[float] = deque(maxlen=TAP_WINDOW)

    def tap(self, t: float) -> None:
        lo, hi = TAP_GAP
        if self.taps and not lo <= t - self.taps[-1] <= hi:
            if t - self.taps[-1] < lo:
                return  # a double tap: the first one counts
            self.taps.clear()
        self.taps.append(float(t))

    def cue(self, t: float) -> None:
        self.tap(t)

    def read(self, t: float) -> ClockState | None:
        if len(self.taps) < 2:
            return None
        gaps = sorted(b - a for a, b in zip(self.taps, list(self.taps)[1:], strict=False))
        measure = gaps[len(gaps) // 2]
        spread = max(abs(g - measure) for g in gaps) / measure
        # Two taps give a tempo but no check of it; each steady tap after adds confidence.
        conf = max(0.0, 1.0 - 5.0 * spread) * min(1.0, len(gaps) / 3)
        bpm = min(max(self.beats_per_measure * 60.0 / measure, TEMPO_RANGE[0]), TEMPO_RANGE[1])
        return _state(self.name, bpm, self.beats_per_measure, self.taps[-1], t, conf)


def parse_clock(spec: str) -> BeatClock:
    """A clock from its command-line form: ``fixed:BPM[/BEATS]`` or ``tap[:BEATS]``."""
    kind, _, rest = spec.strip().partition(":")
    try:
        if kind == "fixed":
            bpm, _, beats = rest.partition("/")
            if not bpm:
                raise ClockError("give the tempo, as in fixed:126 or fixed:126/3")
            return FixedClock(float(bpm), int(beats) if beats else 4)
        if kind == "tap":
            return TapClock(int(rest) if rest else 4)
    except ValueError as e:
        raise ClockError(f"clock {spec!r}: {e}") from None
    raise ClockError(f"clock {spec!r}: choose one of {', '.join(CLOCK_SOURCES)}")


__all__ = [
    "CLOCK_SOURCES",
    "BeatClock",
    "ClockError",
    "ClockState",
    "FixedClock",
    "TapClock",
    "parse_clock",
]
