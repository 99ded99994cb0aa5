//! Phase lock: time-warped playback of a measure-synchronous graph, so that the dancer's
//! measure boundaries land on the live music's downbeats.
//!
//! Every edge of such a graph is one recorded measure. Each tick the lock compares where the
//! dancer is in its measure with where the music is in its own (the [`MusicReading`] the engine
//! last read from its beat clock, run forward at its tempo) and sets the playback rate: the
//! tempo ratio plus a correction that closes the phase error over [`LOCK_TIME`], held within
//! the band (default [`WARP_BAND`]) and smoothed over [`WARP_SMOOTHING`] so the rate never
//! jumps. The simulation then plays `rate` frames per tick and shows the pose between the two
//! latest frames. Without a confident clock the rate returns to 1: the recorded tempo.
//!
//! Only arithmetic (no `exp`, no trigonometry) decides the rate, so runs stay bit-identical
//! across machines.

use crate::error::CoreError;

/// The default playback-rate band: the rate stays within `1 ± WARP_BAND`.
pub const WARP_BAND: f64 = 0.12;
/// The widest band the lock accepts (beyond it a dance no longer looks like its recording).
pub const MAX_WARP_BAND: f64 = 0.5;
/// The clock confidence from which the lock follows the music (below it: recorded tempo).
pub const LOCK_CONFIDENCE: f64 = 0.5;
/// Seconds over which the lock closes a phase error (the error's time constant, when the
/// band allows it).
pub const LOCK_TIME: f64 = 1.0;
/// Seconds over which the rate follows what the lock asks for (a first-order smoothing).
pub const WARP_SMOOTHING: f64 = 0.25;

/// The live music as the beat clock last read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MusicReading {
    /// Seconds per measure.
    pub period: f64,
    /// Position within the measure at `time`, 0 (the downbeat) to 1.
    pub phase: f64,
    /// Simulation seconds of the reading.
    pub time: f64,
    /// 0 to 1: how sure the clock is.
    pub confidence: f64,
    /// The music's loudness, dBFS, when the clock hears audio.
    pub loudness: Option<f64>,
    /// The music's onsets per second, when the clock hears audio.
    pub onset_rate: Option<f64>,
}

/// The loudness (dBFS) heard as no energy, and as full energy.
pub const LOUDNESS_RANGE: (f64, f64) = (-50.0, -15.0);
/// Onsets per second heard as full energy.
pub const ONSETS_FULL: f64 = 5.0;

impl MusicReading {
    /// A reading, checked.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] naming the value that is not finite or out of range.
    pub fn new(
        period: f64,
        phase: f64,
        time: f64,
        confidence: f64,
    ) -> Result<MusicReading, CoreError> {
        let bad = |what: &str, v: f64, range: &str| {
            Err(CoreError::InvalidArgument(format!(
                "music {what} = {v} is not {range}"
            )))
        };
        if !(period.is_finite() && period > 0.0) {
            return bad("period", period, "a positive number of seconds");
        }
        if !(0.0..=1.0).contains(&phase) {
            return bad("phase", phase, "within 0 to 1");
        }
        if !time.is_finite() {
            return bad("time", time, "finite");
        }
        if !(0.0..=1.0).contains(&confidence) {
            return bad("confidence", confidence, "within 0 to 1");
        }
        Ok(MusicReading {
            period,
            phase,
            time,
            confidence,
            loudness: None,
            onset_rate: None,
        })
    }

    /// The reading with what the clock hears of the audio: loudness (dBFS) and onsets per
    /// second (each finite, onsets not negative; a value that is not is dropped).
    #[must_use]
    pub fn with_audio(mut self, loudness: Option<f64>, onset_rate: Option<f64>) -> MusicReading {
        self.loudness = loudness.filter(|v| v.is_finite());
        self.onset_rate = onset_rate.filter(|v| v.is_finite() && *v >= 0.0);
        self
    }

    /// The music's energy, 0 to 1: its loudness across [`LOUDNESS_RANGE`] and its onset
    /// density up to [`ONSETS_FULL`], half each; without audio, the clock's confidence (a
    /// steady beat is music playing).
    #[must_use]
    pub fn energy(&self) -> f64 {
        let (quiet, full) = LOUDNESS_RANGE;
        let loud = self
            .loudness
            .map(|l| ((l - quiet) / (full - quiet)).clamp(0.0, 1.0));
        let busy = self.onset_rate.map(|o| (o / ONSETS_FULL).clamp(0.0, 1.0));
        match (loud, busy) {
            (Some(l), Some(b)) => 0.5 * (l + b),
            (Some(x), None) | (None, Some(x)) => x,
            (None, None) => self.confidence,
        }
    }

    /// Position within the measure at simulation time `t` (the reading run at its tempo).
    #[must_use]
    pub fn phase_at(&self, t: f64) -> f64 {
        (self.phase + (t - self.time) / self.period).rem_euclid(1.0)
    }
}

/// `x` wrapped to `[-0.5, 0.5)`: the shortest way between two phases.
#[must_use]
pub fn wrap_phase(x: f64) -> f64 {
    (x + 0.5).rem_euclid(1.0) - 0.5
}

/// Measures of phase error below which the lock no longer holds to the way it chose.
const SETTLED: f64 = 0.1;

/// The lock's state: the band, the rate played, the music it follows and the way it is
/// closing a large phase error (catching up: true, falling back: false).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PhaseLock {
    pub band: f64,
    pub rate: f64,
    pub music: Option<MusicReading>,
    chasing: Option<bool>,
}

impl Default for PhaseLock {
    fn default() -> Self {
        PhaseLock {
            band: WARP_BAND,
            rate: 1.0,
            music: None,
            chasing: None,
        }
    }
}

impl PhaseLock {
    /// Check a band.
    pub fn check_band(band: f64) -> Result<f64, CoreError> {
        if (0.0..=MAX_WARP_BAND).contains(&band) {
            Ok(band)
        } else {
            Err(CoreError::InvalidArgument(format!(
                "a warp band of {band} is outside 0 to {MAX_WARP_BAND}"
            )))
        }
    }

    /// The phase error to close, in measures (positive: the music is ahead), and the way
    /// it is closed. Either downbeat will do, the one before or after the dancer's: the lock
    /// takes the one the band reaches sooner (playing 10% slower to fall back behind music
    /// 9% slower than the recording takes ten times longer than playing 3% faster to catch
    /// the next one), and holds to it until the error is small.
    fn error(&self, music: f64, dancer: f64, tempo: f64) -> (f64, Option<bool>) {
        let e = wrap_phase(music - dancer);
        let other = if e >= 0.0 { e - 1.0 } else { e + 1.0 };
        let (fast, slow) = (1.0 + self.band - tempo, tempo - (1.0 - self.band));
        let time = |x: f64| {
            let room = if x >= 0.0 { fast } else { slow };
            if room > 0.0 {
                x.abs() / room
            } else {
                f64::INFINITY
            }
        };
        let pick = match self.chasing {
            Some(up) if e.abs() > SETTLED => {
                if (e >= 0.0) == up {
                    e
                } else {
                    other
                }
            }
            _ if time(other) < time(e) => other,
            _ => e,
        };
        (pick, (pick.abs() > SETTLED).then_some(pick >= 0.0))
    }

    /// The rate that closes the phase error (None: no music to follow), and the way:
    /// `dancer` is the dancer's phase now and the recorded measure's seconds (None in a free
    /// graph).
    fn wanted(&self, now: f64, dancer: Option<(f64, f64)>) -> (Option<f64>, Option<bool>) {
        match (self.music, dancer) {
            (Some(m), Some((phase, recorded))) if m.confidence >= LOCK_CONFIDENCE => {
                let tempo = recorded / m.period;
                if (tempo - 1.0).abs() > self.band {
                    // Out of reach: as near the music's tempo as the band allows, no chase
                    // of a phase it cannot hold.
                    return (Some(tempo.clamp(1.0 - self.band, 1.0 + self.band)), None);
                }
                let (error, way) = self.error(m.phase_at(now), phase, tempo);
                // Measures per second: the music's, plus the error spread over LOCK_TIME.
                let rate = recorded * (1.0 / m.period + error / LOCK_TIME);
                (Some(rate.clamp(1.0 - self.band, 1.0 + self.band)), way)
            }
            _ => (None, None),
        }
    }

    /// The rate for the tick starting at `now`, `dt` seconds long.
    pub fn update(&mut self, now: f64, dt: f64, dancer: Option<(f64, f64)>) -> f64 {
        let (follow, way) = self.wanted(now, dancer);
        self.chasing = way;
        let want = follow.unwrap_or(1.0);
        // Backward Euler of d(rate)/dt = (want - rate) / WARP_SMOOTHING: stable at any dt.
        self.rate += (want - self.rate) * dt / (WARP_SMOOTHING + dt);
        if follow.is_none() && (self.rate - 1.0).abs() < 1e-9 {
            // Back on the recorded tempo: exactly one frame per tick again.
            self.rate = 1.0;
        }
        self.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_wrap_the_short_way() {
        assert!((wrap_phase(0.9) + 0.1).abs() < 1e-12);
        assert!((wrap_phase(-0.9) - 0.1).abs() < 1e-12);
        assert!((wrap_phase(0.25) - 0.25).abs() < 1e-12);
        assert!((wrap_phase(0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn music_runs_at_its_tempo() {
        let m = MusicReading::new(2.0, 0.25, 10.0, 1.0).unwrap();
        assert!((m.phase_at(10.5) - 0.5).abs() < 1e-12);
        assert!((m.phase_at(11.5) - 0.0).abs() < 1e-12);
        assert!((m.phase_at(9.5) - 0.0).abs() < 1e-12);
        assert!(MusicReading::new(0.0, 0.0, 0.0, 1.0).is_err());
        assert!(MusicReading::new(1.0, 1.5, 0.0, 1.0).is_err());
        assert!(MusicReading::new(1.0, 0.5, f64::NAN, 1.0).is_err());
        assert!(MusicReading::new(1.0, 0.5, 0.0, -0.1).is_err());
    }

    #[test]
    fn the_rate_is_the_tempo_ratio_when_in_phase_and_bounded_and_smooth() {
        let mut lock = PhaseLock {
            music: Some(MusicReading::new(1.9, 0.0, 0.0, 1.0).unwrap()),
            ..PhaseLock::default()
        };
        // In phase: a 2 s recorded measure against 1.9 s of music plays 2 / 1.9 faster.
        let want = lock.wanted(0.0, Some((0.0, 2.0))).0.unwrap();
        assert!((want - 2.0 / 1.9).abs() < 1e-12);
        // A quarter measure behind: as fast as the band allows.
        assert!((lock.wanted(0.0, Some((0.75, 2.0))).0.unwrap() - 1.12).abs() < 1e-12);
        // The rate follows with a time constant of WARP_SMOOTHING: 63% after it.
        let dt = 1.0 / 1200.0;
        let n = (WARP_SMOOTHING / dt).round() as usize;
        let mut r = 1.0;
        for _ in 0..n {
            let step = lock.update(0.0, dt, Some((0.0, 2.0))) - r;
            assert!(step > 0.0 && step < 1e-3, "{step}");
            r = lock.rate;
        }
        let share = (r - 1.0) / (want - 1.0);
        assert!((share - 0.632).abs() < 0.01, "{share}");
        // An unsure clock or a free graph: the recorded tempo.
        lock.music = Some(MusicReading::new(1.9, 0.0, 0.0, 0.2).unwrap());
        assert!(lock.wanted(0.0, Some((0.0, 2.0))).0.is_none());
        assert!(lock.wanted(0.0, None).0.is_none());
    }

    #[test]
    fn a_large_error_is_closed_the_way_the_band_reaches_sooner_and_held_to() {
        let lock = PhaseLock::default();
        // Music 9% slower than the recording: falling back 0.4 measure at 3% of room takes
        // 13 measures, catching up 0.6 at 21% takes 3: catch up.
        let (e, way) = lock.error(0.0, 0.4, 0.91);
        assert!((e - 0.6).abs() < 1e-12 && way == Some(true), "{e} {way:?}");
        // At the recorded tempo the shorter way is the nearer downbeat.
        let (e, way) = lock.error(0.0, 0.4, 1.0);
        assert!((e + 0.4).abs() < 1e-12 && way == Some(false), "{e} {way:?}");
        // Chasing upwards, it keeps on past half a measure (no flip-flop)...
        let held = PhaseLock {
            chasing: Some(true),
            ..PhaseLock::default()
        };
        let (e, _) = held.error(0.0, 0.7, 1.0);
        assert!((e - 0.3).abs() < 1e-12);
        let (e, _) = held.error(0.0, 0.3, 1.0);
        assert!((e - 0.7).abs() < 1e-12, "{e}");
        // ...until the error is small: then the nearer way again.
        let (e, way) = held.error(0.0, 0.95, 1.0);
        assert!((e - 0.05).abs() < 1e-12 && way.is_none());
        // Out of the band one way (music 20% faster), only the other is taken.
        let (e, _) = lock.error(0.0, 0.9, 1.2);
        assert!((e + 0.9).abs() < 1e-12, "{e}");
    }
}
