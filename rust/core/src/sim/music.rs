//! `music`: moves whose energy annotation matches the music's energy (its loudness and onset
//! density, or the clock's confidence without audio, [`super::Music::energy`]), smoothed
//! over the mode's `smoothing` seconds, keeping clear of the performer and on the stage as
//! `avoid` does: among the candidates that keep clear, the one starting the walk nearest in
//! energy, its mismatch discounted by half every three seconds ahead (value iteration over
//! the whole graph, once, for five music levels; a decision interpolates between them).
//!
//! The music's energy, 0 to 1, is mapped onto the graph's own range of move energies (its
//! 10th to 90th percentile), so a quiet passage asks for the database's calm moves and a
//! loud one for its most energetic, whatever the dance.

use std::sync::Arc;

use super::modes::{AvoidParams, MusicParams};
use super::{Candidate, Decision, Mode, Sim};
use crate::graph::MotionGraph;
use crate::qualities::Qualities;

/// Seconds of the performer's qualities `mirror` and `contrast` remember for their ranges.
pub const PERFORMER_MEMORY: f64 = 60.0;
/// Seconds between the qualities remembered.
pub const PERFORMER_HISTORY_STEP: f64 = 0.1;

/// The qualities `mirror` and `contrast` match, as indices into [`Qualities::NAMES`]:
/// energy (first: it leads), expansion and level.
const MATCHED: [usize; 3] = [0, 1, 2];

/// The weight of each shape quality's mismatch against energy's (1): a tilt. At 0.5 the
/// embedded graph's mirror lost energy correlation and gained no expansion correlation (its
/// calm moves barely differ in shape; a database that does will show it more).
const SHAPE_WEIGHT: f64 = 0.2;
/// Seconds over which a candidate's shape mismatch is counted, the same for every candidate.
/// Not the edge's own seconds: the plan carries energy alone, so a shape cost by length fell
/// on long edges (transitions) and never on the short clip continuations after them, and
/// walks stayed on a clip (on the embedded graph, a 20 s loop of calm moves under an
/// energetic performer: seed 0's mirror correlation 0.15, 0.60 once counted this way).
const SHAPE_SECONDS: f64 = 0.5;

/// What `mirror` and `contrast` read on the graph: every edge's qualities (the mean over the
/// frames it plays) and the graph's range of each quality (its [`ENERGY_QUANTILES`]).
#[derive(Debug)]
pub(super) struct QualityMatch {
    edges: Vec<Qualities>,
    ranges: [(f64, f64); Qualities::COUNT],
}

impl QualityMatch {
    pub(super) fn of(graph: &MotionGraph) -> QualityMatch {
        let edges: Vec<Qualities> = (0..graph.edges.len())
            .map(|e| graph.edge_qualities(e))
            .collect();
        let ranges = std::array::from_fn(|i| energy_range(edges.iter().map(|q| q.to_array()[i])));
        QualityMatch { edges, ranges }
    }
}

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

    /// The plan of the `music` mode, made the first time it is asked for (when the mode is
    /// set: tens of milliseconds on a large graph, at the operator's switch, not mid-walk).
    pub(super) fn energy_plan(&mut self) -> Arc<Vec<[f64; LEVELS]>> {
        let range = self.energy_range;
        let graph = self.graph.clone();
        self.energy_plan
            .get_or_insert_with(|| Arc::new(plan(&graph, range)))
            .clone()
    }

    /// The music's energy as the `music` mode follows it (smoothed), once it has heard any.
    #[must_use]
    pub fn music_energy(&self) -> Option<f64> {
        self.energy
    }

    pub(super) fn decide_music(&mut self, cands: &[Candidate], params: &MusicParams) -> Decision {
        let Some(level) = self.energy else {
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

    /// Where the performer stands now in each quality the partner modes match
    /// ([`MATCHED`]), 0 to 1: between their own low and high (the [`ENERGY_QUANTILES`] of
    /// that quality over the last [`PERFORMER_MEMORY`] seconds), so a partner answers how
    /// the performer changes, whatever their style's absolute level. While a quality spans
    /// less than a quarter of the graph's own range of it (a performer who has not changed),
    /// it is read on the graph's range instead, so stillness reads as calm and constant
    /// dancing as energetic.
    fn performer_levels(&self, matched: &QualityMatch) -> Option<[f64; MATCHED.len()]> {
        let q = self.performer_qualities?.to_array();
        Some(std::array::from_fn(|k| {
            let i = MATCHED[k];
            let (glo, ghi) = matched.ranges[i];
            let (mut lo, mut hi) =
                energy_range(self.performer_memory.iter().map(|m| m.1.to_array()[i]));
            if hi - lo < 0.25 * (ghi - glo) {
                (lo, hi) = (glo, ghi);
            }
            ((q[i] - lo) / (hi - lo).max(1e-9)).clamp(0.0, 1.0)
        }))
    }

    /// `mirror` (`contrast` false) or `contrast`: the performer's levels of energy,
    /// expansion and height, or their opposites, as the levels the moves are matched to.
    pub(super) fn decide_partner_qualities(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        contrast: bool,
    ) -> Decision {
        let matched = self
            .quality_match
            .get_or_insert_with(|| Arc::new(QualityMatch::of(&self.graph)))
            .clone();
        let Some(levels) = self.performer_levels(&matched) else {
            let mut d = self.decide_clear(cands, params, None);
            d.reason = format!("the performer's qualities are not known: {}", d.reason);
            return d;
        };
        let targets = if contrast {
            levels.map(|l| 1.0 - l)
        } else {
            levels
        };
        // Energy leads (the plan looks ahead for it); the shape of the body (expansion and
        // height) tilts the choice among moves of like energy.
        let shape: Vec<f64> = cands
            .iter()
            .map(|c| {
                let q = matched.edges[c.edge as usize].to_array();
                (1..MATCHED.len())
                    .map(|k| {
                        let i = MATCHED[k];
                        let (lo, hi) = matched.ranges[i];
                        let span = (hi - lo).max(1e-9);
                        SHAPE_WEIGHT * (q[i] - (lo + targets[k] * span)).abs() / span
                            * SHAPE_SECONDS
                    })
                    .sum()
            })
            .collect();
        let what = if contrast { "opposite" } else { "with" };
        let [e, x, l] = levels;
        self.decide_energy(
            cands,
            params,
            targets[0],
            Some(&shape),
            &format!("{what} the performer (energy {e:.2}, expansion {x:.2}, height {l:.2})"),
        )
    }

    /// Among the candidates that keep clear, the one whose walk best matches `level` (0 to
    /// 1 of the graph's move energies), each candidate's `extra` cost added (mismatch
    /// seconds, in the candidates' order); `note` opens the reason.
    fn decide_energy(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        level: f64,
        extra: Option<&[f64]>,
        note: &str,
    ) -> Decision {
        let (lo, hi) = self.energy_range;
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
pub(super) const LEVELS: usize = 5;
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
