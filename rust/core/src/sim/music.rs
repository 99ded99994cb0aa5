//! `music`: moves whose energy annotation matches the music's energy (its loudness and onset
//! density, or the clock's confidence without audio, [`super::Music::energy`]), smoothed
//! over the mode's `smoothing` seconds, keeping clear of the performer and on the stage as
//! `avoid` does: among the candidates that keep clear, the one starting the walk nearest in
//! energy over the next seconds.
//!
//! The music's energy, 0 to 1, is mapped onto the graph's own range of move energies (its
//! 10th to 90th percentile), so a quiet passage asks for the database's calm moves and a
//! loud one for its most energetic, whatever the dance.

use super::modes::MusicParams;
use super::random::STAGE_HORIZON;
use super::{Candidate, Decision, Mode, Sim};

/// The quantiles of the graph's edge energies that quiet and loud music ask for.
pub(super) const ENERGY_QUANTILES: (f64, f64) = (0.1, 0.9);

/// The energies of the graph's moves at [`ENERGY_QUANTILES`], m/s.
pub(super) fn energy_range(energies: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut e: Vec<f64> = energies.filter(|v| v.is_finite()).collect();
    if e.is_empty() {
        return (0.0, 1.0);
    }
    e.sort_by(f64::total_cmp);
    let at = |q: f64| e[((e.len() - 1) as f64 * q).round() as usize];
    (at(ENERGY_QUANTILES.0), at(ENERGY_QUANTILES.1))
}

impl Sim {
    /// Follow the music's energy by one tick (in the `music` mode; the first reading is
    /// taken as it is).
    pub(super) fn follow_energy(&mut self) {
        let (Mode::Music(p), Some(m)) = (self.mode, self.lock.music) else {
            return;
        };
        let x = m.energy();
        let dt = self.graph.frame_time;
        self.energy = Some(match self.energy {
            // Backward Euler of de/dt = (x - e) / smoothing: exact at 0, stable at any dt.
            Some(e) => e + (x - e) * dt / (p.smoothing + dt),
            None => x,
        });
    }

    /// The music's energy as the `music` mode follows it (smoothed), once it has heard any.
    #[must_use]
    pub fn music_energy(&self) -> Option<f64> {
        self.energy
    }

    pub(super) fn decide_music(&mut self, cands: &[Candidate], params: &MusicParams) -> Decision {
        let (lo, hi) = self.energy_range;
        let span = (hi - lo).max(1e-9);
        let Some(level) = self.energy else {
            let mut d = self.decide_clear(cands, &params.avoid, None);
            d.reason = format!("no music heard: {}", d.reason);
            return d;
        };
        let target = lo + level * span;
        // A move is judged by the walk it starts, over the random walk's horizon: one short
        // edge (a transition of a third of a second) says little of the energy to come. The
        // cost per second is the energy mismatch, and the stage as the random walk counts it.
        let graph = self.graph.clone();
        let mismatch = self.least_costs(cands, &|e, q, _| {
            (graph.edges[e as usize].annotations.energy - target).abs() / span
                + self.stage_cost(q[0], q[1])
        });
        let prefer: Vec<f64> = mismatch.iter().map(|m| -m / STAGE_HORIZON).collect();
        let mut d = self.decide_clear(cands, &params.avoid, Some(&prefer));
        let chosen = self.graph.edges[cands[d.chosen].edge as usize]
            .annotations
            .energy;
        d.reason = format!(
            "music energy {level:.2}: moves near {target:.2} m/s, this one {chosen:.2}; {}",
            d.reason
        );
        d
    }
}
