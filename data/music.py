"""Generated music whose beats are known: a drum pattern with accented downbeats.

Used by ``generate_default.py`` for the embedded track, and by the tests and benchmarks for
tracks at any tempo (steady or drifting), so every beat-tracking figure is measured against
the true beat times. Deterministic: the same arguments give the same samples.
"""

from __future__ import annotations

import itertools
import math

import numpy as np


def beat_times(bpm: float, seconds: float, drift: float = 0.0, first: float = 0.0) -> np.ndarray:
    """Beat times from ``first`` to ``seconds``: the tempo starts at ``bpm`` and changes by
    the fraction ``drift`` linearly over ``seconds`` (the phase is the tempo's integral)."""
    # Beats elapsed at t: bpm/60 * (t + drift * t^2 / (2 seconds)); solve for each beat.
    a = bpm / 60.0 * drift / (2.0 * seconds)
    b = bpm / 60.0
    out = []
    k = 0
    while True:
        t = first + (k / b if a == 0.0 else (-b + math.sqrt(b * b + 4.0 * a * k)) / (2.0 * a))
        if t >= seconds:
            break
        out.append(t)
        k += 1
    return np.array(out)


def drum_track(
    bpm: float,
    seconds: float,
    rate: int = 16000,
    beats_per_measure: int = 4,
    drift: float = 0.0,
    first_downbeat: float = 0.0,
    seed: int = 0,
    sparse: bool = False,
    peak: float = 0.8,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(samples, beats, downbeats)``: a kick on the downbeat (accented) and on the middle
    beat of even meters, a snare on the other beats, a hi-hat on every eighth; beats and
    downbeats are seconds. Beats before ``first_downbeat`` are a pickup (snare and hats).
    ``sparse``: the kick on the downbeat alone (a quiet passage). ``peak``: the loudest
    sample."""
    rng = np.random.default_rng(seed)
    n = round(seconds * rate)
    out = np.zeros(n)
    period = 60.0 / bpm
    pickup = math.ceil(first_downbeat / period - 1e-9)
    beats = beat_times(bpm, seconds, drift, first_downbeat - pickup * period)
    index = np.arange(len(beats)) - pickup  # beat 0 is the first downbeat

    def place(at: float, sound: np.ndarray) -> None:
        s = round(at * rate)
        if 0 <= s < n:
            e = min(n, s + len(sound))
            out[s:e] += sound[: e - s]

    def kick(amp: float) -> np.ndarray:
        tt = np.arange(round(0.15 * rate)) / rate
        freq = 50.0 + 100.0 * np.exp(-tt * 30.0)
        return amp * np.sin(2 * np.pi * np.cumsum(freq) / rate) * np.exp(-tt * 18.0)

    def snare(amp: float) -> np.ndarray:
        tt = np.arange(round(0.12 * rate)) / rate
        noise = rng.standard_normal(len(tt))
        return amp * (0.7 * noise + 0.3 * np.sin(2 * np.pi * 190.0 * tt)) * np.exp(-tt * 30.0)

    def hat(amp: float) -> np.ndarray:
        tt = np.arange(round(0.04 * rate)) / rate
        noise = np.diff(rng.standard_normal(len(tt) + 1))
        return amp * noise * np.exp(-tt * 90.0)

    half = beats_per_measure // 2 if beats_per_measure % 2 == 0 else None
    for k, t in zip(index, beats, strict=True):
        pos = int(k) % beats_per_measure
        if pos == 0:
            place(t, kick(1.0))
        elif sparse:
            continue
        elif pos == half:
            place(t, kick(0.55))
        else:
            place(t, snare(0.45))
        place(t, hat(0.15))
    # The off-beat hats halfway between beats.
    if not sparse:
        for t0, t1 in itertools.pairwise(beats):
            place((t0 + t1) / 2.0, hat(0.1))
    out *= peak / np.abs(out).max()
    return out, beats[index >= 0], beats[(index >= 0) & (index % beats_per_measure == 0)]
