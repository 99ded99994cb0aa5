//! `mirror` and `contrast`: moves matched to how the performer moves (their energy, expansion
//! and height, each read against the performer's own range over the last
//! [`PERFORMER_MEMORY`](crate::sim::tuning::PERFORMER_MEMORY) seconds), or to the opposite; energy leads through the `music` mode's
//! plan and the body's shape tilts the choice.

use std::sync::Arc;

use super::AvoidParams;
use super::music::energy_range;
use crate::analysis::qualities::Qualities;
use crate::graph::MotionGraph;
use crate::sim::{Candidate, Decision, Sim};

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
/// frames it plays) and the graph's range of each quality (its [`ENERGY_QUANTILES`](super::music::ENERGY_QUANTILES)).
#[derive(Debug)]
pub(in crate::sim) struct QualityMatch {
    edges: Vec<Qualities>,
    ranges: [(f64, f64); Qualities::COUNT],
}

impl QualityMatch {
    pub(in crate::sim) fn of(graph: &MotionGraph) -> QualityMatch {
        let edges: Vec<Qualities> = (0..graph.edges.len())
            .map(|e| graph.edge_qualities(e))
            .collect();
        let ranges = std::array::from_fn(|i| energy_range(edges.iter().map(|q| q.to_array()[i])));
        QualityMatch { edges, ranges }
    }
}

/// What `mirror` and `contrast` keep: the graph's qualities, read when first set.
#[derive(Debug, Clone, Default)]
pub(in crate::sim) struct Memory {
    pub matched: Option<Arc<QualityMatch>>,
}

impl Sim {
    /// The graph's qualities as the modes match them, read the first time they are asked for.
    pub(in crate::sim) fn quality_match(&mut self) -> Arc<QualityMatch> {
        self.memory
            .mirror
            .matched
            .get_or_insert_with(|| Arc::new(QualityMatch::of(&self.graph)))
            .clone()
    }

    /// Where the performer stands now in each quality the partner modes match
    /// ([`MATCHED`]), 0 to 1: between their own low and high (the [`ENERGY_QUANTILES`](super::music::ENERGY_QUANTILES) of
    /// that quality over the last [`PERFORMER_MEMORY`](crate::sim::tuning::PERFORMER_MEMORY) seconds), so a partner answers how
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
    pub(in crate::sim) fn decide_mirror(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        contrast: bool,
    ) -> Decision {
        let matched = self.quality_match();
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
}
