"""The beat clock: the live music's tempo, meter and phase, read by the engine at every tick
(`ClockState` in each snapshot, shown by the monitor, given to plugin modes).

Sources, chosen with ``--clock SPEC`` or ``[engine] clock = "SPEC"`` (`parse_clock`):

- ``fixed:BPM[/BEATS]``: a fixed tempo and meter, its first downbeat when the show starts;
  a cue (``duet`` control ``cue``, `Engine.cue`) puts a downbeat on the moment it comes.
- ``tap[:BEATS]``: the operator taps the downbeats (control ``tap``, `Engine.tap`); the tempo
  is the median of the last taps' intervals, the phase runs from the last tap, and the
  confidence says how steady the taps were.
- ``audio[:FILE.wav]``, ``live[:DEVICE]``: the music heard, from a file or a sound card
  (`pyengine.music.audio`).
- ``link[:BEATS]``: an Ableton Link session's tempo and phase (`LinkClock`).
- ``performer[:BEATS]``: beats from the performer's live skeleton, so a dancer sets the tempo
  by dancing or clapping: the summed joint speed over the last `MOTION_WINDOW` seconds, its
  autocorrelation weighted towards 120 BPM (an octave's spread, so half and double tempos
  lose), the peak refined between samples; beats fall on the envelope's minima (the moments
  the body is stillest: a step landing, a bounce's low point, a clap).

Every time is engine seconds (`Engine.time`), so a run is reproducible whatever the machine.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from pyengine.records import ClockState

if TYPE_CHECKING:
    import numpy.typing as npt

CLOCK_SOURCES = ("fixed", "tap", "performer", "audio", "live", "link")
"""The clock sources `parse_clock` knows."""
TEMPO_RANGE = (20.0, 400.0)
"""Beats per minute a clock may have."""
TAP_WINDOW = 8
"""Taps the tap clock keeps (its tempo is the median of their intervals)."""
TAP_GAP = (0.25, 12.0)
"""Seconds a measure between two taps may last; a tap after a longer silence starts afresh."""


MOTION_WINDOW = 6.0
"""Seconds of the performer's motion the performer clock looks at."""
MOTION_TEMPI = (60.0, 180.0)
"""Beats per minute the performer clock considers."""
MOTION_PRIOR = (120.0, 1.0)
"""The performer clock's tempo preference: the centre (BPM) and its spread (octaves)."""
MOTION_EVERY = 0.25
"""Seconds between the performer clock's estimates."""


class ClockError(ValueError):
    """A clock that cannot be made or used; the message says which and why."""


class BeatClock(ABC):
    """A source of tempo and phase on the engine's clock."""

    name: str
    replayable = True
    """Its readings follow from the engine's calls alone (fixed, taps, the performer, a
    file): a replay of the show's inputs reads the same. A clock that listens to the world
    (a sound card, a Link session) is not, and a show log keeps its readings."""

    @abstractmethod
    def read(self, t: float) -> ClockState | None:
        """The clock at engine time ``t`` (None while it knows no tempo)."""

    def cue(self, t: float) -> None:
        """Put a downbeat at ``t``."""
        raise ClockError(f"the {self.name} clock takes no cue")

    def tap(self, t: float) -> None:
        """The operator tapped a downbeat at ``t``."""
        raise ClockError(f"the {self.name} clock takes no taps")

    def observe(self, t: float, pose: npt.NDArray[np.float32]) -> None:  # noqa: B027
        """The performer's pose ``(J, 3)`` at engine time ``t`` (ignored by most clocks)."""

    def close(self) -> None:  # noqa: B027
        """Let go of what the clock holds (a sound card's stream, a network session)."""


def check_meter(beats: int) -> int:
    """``beats`` per measure, checked."""
    if not 1 <= beats <= 32:
        raise ClockError(f"a measure of {beats} beats: give 1 to 32")
    return beats


def _check_bpm(bpm: float) -> float:
    lo, hi = TEMPO_RANGE
    if not (math.isfinite(bpm) and lo <= bpm <= hi):
        raise ClockError(f"a tempo of {bpm} BPM is outside {lo:g} to {hi:g}")
    return bpm


def clock_state(
    name: str, bpm: float, beats: int, downbeat: float, t: float, conf: float
) -> ClockState:
    """The reading at ``t`` of a clock at ``bpm`` with a downbeat at ``downbeat``."""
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
        self.beats_per_measure = check_meter(int(beats_per_measure))
        self.downbeat = float(downbeat)

    def read(self, t: float) -> ClockState:
        return clock_state(self.name, self.bpm, self.beats_per_measure, self.downbeat, t, 1.0)

    def cue(self, t: float) -> None:
        self.downbeat = float(t)


class TapClock(BeatClock):
    """Downbeats tapped by the operator: one tap per measure."""

    name = "tap"

    def __init__(self, beats_per_measure: int = 4) -> None:
        self.beats_per_measure = check_meter(int(beats_per_measure))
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
        return clock_state(self.name, bpm, self.beats_per_measure, self.taps[-1], t, conf)


class PerformerClock(BeatClock):
    """Beats from the performer's motion (see the module's docstring)."""

    name = "performer"

    def __init__(self, beats_per_measure: int = 4) -> None:
        self.beats_per_measure = check_meter(int(beats_per_measure))
        self._samples: deque[tuple[float, float]] = deque()
        self._last: tuple[float, npt.NDArray[np.float64]] | None = None
        self._estimate: tuple[float, float, float] | None = None  # period, beat time, conf
        self._estimated_at = -math.inf
        self._anchor: float | None = None

    def observe(self, t: float, pose: npt.NDArray[np.float32]) -> None:
        p = np.asarray(pose, dtype=np.float64)
        if self._last is not None and t > self._last[0] and p.shape == self._last[1].shape:
            speed = float(np.linalg.norm(p - self._last[1], axis=1).sum()) / (t - self._last[0])
            self._samples.append((t, speed))
            while self._samples and self._samples[0][0] < t - MOTION_WINDOW:
                self._samples.popleft()
        self._last = (t, p)

    def _estimate_now(self) -> tuple[float, float, float] | None:
        if len(self._samples) < 16:
            return None
        times = np.array([s[0] for s in self._samples])
        span = times[-1] - times[0]
        if span < 0.5 * MOTION_WINDOW:
            return None
        # The envelope on a uniform grid at the samples' mean rate.
        dt = span / (len(times) - 1)
        grid = np.arange(times[0], times[-1], dt)
        env = np.interp(grid, times, np.array([s[1] for s in self._samples]))
        # A jump of the performer (a glitch, a restarted take) must not own the envelope.
        env = np.minimum(env, 3.0 * float(np.median(env)) + 1e-9)
        x = env - env.mean()
        energy = float(np.dot(x, x))
        if energy <= 1e-12:
            return None
        # Autocorrelation at every lag up to the window's half (by FFT: it runs in the
        # engine's thread, every MOTION_EVERY seconds).
        lags = np.arange(1, len(x) // 2)
        if lags.size < 8:
            return None
        nfft = 1 << (2 * len(x) - 1).bit_length()
        spectrum = np.fft.rfft(x, nfft)
        full = np.fft.irfft(spectrum * np.conj(spectrum), nfft)[: len(x) // 2]
        ac = full[1:] / (len(x) - lags) * len(x) / energy
        # A period scores the autocorrelation at it and its multiples (so the estimate is as
        # fine as the longest multiple's lag), weighted towards the prior tempo.
        centre, octaves = MOTION_PRIOR
        periods = np.linspace(60.0 / MOTION_TEMPI[1], 60.0 / MOTION_TEMPI[0], 1200)
        multiples = [m for m in (1, 2, 3, 4) if m * periods[-1] / dt < lags[-1]] or [1]
        score = sum(np.interp(m * periods / dt, lags, ac) for m in multiples) / len(multiples)
        prior = np.exp(-0.5 * (np.log2(periods / (60.0 / centre)) / octaves) ** 2)
        weighted = score * prior
        i = int(np.argmax(weighted))
        if self._estimate is not None:
            # Tracking: stay with the tempo held so far while it scores nearly as well (a
            # move with faster arms must not flip the clock to another tempo for a moment).
            near = np.abs(periods / self._estimate[0] - 1.0) <= 0.04
            j = int(np.argmax(np.where(near, weighted, -np.inf)))
            if near.any() and weighted[j] >= 0.8 * weighted[i]:
                i = j
        period = float(periods[i])
        strength = float(np.interp(period / dt, lags, ac))
        # Beats on the envelope's minima: their mean phase on the beat grid.
        minima = [j for j in range(1, len(env) - 1) if env[j] < env[j - 1] and env[j] <= env[j + 1]]
        if not minima:
            return None
        at, depth = grid[minima], env.max() - env[minima]
        phase = float(np.angle(np.sum(depth * np.exp(2j * np.pi * at / period))))
        beat = (phase / (2 * np.pi)) * period  # a beat time, modulo the period
        return period, beat, float(np.clip(strength, 0.0, 1.0))

    def read(self, t: float) -> ClockState | None:
        if t - self._estimated_at >= MOTION_EVERY:
            self._estimated_at = t
            self._estimate = self._estimate_now()
        if self._estimate is None:
            return None
        period, beat, conf = self._estimate
        # The latest beat at or before t; the measure counts from the first beat locked on.
        last_beat = beat + math.floor((t - beat) / period) * period
        if self._anchor is None:
            self._anchor = last_beat
        beats_since = round((last_beat - self._anchor) / period)
        bpm = min(max(60.0 / period, TEMPO_RANGE[0]), TEMPO_RANGE[1])
        downbeat = last_beat - (beats_since % self.beats_per_measure) * period
        return clock_state(self.name, bpm, self.beats_per_measure, downbeat, t, conf)


class LinkClock(BeatClock):
    """Ableton Link (the ``aalink`` package): the tempo and phase of a Link session on the
    network (DJ software, a DAW), the measure as Link's quantum. Alone in its session the
    clock is not confident (the dancer keeps the recorded tempo) until a peer joins."""

    replayable = False  # it listens to the world: a show log keeps its readings

    name = "link"

    def __init__(self, beats_per_measure: int = 4, bpm: float = 120.0) -> None:
        import asyncio
        import warnings

        try:
            import aalink
        except ImportError:
            raise ClockError(
                "the Link clock needs aalink: pip install aalink (or duet[link])"
            ) from None
        self.beats_per_measure = check_meter(int(beats_per_measure))
        # aalink wants an event loop for its awaitables, which the clock never uses.
        self._loop = asyncio.new_event_loop()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self.link = aalink.Link(_check_bpm(float(bpm)), self._loop)
        self.link.quantum = self.beats_per_measure
        self.link.enabled = True

    @property
    def peers(self) -> int:
        """Other Link peers in the session."""
        return int(self.link.num_peers)

    def read(self, t: float) -> ClockState:
        bpm = min(max(float(self.link.tempo), TEMPO_RANGE[0]), TEMPO_RANGE[1])
        phase = float(self.link.phase) / self.beats_per_measure
        measure = self.beats_per_measure * 60.0 / bpm
        conf = 1.0 if self.peers > 0 else 0.0
        return clock_state(self.name, bpm, self.beats_per_measure, t - phase * measure, t, conf)

    def cue(self, t: float) -> None:
        """Put Link's downbeat on now (for every peer in the session)."""
        self.link.force_beat(0.0)

    def close(self) -> None:
        """Leave the session."""
        self.link.enabled = False
        self._loop.close()


def _meter_suffix(rest: str) -> tuple[str, int]:
    """``WHAT[:BEATS]`` split into ``WHAT`` and the beats (4 when not given)."""
    head, sep, tail = rest.rpartition(":")
    if sep and tail.isdigit():
        return head, int(tail)
    return rest, 4


def parse_clock(spec: str) -> BeatClock:
    """A clock from its command-line form: ``fixed:BPM[/BEATS]``, ``tap[:BEATS]``,
    ``performer[:BEATS]``, ``audio[:FILE.wav][:BEATS]`` (the embedded track without a
    file), ``live[:DEVICE][:BEATS]`` (a sound card's input, by name or number) or
    ``link[:BEATS]``."""
    kind, _, rest = spec.strip().partition(":")
    try:
        if kind == "fixed":
            bpm, _, beats = rest.partition("/")
            if not bpm:
                raise ClockError("give the tempo, as in fixed:126 or fixed:126/3")
            return FixedClock(float(bpm), int(beats) if beats else 4)
        if kind == "tap":
            return TapClock(int(rest) if rest else 4)
        if kind == "performer":
            return PerformerClock(int(rest) if rest else 4)
        if kind == "link":
            return LinkClock(int(rest) if rest else 4)
        if kind == "audio":
            from pyengine.music.audio import AudioFileClock, default_track

            path, meter = _meter_suffix(rest) if rest else ("", 4)
            return AudioFileClock(path or default_track(), meter)
        if kind == "live":
            from pyengine.music.audio import LiveAudioClock

            device, meter = _meter_suffix(rest) if rest else ("", 4)
            which: str | int | None = int(device) if device.isdigit() else (device or None)
            return LiveAudioClock(which, meter)
    except ValueError as e:
        raise ClockError(f"clock {spec!r}: {e}") from None
    raise ClockError(f"clock {spec!r}: choose one of {', '.join(CLOCK_SOURCES)}")


__all__ = [
    "CLOCK_SOURCES",
    "BeatClock",
    "ClockError",
    "ClockState",
    "FixedClock",
    "LinkClock",
    "PerformerClock",
    "TapClock",
    "parse_clock",
]
