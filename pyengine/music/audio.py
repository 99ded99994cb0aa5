"""The music heard: beats, tempo, downbeats, loudness and onsets of audio, on the engine's
clock. One tracker (`BeatTracker`) serves every use, so a rehearsal on a file behaves as the
show on a sound card:

- ``audio:FILE.wav`` (`AudioFileClock`): a WAV file heard as if it played from the show's
  start (looping), read as far as the engine's time; ``audio`` alone plays the embedded
  default track. Tests and rehearsals run without a device.
- ``live[:DEVICE]`` (`LiveAudioClock`): a sound card's input through ``sounddevice``.
- `track_file`: a whole file offline, for a take's tempo and downbeat (`Database`).

Beats come from aubio's real-time tracker (the maintained ``aubio-ledfx`` build), which
predicts each beat and reports it within a few milliseconds. The clock's tempo and phase
are a least-squares line through the recent beats (the latest weigh most, so a drifting
tempo is followed); the downbeat is the beat of the measure that is loudest on average (a
band's accent on the one). Loudness and onset density describe the music's energy for
modes (`ClockState.loudness`, `ClockState.onset_rate`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import threading
import wave
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pyengine.music.clock import TEMPO_RANGE, BeatClock, ClockError, check_meter, clock_state

if TYPE_CHECKING:
    import numpy.typing as npt

    from pyengine.records import ClockState

HOP_SECONDS = 128 / 22050
"""Seconds per tracker step (128 samples at 22.05 kHz, about 6 ms: the beat times' grain).
The tracker's hop in samples follows the sample rate, so its tempo range (seconds) does not."""
FIT_BEATS = 16
"""Beats the tempo and phase are fitted to."""
FIT_HALF_LIFE = 6.0
"""Beats over which a beat's weight in the fit halves (the older, the less it counts)."""
MIN_BEATS = 4
"""Beats heard before the clock gives a tempo."""
ACCENT_BEATS = 64
"""Beats over which each beat of the measure's loudness is averaged to find the downbeat."""
PULSE_RANGE = (70.0, 160.0)
"""Beats per minute of the pulse: a tracker faster than this is taken to follow eighth notes
(a drummer's hi-hat doubles the tempo it hears) and the louder half of its beats is the
pulse; one slower, half notes, and the points halfway between its beats join them."""
ACCENT_SWITCH = 1.15
"""How much louder another beat of the measure must be to become the downbeat."""
ACCENT_SURE = 1.5
"""How much louder than every other beat the downbeat must be for full confidence."""
RAW_BEATS = 64
"""The tracker's beats kept (for the tempo's median interval and the downbeat's loudness)."""
LOUDNESS_WINDOW = 0.5
"""Seconds the loudness (RMS, dBFS) is measured over."""
ONSET_WINDOW = 2.0
"""Seconds the onset density is counted over."""
SILENCE_DB = -70.0
"""The loudness of silence, dBFS (the floor of `ClockState.loudness`)."""
LIVE_BLOCKS = 4096
"""Input blocks the live clock queues between two readings at most (tens of seconds)."""
QUIET_DB = -60.0
"""Below this loudness the clock has no confidence; 10 dB above it, all it has."""


def _aubio() -> Any:
    try:
        import aubio
    except ImportError:
        raise ClockError(
            "the audio clock needs aubio: pip install aubio-ledfx (or duet[audio])"
        ) from None
    return aubio


MIN_CLOCK_SECONDS = 2.0
"""The shortest WAV file a clock plays: a beat or two at the slowest tempo it hears."""


class WavStream:
    """A PCM WAV file read a block at a time, mixed to mono float32 in -1..1: a clock plays
    an hour of music in the memory of a block (reading it whole took 3.2 GB and 21 s). The
    file is opened for each block and closed again, so a clock holds no open file."""

    BLOCK = 1 << 16
    """Frames read from the file at once (a second or so)."""

    def __init__(self, path: str | Path) -> None:
        self.path = p = Path(path)
        if p.exists() and not p.is_file():
            # A FIFO or a device would block the show's start waiting for a writer.
            raise ClockError(f"{p}: not a regular file")
        with self._open() as w:
            self.channels, self.width = w.getnchannels(), w.getsampwidth()
            self.rate = w.getframerate()
            self.frames = w.getnframes()
            """Frames the header promises (a truncated file holds fewer: `read` ends early)."""
        if self.width not in (1, 2, 3, 4):
            raise ClockError(f"{p}: {8 * self.width}-bit samples are not supported")
        if self.rate <= 0 or self.channels <= 0:
            raise ClockError(f"{p}: {self.channels} channels at {self.rate} Hz")
        self._at = 0  # the file's next frame to read
        self._buf = np.zeros(0, np.float32)

    def _open(self) -> wave.Wave_read:
        try:
            return wave.open(str(self.path), "rb")
        except FileNotFoundError:
            raise ClockError(f"{self.path}: no such file") from None
        except (wave.Error, EOFError, OSError) as e:
            raise ClockError(f"{self.path}: not a PCM WAV file ({e})") from None

    def read(self, n: int) -> npt.NDArray[np.float32]:
        """Up to ``n`` more frames (fewer at the end of the file)."""
        if len(self._buf) == 0 and n > 0:
            try:
                with self._open() as w:
                    if self._at < w.getnframes():
                        w.setpos(self._at)
                        self._buf = self._mono(w.readframes(max(n, self.BLOCK)))
            except (wave.Error, EOFError, OSError) as e:
                raise ClockError(f"{self.path}: cannot read its samples ({e})") from None
            self._at += len(self._buf)
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def rewind(self) -> None:
        self._at = 0
        self._buf = np.zeros(0, np.float32)

    def _mono(self, raw: bytes) -> npt.NDArray[np.float32]:
        width, channels = self.width, self.channels
        raw = raw[: len(raw) - len(raw) % (width * channels)]
        if width == 1:
            data = (np.frombuffer(raw, np.uint8).astype(np.float32) - 128.0) / 128.0
        elif width == 2:
            data = np.frombuffer(raw, "<i2").astype(np.float32) / 32768.0
        elif width == 3:
            b = np.frombuffer(raw, np.uint8).reshape(-1, 3).astype(np.int32)
            v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
            data = (np.where(v >= 1 << 23, v - (1 << 24), v) / float(1 << 23)).astype(np.float32)
        else:
            data = np.frombuffer(raw, "<i4").astype(np.float32) / float(1 << 31)
        if channels > 1:
            data = data.reshape(-1, channels).mean(axis=1, dtype=np.float32)
        return np.ascontiguousarray(data, dtype=np.float32)


def read_wav(path: str | Path) -> tuple[npt.NDArray[np.float32], int]:
    """The samples of a PCM WAV file, mixed to mono, as float32 in -1..1, and its rate."""
    stream = WavStream(path)
    mono = stream.read(stream.frames)
    if len(mono) == 0:
        raise ClockError(f"{stream.path}: the file holds no samples")
    return mono, stream.rate


def write_wav(path: str | Path, samples: npt.ArrayLike, rate: int) -> None:
    """Write mono float samples (-1..1) as a 16-bit PCM WAV file."""
    x = np.clip(np.asarray(samples, dtype=np.float64), -1.0, 1.0)
    pcm = np.round(x * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(rate))
        w.writeframes(pcm.tobytes())


@dataclass(frozen=True)
class BeatFit:
    """Tempo and phase from the recent beats: beat ``k`` (counted since the tracker began)
    falls at ``origin + k * period`` seconds of the tracker's time."""

    period: float
    origin: float
    residual: float
    """RMS of the beats' distance to the line, seconds."""
    beats: int
    """Beats the line was fitted to."""


def fit_beats(indices: npt.ArrayLike, times: npt.ArrayLike) -> BeatFit:
    """The weighted least-squares line through beats (index, time): the latest beat weighs
    most, each `FIT_HALF_LIFE` beats back half as much."""
    k = np.asarray(indices, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    w = 0.5 ** ((k[-1] - k) / FIT_HALF_LIFE)
    # Centred on the latest beat, so the origin is where the line says that beat is.
    x = k - k[-1]
    sw, sx, st = w.sum(), (w * x).sum(), (w * t).sum()
    sxx, sxt = (w * x * x).sum(), (w * x * t).sum()
    det = sw * sxx - sx * sx
    if det <= 1e-12:
        raise ValueError("the beats fitted must span at least two indices")
    period = (sw * sxt - sx * st) / det
    at_last = (st - period * sx) / sw
    resid = t - (at_last + period * x)
    return BeatFit(
        period=float(period),
        origin=float(at_last - period * k[-1]),
        residual=float(math.sqrt(float((w * resid * resid).sum() / sw))),
        beats=len(k),
    )


class BeatTracker:
    """Beats, tempo, downbeat, loudness and onsets of a stream of mono samples (see the
    module's docstring). Times are the stream's own seconds: sample ``n`` is at
    ``n / samplerate``."""

    def __init__(
        self, samplerate: int, beats_per_measure: int = 4, keep_beats: bool = False
    ) -> None:
        if not 4000 <= samplerate <= 384000:
            raise ClockError(f"a sample rate of {samplerate} Hz is outside 4 to 384 kHz")
        aubio = _aubio()
        self.samplerate = int(samplerate)
        self.beats_per_measure = check_meter(int(beats_per_measure))
        self.hop = hop = max(16, round(HOP_SECONDS * self.samplerate))
        # The analysis window: the power of two of about five and a half hops.
        window = 1 << math.ceil(math.log2(5.5 * hop))
        self._tempo = aubio.tempo("default", window, hop, self.samplerate)
        self._onset = aubio.onset("default", window, hop, self.samplerate)
        self._pending = np.zeros(0, dtype=np.float32)
        self.samples = 0
        """Samples consumed so far."""
        # The tracker's beats (index, time), a beat that did not fit them, the pulse fitted
        # (the beats folded into the tempo range) and the loudness heard at beat times.
        self._raw: deque[tuple[int, float]] = deque(maxlen=RAW_BEATS)
        self._odd: float | None = None
        self._pulse: list[tuple[int, float]] = []
        self._fit: BeatFit | None = None
        self._octave = 0
        self._levels: dict[float, float] = {}
        self._downbeat: int | None = None
        self._accent_contrast = 0.0
        # Energy per hop over the last second: (time of the hop's end, mean square).
        self._energy: deque[tuple[float, float]] = deque()
        self._onsets: deque[float] = deque()
        self.beat_times: list[float] | None = [] if keep_beats else None
        """With ``keep_beats``: every beat the tracker reported, in the stream's seconds."""

    @property
    def time(self) -> float:
        """The stream's seconds consumed."""
        return self.samples / self.samplerate

    @property
    def heard(self) -> int:
        """Samples fed so far (the consumed ones and those waiting for a whole hop)."""
        return self.samples + len(self._pending)

    def feed(self, samples: npt.ArrayLike) -> None:
        """Consume the next samples of the stream (any length)."""
        x = np.asarray(samples, dtype=np.float32).reshape(-1)
        if not np.isfinite(x).all():
            x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
        buf = np.concatenate([self._pending, x]) if len(self._pending) else x
        hop = self.hop
        n = len(buf) // hop * hop
        for i in range(0, n, hop):
            self._hop(np.ascontiguousarray(buf[i : i + hop]))
        self._pending = buf[n:].copy()

    def _hop(self, hop: npt.NDArray[np.float32]) -> None:
        self.samples += len(hop)
        now = self.time
        self._energy.append((now, float(np.dot(hop, hop)) / len(hop)))
        while self._energy and self._energy[0][0] < now - 1.0:
            self._energy.popleft()
        if self._onset(hop)[0]:
            self._onsets.append(float(self._onset.get_last_s()))
        while self._onsets and self._onsets[0] < now - ONSET_WINDOW:
            self._onsets.popleft()
        if self._tempo(hop)[0]:
            self._beat(float(self._tempo.get_last_s()))
        self._weigh_beats(now)

    def _beat(self, t: float) -> None:
        if self.beat_times is not None:
            self.beat_times.append(t)
        if not self._raw:
            self._raw.append((0, t))
            return
        k0, t0 = self._raw[-1]
        if t - t0 < 0.05:
            return  # the same beat reported again (or out of order): no interval to read
        period = self._raw_period() or (t - t0)
        steps = (t - t0) / period
        n = round(steps)
        if n > 8:
            # A long silence: the music may have started afresh.
            self._restart([(0, t)])
            return
        if n < 1 or abs(steps - n) > 0.25:
            # Off the tracker's own grid: a stray beat, or its tempo jumped (it often starts
            # on half or double the tempo). Two in a row are a new grid.
            if self._odd is not None and t - self._odd > 0.1:
                self._restart([(0, self._odd), (1, t)])
            else:
                self._odd = t
            return
        # A beat the tracker missed still counts: the index follows the time.
        self._odd = None
        self._raw.append((k0 + n, t))
        self._refit()

    def _restart(self, beats: list[tuple[int, float]]) -> None:
        self._raw.clear()
        self._raw.extend(beats)
        self._odd = None
        self._downbeat = None
        self._refit()

    def _raw_period(self) -> float | None:
        """The tracker's own beat period: the median interval per index step."""
        if len(self._raw) < 2:
            return None
        raw = list(self._raw)
        steps = [(b[1] - a[1]) / (b[0] - a[0]) for a, b in itertools.pairwise(raw)]
        return float(np.median(steps))

    def _refit(self) -> None:
        """The pulse: the tracker's beats folded into `PULSE_RANGE` (the louder half of
        them above it: its beats are on every eighth note; with the points halfway between
        them below it), and its line."""
        raw = self._raw_period()
        beats = list(self._raw)
        lo, hi = PULSE_RANGE
        self._octave = 0
        if raw is not None and 60.0 / raw > hi:
            self._octave = 1
            loud, count = [0.0, 0.0], [0, 0]
            for k, t in beats:
                level = self._levels.get(t)
                if level is not None:
                    loud[k % 2] += level
                    count[k % 2] += 1
            # The louder on average, or the only one heard.
            mean = [loud[i] / count[i] if count[i] else -1.0 for i in (0, 1)]
            if not any(count):
                mean = [float(sum(1 for k, _ in beats if k % 2 == i)) for i in (0, 1)]
            parity = int(mean[1] > mean[0])
            beats = [(k // 2, t) for k, t in beats if k % 2 == parity]
        elif raw is not None and 60.0 / raw < lo:
            self._octave = -1
            doubled = []
            for (ka, ta), (kb, tb) in itertools.pairwise(beats):
                doubled.append((2 * ka, ta))
                if kb == ka + 1:
                    doubled.append((2 * ka + 1, 0.5 * (ta + tb)))
            beats = [*doubled, (2 * beats[-1][0], beats[-1][1])]
        self._pulse = beats
        fitted = beats[-FIT_BEATS:]
        if len({k for k, _ in fitted}) >= 3:
            ks, ts = zip(*fitted, strict=True)
            self._fit = fit_beats(ks, ts)
        else:
            self._fit = None

    def _weigh_beats(self, now: float) -> None:
        # A beat's loudness is the strongest hop from just before it to 50 ms after: wait
        # until that much of the stream has been heard (the energy kept is the last second).
        times = {t for _, t in self._raw} | {t for _, t in self._pulse}
        fresh = [t for t in times if t not in self._levels and now - 1.0 < t <= now - 0.05]
        if not fresh:
            return
        for t in fresh:
            self._levels[t] = max(
                (e for at, e in self._energy if t - 0.02 <= at <= t + 0.05), default=0.0
            )
        for t in [t for t in self._levels if t < now - 120.0]:
            del self._levels[t]
        self._refit()
        # The downbeat: the beat of the measure loudest on average over the pulse heard.
        beats = self.beats_per_measure
        sums, counts = np.zeros(beats), np.zeros(beats)
        for k, t in self._pulse[-ACCENT_BEATS:]:
            level = self._levels.get(t)
            if level is not None:
                sums[k % beats] += level
                counts[k % beats] += 1
        if not counts.all():
            return
        accent = sums / counts
        best = int(np.argmax(accent))
        if self._downbeat is None or accent[best] > ACCENT_SWITCH * accent[self._downbeat]:
            self._downbeat = best
        others = np.delete(accent, self._downbeat)
        top = float(others.max()) if len(others) else 0.0
        self._accent_contrast = float(accent[self._downbeat] / top) if top > 0 else 2.0

    @property
    def fit(self) -> BeatFit | None:
        """The current tempo line, once there are three beats."""
        return self._fit

    def loudness(self) -> float:
        """RMS level over the last `LOUDNESS_WINDOW` seconds, dBFS (`SILENCE_DB` at least)."""
        now = self.time
        recent = [e for at, e in self._energy if at >= now - LOUDNESS_WINDOW]
        if not recent:
            return SILENCE_DB
        ms = sum(recent) / len(recent)
        return max(SILENCE_DB, 10.0 * math.log10(ms)) if ms > 0 else SILENCE_DB

    def onset_rate(self) -> float:
        """Onsets per second over the last `ONSET_WINDOW` seconds."""
        return len(self._onsets) / ONSET_WINDOW

    def state(self, name: str, t: float, offset: float) -> ClockState | None:
        """The clock at engine time ``t``, where engine time = stream time + ``offset``."""
        fit = self._fit
        if fit is None or len(self._pulse) < MIN_BEATS or self._downbeat is None:
            return None
        period = fit.period
        bpm = 60.0 / period
        down = self._downbeat
        # The line's downbeats: beat indices down, down + B, ...
        first = fit.origin + down * period + offset
        conf = min(1.0, len(self._pulse) / (2 * MIN_BEATS)) * max(
            0.0, 1.0 - fit.residual / (0.04 * period)
        )
        if self.beats_per_measure > 1:
            # Which beat is the one: sure when it is clearly the loudest (one and a half
            # times the next), not at all when every beat is as loud.
            conf *= min(1.0, max(0.0, (self._accent_contrast - 1.0) / (ACCENT_SURE - 1.0)))
        # Silence: the music has stopped (a tracker misses beats in music, not all of them).
        loud = self.loudness()
        conf *= min(1.0, max(0.0, (loud - QUIET_DB) / 10.0))
        lo, hi = TEMPO_RANGE
        if not lo <= bpm <= hi:
            return None  # a tempo outside the clock's range is no tempo
        state = clock_state(name, bpm, self.beats_per_measure, first, t, conf)
        return dataclasses.replace(state, loudness=loud, onset_rate=self.onset_rate())


class AudioFileClock(BeatClock):
    """A WAV file heard from the engine time of the first reading on, looping (see the
    module's docstring)."""

    name = "audio"

    def __init__(self, path: str | Path, beats_per_measure: int = 4, loop: bool = True) -> None:
        self.path = Path(path)
        self._stream = WavStream(self.path)
        self.samplerate = self._stream.rate
        # The header's length, checked against what is there (a truncated file holds less).
        first = self._stream.read(math.ceil(MIN_CLOCK_SECONDS * self.samplerate))
        if len(first) < MIN_CLOCK_SECONDS * self.samplerate:
            # No tempo is heard in less (and a loop of a few samples costs a Python loop each).
            raise ClockError(
                f"{self.path}: {len(first) / self.samplerate:.3g} s of audio; a clock "
                f"needs at least {MIN_CLOCK_SECONDS:g} s"
            )
        self._stream.rewind()
        self.loop = loop
        self._ended = False
        self.tracker = BeatTracker(self.samplerate, beats_per_measure)
        self.start: float | None = None
        """Engine seconds at which the file began playing."""

    def cue(self, t: float) -> None:
        """Start the file afresh at ``t``."""
        self.tracker = BeatTracker(self.samplerate, self.tracker.beats_per_measure)
        self._stream.rewind()
        self._ended = False
        self.start = float(t)

    def _catch_up(self, t: float) -> None:
        if self.start is None:
            self.start = float(t)
        due = round((t - self.start) * self.samplerate) - self.tracker.heard
        rewound = False
        while due > 0:
            chunk = np.zeros(0, np.float32)
            if not self._ended:
                # The file changed under the show: the music stops, the show goes on.
                with contextlib.suppress(ClockError):
                    chunk = self._stream.read(min(due, 1 << 16))
            if len(chunk) == 0:
                if self.loop and not rewound:
                    self._stream.rewind()
                    rewound = True  # twice with nothing to read: the file was cut
                    continue
                self._ended = True
                self.tracker.feed(np.zeros(due, dtype=np.float32))  # silence after the end
                return
            self.tracker.feed(chunk)
            due -= len(chunk)
            rewound = False

    def read(self, t: float) -> ClockState | None:
        self._catch_up(t)
        assert self.start is not None
        return self.tracker.state(self.name, t, self.start)


class LiveAudioClock(BeatClock):
    """A sound card's input, through ``sounddevice`` (PortAudio). The audio thread only
    queues blocks; the engine's thread tracks them when it reads the clock. The stream's
    time maps to the engine's by the least delay seen between a block's end and its
    reading (the sound card's and the computer's clocks drift apart slowly)."""

    replayable = False  # it listens to the world: a show log keeps its readings

    name = "live"

    def __init__(
        self, device: str | int | None = None, beats_per_measure: int = 4, start: bool = True
    ) -> None:
        self.device = device
        self.beats_per_measure = check_meter(int(beats_per_measure))
        # Bounded: a paused engine reads no clock, and the oldest audio is the least use.
        self._blocks: deque[npt.NDArray[np.float32]] = deque(maxlen=LIVE_BLOCKS)
        self._lock = threading.Lock()
        self._offset: float | None = None
        self._offset_at = 0.0
        self.tracker: BeatTracker | None = None
        self.stream: Any = None
        self.samplerate = 0
        if start:
            self._open()

    def _open(self) -> None:
        try:
            import sounddevice as sd
        except (ImportError, OSError) as e:
            raise ClockError(
                f"the live audio clock needs sounddevice and PortAudio ({e}): pip install "
                "sounddevice, and on Debian apt install libportaudio2"
            ) from None
        try:
            info = sd.query_devices(self.device, "input")
            rate = int(info["default_samplerate"])
            self.stream = sd.InputStream(
                device=self.device,
                channels=1,
                samplerate=rate,
                dtype="float32",
                callback=self._callback,
            )
            self.stream.start()
        except Exception as e:  # PortAudio reports a missing device in many ways
            which = "the default input" if self.device is None else f"input {self.device!r}"
            raise ClockError(f"cannot open {which} for the live audio clock: {e}") from None
        self.begin(rate)

    def begin(self, samplerate: int) -> None:
        """Start tracking a stream at ``samplerate`` (done by the constructor; a test feeds
        `push` itself)."""
        self.samplerate = int(samplerate)
        self.tracker = BeatTracker(self.samplerate, self.beats_per_measure)

    def _callback(self, indata: Any, frames: int, time: Any, status: Any) -> None:
        self.push(np.asarray(indata, dtype=np.float32)[:, 0])

    def push(self, block: npt.ArrayLike) -> None:
        """A block of input samples (the audio thread)."""
        with self._lock:
            self._blocks.append(np.array(block, dtype=np.float32).reshape(-1))

    def read(self, t: float) -> ClockState | None:
        tracker = self.tracker
        if tracker is None:
            return None
        with self._lock:
            blocks = list(self._blocks)
            self._blocks.clear()
        for b in blocks:
            tracker.feed(b)
        end = tracker.heard / self.samplerate
        if blocks:
            # Blocks reach us late, never early: the least delay is the mapping. It may
            # grow by 1 ms per second (the clocks' drift, far more than a crystal's).
            seen = t - end
            if self._offset is None or seen < self._offset:
                self._offset = seen
            else:
                self._offset = min(seen, self._offset + 1e-3 * max(0.0, t - self._offset_at))
            self._offset_at = t
        if self._offset is None:
            return None
        return tracker.state(self.name, t, self._offset)

    def close(self) -> None:
        """Stop the input stream."""
        if self.stream is not None:
            self.stream.stop()
            self.stream.close()
            self.stream = None


@dataclass(frozen=True)
class TrackedBeats:
    """What a whole file's beat tracking found (`track_file`)."""

    bpm: float
    beats: tuple[float, ...]
    """Every beat heard, seconds from the file's start."""
    first_downbeat: float
    """Seconds of the first downbeat (the loudest beat of the measure), 0 or more."""
    residual: float
    """RMS of the beats' distance to one steady tempo, seconds."""


def track_file(path: str | Path, beats_per_measure: int = 4) -> TrackedBeats | None:
    """Beat-track a WAV file offline: one steady tempo through all its beats (the first two
    seconds, while the tracker settles, left out; folded to the louder half above
    `PULSE_RANGE` as live), and its first downbeat, the beat of the measure loudest on
    average. None when it has too few beats."""
    samples, rate = read_wav(path)
    tracker = BeatTracker(rate, beats_per_measure, keep_beats=True)
    tracker.feed(samples)
    assert tracker.beat_times is not None
    times = np.array([b for b in tracker.beat_times if b >= 2.0])
    if len(times) < MIN_BEATS:
        return None
    # Index every beat on the median interval (a missed beat still counts).
    step = float(np.median(np.diff(times)))
    k = np.round((times - times[0]) / step).astype(int)
    keep = np.concatenate([[True], np.diff(k) > 0])
    k, times = k[keep], times[keep]
    levels = np.array([_level(samples, rate, float(b)) for b in times])
    if 60.0 / step > PULSE_RANGE[1]:
        parity = int(levels[k % 2 == 1].mean() > levels[k % 2 == 0].mean())
        pick = k % 2 == parity
        k, times, levels = k[pick] // 2, times[pick], levels[pick]
    if len(times) < MIN_BEATS:
        return None
    x = k - k.mean()
    period = float(np.dot(x, times - times.mean()) / np.dot(x, x))
    origin = float(times.mean() - period * k.mean())  # the time of beat index 0
    resid = times - (origin + period * k)
    cls = k % beats_per_measure
    means = [levels[cls == c].mean() if (cls == c).any() else 0.0 for c in range(beats_per_measure)]
    first = origin + int(np.argmax(means)) * period
    measure = beats_per_measure * period
    first -= math.floor(first / measure) * measure
    return TrackedBeats(
        bpm=60.0 / period,
        beats=tuple(float(b) for b in tracker.beat_times),
        first_downbeat=float(first),
        residual=float(np.sqrt(np.mean(resid**2))),
    )


def _level(samples: npt.NDArray[np.float32], rate: int, t: float) -> float:
    """The loudest hop's mean square from just before ``t`` to 50 ms after."""
    a, b = max(0, int((t - 0.02) * rate)), min(len(samples), int((t + 0.05) * rate))
    x = samples[a:b]
    hop = max(16, round(HOP_SECONDS * rate))
    if len(x) < hop:
        return float(np.mean(x * x)) if len(x) else 0.0
    hops = x[: len(x) // hop * hop].reshape(-1, hop)
    return float((hops * hops).mean(axis=1).max())


def default_track() -> Path:
    """The embedded default music track (generated by ``data/generate_default.py``)."""
    from pyengine.paths import default_data_dir

    return default_data_dir() / "music" / "clap_and_walk.wav"


__all__ = [
    "AudioFileClock",
    "BeatFit",
    "BeatTracker",
    "LiveAudioClock",
    "TrackedBeats",
    "default_track",
    "fit_beats",
    "read_wav",
    "track_file",
    "write_wav",
]
