//! `random`: a seeded random walk that stays on the stage when it can.

use super::{Candidate, Decision, Sim, argmax};
use rand_core::Rng;

impl Sim {
    pub(super) fn pick(&mut self, among: &[usize]) -> usize {
        among[(self.rng.next_u64() % among.len() as u64) as usize]
    }

    pub(super) fn decide_random(&mut self, cands: &[Candidate], why: &str) -> Decision {
        let scores: Vec<f64> = cands.iter().map(|c| -self.stage_excess(&c.path)).collect();
        let on_stage: Vec<usize> = (0..cands.len()).filter(|&i| scores[i] >= 0.0).collect();
        let (chosen, reason) = if on_stage.is_empty() {
            (
                argmax(&scores),
                format!("{why}; every candidate leaves the stage, least excess"),
            )
        } else {
            (
                self.pick(&on_stage),
                format!("{why}; {} of {} stay on stage", on_stage.len(), cands.len()),
            )
        };
        self.decision(cands, scores, chosen, reason)
    }
}
