//! `music`: moves whose energy annotation matches the music's energy (its loudness and onset
//! density, or the clock's confidence without audio, [`crate::sim::MusicReading::energy`]), smoothed
//! over the mode's `smoothing` seconds, keeping clear of the performer and on the stage as
//! `avoid` does: among the candidates that keep clear, the one starting the walk nearest in
//! energy, its mismatch discounted by half every three seconds ahead (value iteration over
//! the whole graph, once, for five music levels; a decision interpolates between them).
//!
//! The music's energy, 0 to 1, is mapped onto the graph's own range of move energies (its
//! 10th to 90th percentile), so a quiet passage asks for the database's calm moves and a
//! loud one for its most energetic, whatever the dance.

use std::sync::Arc;

use super::{AvoidParams, MusicParams};
use crate::graph::MotionGraph;
use crate::sim::{Candidate, Decision, Mode, Sim};

/// The quantiles of the graph's edge energies that quiet and loud music ask for.
pub(in crate::sim) const ENERGY_QUANTILES: (f64, f64) = (0.1, 0.9);

/// The energies of the graph's moves at [`ENERGY_QUANTILES`], m/s.
pub(in crate::sim) fn energy_range(energies: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut e: Vec<f64> = energies.filter(|v| v.is_finite()).collect();
    if e.is_empty() {
        return (0.0, 1.0);
    }
    e.sort_by(f64::total_cmp);
    let at = |q: f64| e[((e.len() - 1) as f64 * q).round() as usize];
    (at(ENERGY_QUANTILES.0), at(ENERGY_QUANTILES.1))
}

/// What `music` remembers: the music's energy as it follows it and its plan.
#[derive(Debug, Clone)]
pub(in crate::sim) struct Memory {
    /// The music's energy as the mode follows it (smoothed, 0 to 1).
    pub energy: Option<f64>,
    /// The graph's move energies that quiet and loud music ask for, m/s.
    pub range: (f64, f64),
    /// Per node and music level, the least mismatch ahead (made when first needed).
    pub plan: Option<Arc<Vec<[f64; LEVELS]>>>,
}

impl Memory {
    pub(in crate::sim) fn new(graph: &MotionGraph) -> Memory {
        Memory {
            energy: None,
            range: energy_range(graph.edges.iter().map(|e| e.annotations.energy)),
            plan: None,
        }
    }
}

impl Sim {
    /// Follow the music's energy by one tick (in the `music` mode; the first reading is
    /// taken as it is).
    pub(in crate::sim) fn follow_energy(&mut self) {
        let (Mode::Music(p), Some(m)) = (self.mode, self.lock.music) else {
            return;
        };
        let x = m.energy();
        let dt = self.graph.frame_time;
        self.memory.music.energy = Some(match self.memory.music.energy {
            // Backward Euler of de/dt = (x - e) / smoothing: exact at 0, stable at any dt.
            Some(e) => e + (x - e) * dt / (p.smoothing + dt),
            None => x,
        });
    }

    /// The plan of the `music` mode, made the first time it is asked for (when the mode is
    /// set: tens of milliseconds on a large graph, at the operator's switch, not mid-walk).
    pub(in crate::sim) fn energy_plan(&mut self) -> Arc<Vec<[f64; LEVELS]>> {
        let range = self.memory.music.range;
        let graph = self.graph.clone();
        self.memory
            .music
            .plan
            .get_or_insert_with(|| Arc::new(plan(&graph, range)))
            .clone()
    }

    /// The music's energy as the `music` mode follows it (smoothed), once it has heard any.
    #[must_use]
    pub fn music_energy(&self) -> Option<f64> {
        self.memory.music.energy
    }

    pub(in crate::sim) fn decide_music(
        &mut self,
        cands: &[Candidate],
        params: &MusicParams,
    ) -> Decision {
        let Some(level) = self.memory.music.energy else {
            let mut d = self.decide_clear(cands, &params.avoid, None);
            d.reason = format!("no music heard: {}", d.reason);
            return d;
        };
        self.decide_energy(
            cands,
            &params.avoid,
            level,
            None,
            &format!("music energy {level:.2}"),
        )
    }

    /// Among the candidates that keep clear, the one whose walk best matches `level` (0 to
    /// 1 of the graph's move energies), each candidate's `extra` cost added (mismatch
    /// seconds, in the candidates' order); `note` opens the reason.
    pub(in crate::sim) fn decide_energy(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        level: f64,
        extra: Option<&[f64]>,
        note: &str,
    ) -> Decision {
        let (lo, hi) = self.memory.music.range;
        let span = (hi - lo).max(1e-9);
        let target = lo + level * span;
        let plan = self.energy_plan();
        // A move is judged by the walk it starts: its own mismatch, then the least
        // discounted mismatch of any walk from where it ends (the plan, between its levels).
        let x = level.clamp(0.0, 1.0) * (LEVELS - 1) as f64;
        let (i, w) = (
            (x.floor() as usize).min(LEVELS - 2),
            x - x.floor().min((LEVELS - 2) as f64),
        );
        let prefer: Vec<f64> = cands
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let e = &self.graph.edges[c.edge as usize];
                let (cost, keep) =
                    edge_cost(e.annotations.energy, e.annotations.duration, target, span);
                let after = plan[e.to as usize];
                let extra = extra.map_or(0.0, |x| x[k]);
                -(cost + extra + keep * ((1.0 - w) * after[i] + w * after[i + 1]))
            })
            .collect();
        let mut d = self.decide_clear(cands, params, Some(&prefer));
        let chosen = self.graph.edges[cands[d.chosen].edge as usize]
            .annotations
            .energy;
        d.reason = format!(
            "{note}: moves near {target:.2} m/s, this one {chosen:.2}; {}",
            d.reason
        );
        d
    }
}

/// Music energies the plan is computed for, evenly from quiet to loud.
pub(in crate::sim) const LEVELS: usize = 5;
/// Seconds ahead at which a walk's energy mismatch counts half.
const HALF_LIFE: f64 = 3.0;
/// Sweeps of value iteration at most (each updates in place, so values spread fast).
const SWEEPS: usize = 200;
/// A sweep that changes no value by more than this (mismatch seconds) ends the iteration.
const TOLERANCE: f64 = 1e-4;

/// What playing an edge of `energy` for `seconds` costs against `target` (the mismatch in
/// units of the graph's energy range, times the seconds), and the discount after it.
fn edge_cost(energy: f64, seconds: f64, target: f64, span: f64) -> (f64, f64) {
    let keep = 0.5_f64.powf(seconds / HALF_LIFE);
    ((energy - target).abs() / span * seconds, keep)
}

/// Per node and music level, the least discounted energy mismatch of any walk from it:
/// value iteration over the whole graph (Bellman: a node's value is its best out-edge's
/// cost plus the discounted value where that edge ends), computed once per simulation.
fn plan(graph: &MotionGraph, (lo, hi): (f64, f64)) -> Vec<[f64; LEVELS]> {
    let span = (hi - lo).max(1e-9);
    let costs: Vec<[(f64, f64); LEVELS]> = graph
        .edges
        .iter()
        .map(|e| {
            std::array::from_fn(|l| {
                let target = lo + span * l as f64 / (LEVELS - 1) as f64;
                edge_cost(e.annotations.energy, e.annotations.duration, target, span)
            })
        })
        .collect();
    let mut values = vec![[0.0; LEVELS]; graph.nodes.len()];
    for _ in 0..SWEEPS {
        let mut changed = 0.0_f64;
        // Last node first: a clip's nodes are numbered in frame order and a node's value
        // reads the next one's, so a sweep carries values back along a whole clip (in frame
        // order it carried them one node a sweep: the embedded graph had not settled after
        // 200 sweeps, and settles after 57 this way).
        for n in (0..graph.nodes.len()).rev() {
            let mut best = [f64::INFINITY; LEVELS];
            for e in graph.out_edges(n as u32) {
                let edge = &graph.edges[e as usize];
                let after = values[edge.to as usize];
                for l in 0..LEVELS {
                    let (cost, keep) = costs[e as usize][l];
                    best[l] = best[l].min(cost + keep * after[l]);
                }
            }
            if best[0].is_finite() {
                for l in 0..LEVELS {
                    changed = changed.max((best[l] - values[n][l]).abs());
                }
                values[n] = best;
            }
        }
        if changed < TOLERANCE {
            break;
        }
    }
    values
}
