"""The music heard (issue 14): WAV files read exactly, the beat tracker on generated drum
tracks whose beats are known (steady from 90 to 150 BPM, and drifting by 4% over a minute),
the live input fed without a device, offline tracking of the audio beside a take checked
against its claps, Ableton Link with a second peer in this process."""

from __future__ import annotations

import sys
import time
import wave
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

import pyengine
from pyengine.cli import main
from pyengine.music.audio import (
    AudioFileClock,
    BeatTracker,
    LiveAudioClock,
    default_track,
    fit_beats,
    read_wav,
    track_file,
    write_wav,
)
from pyengine.music.clock import ClockError, LinkClock, parse_clock
from tests.conftest import music

if TYPE_CHECKING:
    from pathlib import Path

RATE = 16000


def drums(tmp_path: Path, bpm: float, seconds: float, **kw: Any) -> tuple[Path, Any, Any]:
    samples, beats, downbeats = music.drum_track(bpm, seconds, RATE, **kw)
    path = tmp_path / f"drums-{bpm:g}.wav"
    write_wav(path, samples, RATE)
    return path, beats, downbeats


def readings(clock: Any, seconds: float, dt: float = 0.01) -> list[Any]:
    """The clock read at every tick, as the engine reads it."""
    return [clock.read(i * dt) for i in range(round(seconds / dt))]


def test_wav_files_are_read_exactly_and_bad_ones_named(tmp_path: Path) -> None:
    x = np.array([0.0, 0.5, -0.5, 1.0, -1.0, 0.25])
    for width, scale in ((2, 32767), (3, 8388607), (4, 2147483647)):
        path = tmp_path / f"w{width}.wav"
        ints = np.round(x * scale).astype(np.int64)
        raw = b"".join(int(v).to_bytes(width, "little", signed=True) for v in ints)
        with wave.open(str(path), "wb") as w:
            w.setnchannels(2)  # both channels the same: the mix is the signal
            w.setsampwidth(width)
            w.setframerate(8000)
            w.writeframes(b"".join(raw[i * width : (i + 1) * width] * 2 for i in range(len(x))))
        got, rate = read_wav(path)
        assert rate == 8000
        np.testing.assert_allclose(got, x, atol=1.0 / scale)
    with pytest.raises(ClockError, match="no such file"):
        read_wav(tmp_path / "none.wav")
    (tmp_path / "text.wav").write_text("not audio")
    with pytest.raises(ClockError, match=r"text\.wav: not a PCM WAV file"):
        read_wav(tmp_path / "text.wav")
    with pytest.raises(ClockError, match="sample rate of 100 Hz"):
        BeatTracker(100)


def test_beats_are_fitted_by_least_squares() -> None:
    # Beats 2, 3, 5 (4 missed) on a 0.5 s grid from 1.0 s, one 10 ms late: the exact line
    # through the others, the late one's residual weighed.
    k = np.array([2, 3, 5, 6])
    t = 1.0 + 0.5 * k
    fit = fit_beats(k, t)
    assert fit.period == pytest.approx(0.5, abs=1e-12)
    assert fit.origin == pytest.approx(1.0, abs=1e-12)
    assert fit.residual == pytest.approx(0.0, abs=1e-12)
    t[1] += 0.01
    assert 0.0 < fit_beats(k, t).residual < 0.01


@pytest.mark.parametrize("bpm", [90.0, 120.0, 150.0])
def test_the_tracker_finds_tempo_and_downbeats_of_steady_drums(tmp_path: Path, bpm: float) -> None:
    path, beats, downbeats = drums(tmp_path, bpm, 40.0, first_downbeat=0.37)
    clock = AudioFileClock(path, loop=False)
    states = readings(clock, 40.0)
    late = [s for s in states if s is not None and s.time >= 8.0]
    assert len(late) == 3200, "confident from 8 s on"
    bpms = np.array([s.bpm for s in late])
    assert np.abs(bpms / bpm - 1.0).max() < 0.01
    # The clock's downbeat is a true downbeat (the accented beat, not another).
    err = np.array(
        [s.downbeat - downbeats[np.argmin(np.abs(downbeats - s.downbeat))] for s in late]
    )
    assert np.median(np.abs(err)) < 0.01
    assert np.percentile(np.abs(err), 95) < 0.02
    assert min(s.confidence for s in late) > 0.5
    # Beats are known at once: the clock's latest beat passes each true beat within a tick.
    delays = []
    for b in beats[(beats > 10.0) & (beats < 39.0)]:
        first = next(
            s.time
            for s in late
            if abs(s.downbeat + np.floor(s.beat) * 60.0 / s.bpm - b) < 0.02 and s.time >= b - 0.02
        )
        delays.append(first - b)
    assert np.median(delays) < 0.03
    # Loudness and onsets of a drum track: loud, several hits a second.
    assert -40.0 < late[-1].loudness < 0.0
    assert late[-1].onset_rate > 1.0


def test_the_tracker_follows_a_drifting_tempo(tmp_path: Path) -> None:
    path, _, downbeats = drums(tmp_path, 120.0, 60.0, drift=0.04)
    states = readings(AudioFileClock(path, loop=False), 60.0)
    late = [s for s in states if s is not None and s.time >= 10.0]
    # The true tempo at t: 120 (1 + 0.04 t / 60).
    want = np.array([120.0 * (1 + 0.04 * s.time / 60.0) for s in late])
    got = np.array([s.bpm for s in late])
    assert np.median(np.abs(got / want - 1.0)) < 0.005
    err = np.array(
        [s.downbeat - downbeats[np.argmin(np.abs(downbeats - s.downbeat))] for s in late]
    )
    assert np.median(np.abs(err)) < 0.02


def test_a_file_clock_loops_and_a_cue_restarts_it(tmp_path: Path) -> None:
    # The embedded track: 8 measures at 109.09 BPM, its first downbeat after a beat's pickup.
    clock = AudioFileClock(default_track())
    states = readings(clock, 40.0)
    beat = 0.55
    after_loop = [s for s in states if s is not None and s.time > 25.0]
    assert all(abs(s.bpm - 60.0 / beat) < 0.5 for s in after_loop)
    phase_err = [((s.downbeat - beat) / (4 * beat) + 0.5) % 1.0 - 0.5 for s in after_loop]
    assert np.abs(phase_err).max() * 4 * beat < 0.02
    clock.cue(100.0)
    assert clock.read(100.5) is None  # heard afresh: no tempo yet
    assert parse_clock("audio").path == default_track()
    assert parse_clock(f"audio:{default_track()}:3").tracker.beats_per_measure == 3


def test_repeated_or_backward_beat_reports_are_ignored() -> None:
    # A tracker that reports one beat twice, or a time before the last, must not divide by
    # a zero interval or count a beat.
    tracker = BeatTracker(RATE)
    for t in (1.0, 1.0, 1.5, 1.5, 2.0, 1.9, 2.5, 3.0):
        tracker._beat(t)
    assert [t for _, t in tracker._raw] == [1.0, 1.5, 2.0, 2.5, 3.0]
    assert tracker.fit is not None
    assert tracker.fit.period == pytest.approx(0.5)


def test_silence_has_no_tempo_and_an_ending_track_loses_confidence(tmp_path: Path) -> None:
    silent = tmp_path / "silence.wav"
    write_wav(silent, np.zeros(RATE * 5), RATE)
    assert all(s is None for s in readings(AudioFileClock(silent), 5.0))
    path, _, _ = drums(tmp_path, 120.0, 12.0)
    states = readings(AudioFileClock(path, loop=False), 20.0)
    assert states[1100] is not None
    assert states[1100].confidence > 0.5
    assert states[-1] is None or states[-1].confidence == 0.0


def test_live_input_is_tracked_from_blocks_on_the_engine_clock(tmp_path: Path) -> None:
    samples, _, downbeats = music.drum_track(120.0, 20.0, RATE, first_downbeat=0.25)
    clock = LiveAudioClock(start=False)
    clock.begin(RATE)
    # Blocks of 512 samples arrive 12 ms after their last sample; the engine reads every
    # 10 ms, its clock 3 s ahead of the stream's.
    block, lag, offset = 512, 0.012, 3.0
    arrivals = [
        ((i + block) / RATE + lag, samples[i : i + block]) for i in range(0, len(samples), block)
    ]
    states = []
    for tick in range(2000):
        t = tick * 0.01
        while arrivals and arrivals[0][0] <= t:
            clock.push(arrivals.pop(0)[1])
        states.append(clock.read(t + offset))
    late = [s for s in states[1200:] if s is not None]
    assert len(late) == 800
    truth = downbeats + offset
    err = np.array([s.downbeat - truth[np.argmin(np.abs(truth - s.downbeat))] for s in late])
    # The mapping is the least delay seen: at most the block's own length late.
    assert np.median(np.abs(err - 0.0)) < block / RATE + 0.02


def test_a_live_clock_without_portaudio_or_device_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    with pytest.raises(ClockError, match="sounddevice and PortAudio"):
        LiveAudioClock()
    with pytest.raises(ClockError, match="sounddevice and PortAudio"):
        parse_clock("live:2")


def test_the_audio_clock_without_aubio_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "aubio", None)
    with pytest.raises(ClockError, match="pip install aubio-ledfx"):
        parse_clock("audio")


def test_offline_tracking_of_a_takes_audio_agrees_with_its_claps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    found = track_file(default_track())
    assert found is not None
    assert found.bpm == pytest.approx(1200 / 11, rel=0.005)
    assert found.first_downbeat == pytest.approx(0.55, abs=0.02)
    folder = default_track().parent
    db = pyengine.Database.from_manifest(folder / "manifest.toml")
    beats = {b.clip: b for b in db.detect_beats()}
    walk = beats["clap_and_walk"]
    assert walk.audio is not None
    assert walk.disagreement() is None
    assert beats["clap_and_bounce"].audio is None
    # The clapped take beside a track at another tempo: reported, the claps kept.
    take = tmp_path / "clap.bvh"
    take.write_bytes((folder / "clap_and_walk.bvh").read_bytes())
    path, _, _ = drums(tmp_path, 118.0, 16.0, first_downbeat=0.3)
    path.rename(tmp_path / "clap.wav")
    out = tmp_path / "out.toml"
    assert main(["database", str(take), "--detect-beats", "--write-manifest", str(out)]) == 0
    text = capsys.readouterr().out
    assert "clap.wav: 118.0" in text
    assert "DISAGREE: the audio's tempo is 118.0" in text
    written = out.read_text()
    assert "# claps and audio disagree" in written
    assert "bpm = 109.091" in written


def _peer(bpm: float, loop: Any) -> Any:
    import warnings

    import aalink

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return aalink.Link(bpm, loop)


def test_a_link_clock_follows_a_second_peer() -> None:
    import asyncio

    clock = parse_clock("link:3")
    assert isinstance(clock, LinkClock)
    loop = asyncio.new_event_loop()
    try:
        assert clock.read(0.0).confidence == 0.0  # alone: not sure of anything
        peer = _peer(120.0, loop)
        peer.quantum = 3
        peer.enabled = True
        deadline = time.monotonic() + 5.0
        while clock.peers == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if clock.peers == 0:
            pytest.skip("no Link peer seen in 5 s: this network forbids Link's multicast")
        # A joining peer takes the session's tempo; then the DJ sets one.
        peer.tempo = 97.0
        time.sleep(0.3)
        s = clock.read(12.0)
        assert s.bpm == pytest.approx(97.0, abs=0.01)
        assert s.confidence == 1.0
        assert s.beats_per_measure == 3
        # The measure phase is the peer's phase in its quantum of 3 beats.
        assert s.phase * 3 == pytest.approx(peer.phase, abs=0.05)
        assert s.time == 12.0
        peer.tempo = 131.0
        time.sleep(0.3)
        assert clock.read(13.0).bpm == pytest.approx(131.0, abs=0.01)
        peer.enabled = False
    finally:
        clock.close()
        loop.close()


def test_an_hour_of_music_is_streamed_not_loaded(tmp_path: Path) -> None:
    import tracemalloc

    # An hour of 44.1 kHz stereo (635 MB): the header, then a sparse file of silence with a
    # measure of drums at its start, so nothing is written to disk but the drums.
    path = tmp_path / "hour.wav"
    rate, frames = 44100, 44100 * 3600
    drums_at_start, _, _ = music.drum_track(120.0, 8.0, rate)
    pcm = np.round(np.clip(drums_at_start, -1, 1) * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.setnframes(frames)
        w.writeframes(np.repeat(pcm, 2).tobytes())
        w._datawritten = frames * 4  # type: ignore[attr-defined]  # the header says an hour
    with path.open("r+b") as f:
        f.truncate(44 + frames * 4)
    tracemalloc.start()
    try:
        clock = AudioFileClock(path)
        states = readings(clock, 8.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 32 << 20  # it read the whole file: 3.2 GB
    heard = [s for s in states if s is not None]
    assert heard, "no tempo from the drums at the start"
    assert heard[-1].bpm == pytest.approx(120.0, abs=1.0)


def test_a_file_cut_under_a_playing_clock_stops_the_music_not_the_show(tmp_path: Path) -> None:
    path, _, _ = drums(tmp_path, 120.0, 6.0)
    clock = AudioFileClock(path)
    readings(clock, 3.0)
    path.write_bytes(path.read_bytes()[:40])  # truncated in place, header and all
    later = [clock.read(3.0 + i * 0.01) for i in range(500)]  # raises nothing
    assert len(later) == 500
