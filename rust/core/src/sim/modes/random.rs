//! `random`: a seeded random walk that stays on the stage, looking ahead, and varies.
//!
//! Each candidate is judged by the least time off the stage that any walk starting with it
//! spends over the next [`STAGE_HORIZON`] seconds (best-first branch and bound on the time
//! integral of the stage excess, meter-seconds). One short edge alone says little: a walk
//! that stays on now may be heading for the edge of the stage, and a dancer who has left it
//! needs the walk that comes back soonest, not the edge whose end is a millimetre closer.
//! Among the candidates that keep on the stage, one not played in the last [`RECENT`] seconds
//! is picked at random, so the walk does not fall into repeating one short cycle.

use std::collections::BinaryHeap;

use crate::sim::tuning::{RECENT, STAGE_HORIZON};
use crate::sim::{Candidate, Decision, Ordered, Sim, samples_indexed};
use rand_core::Rng;

/// Branching walks the stage lookahead may expand per decision, shared by the candidates.
const STAGE_BUDGET: usize = 192;

/// How far a least-cost lookahead walks and how many branching walks it may expand per
/// decision (shared by the candidates).
#[derive(Debug, Clone, Copy)]
pub(in crate::sim) struct Lookahead {
    /// Seconds.
    pub horizon: f64,
    /// Expansions.
    pub budget: usize,
}

/// The random walk's lookahead for the stage.
pub(in crate::sim) const STAGE_LOOKAHEAD: Lookahead = Lookahead {
    horizon: STAGE_HORIZON,
    budget: STAGE_BUDGET,
};
/// Fewest expansions a candidate gets.
const STAGE_MIN_SHARE: usize = 6;
/// Meter-seconds off the stage below which a walk counts as staying on it (numerical slack).
const ON_STAGE: f64 = 1e-6;
/// Seconds the stage excess where a walk ends counts for, added to its time off the stage: of
/// two walks off it as long, the one that ends nearer comes back first.
const TERMINAL: f64 = 2.0;
/// How far below the best preference score a candidate still counts as as good (a mode's
/// preference, normalised to about 0 to 1, is never exact enough to break every tie).
const PREFER_TIE: f64 = 0.05;

/// Meters inside the stage's edge a walk is asked to keep: a dancer with room to turn is never
/// trapped against the edge by a long move that only leads out.
const MARGIN: f64 = 0.75;
/// How much more a meter past the edge costs than a meter inside the margin.
const OUTSIDE: f64 = 10.0;

/// A cost per second of playing an edge at a stage point `(x, z, heading)` a time ahead.
pub(in crate::sim) type Cost<'a> = &'a dyn Fn(u32, [f64; 3], f64) -> f64;

/// The candidates of `among` within [`PREFER_TIE`] of the best by `prefer` (all of them
/// without one).
fn preferred(among: &[usize], prefer: Option<&[f64]>) -> Vec<usize> {
    let Some(p) = prefer else {
        return among.to_vec();
    };
    let best = among
        .iter()
        .map(|&i| p[i])
        .fold(f64::NEG_INFINITY, f64::max);
    among
        .iter()
        .copied()
        .filter(|&i| p[i] >= best - PREFER_TIE)
        .collect()
}

impl Sim {
    /// What being at `(x, z)` costs per second: meters into the margin, and far more per meter
    /// off the stage.
    pub(in crate::sim) fn stage_cost(&self, x: f64, z: f64) -> f64 {
        let inner = crate::sim::Stage {
            width: (self.stage.width - 2.0 * MARGIN).max(0.0),
            depth: (self.stage.depth - 2.0 * MARGIN).max(0.0),
        };
        inner.excess(x, z) + OUTSIDE * self.stage.excess(x, z)
    }

    pub(in crate::sim) fn pick(&mut self, among: &[usize]) -> usize {
        among[(self.rng.next_u64() % among.len() as u64) as usize]
    }

    /// One of `among`: at random, or with `prefer` (a score per candidate, higher better) at
    /// random among those within [`PREFER_TIE`] of the best.
    pub(in crate::sim) fn pick_preferred(
        &mut self,
        among: &[usize],
        prefer: Option<&[f64]>,
    ) -> usize {
        let near = preferred(among, prefer);
        self.pick(&near)
    }

    /// The integral of `cost` (per second, at a stage point and a time ahead) along a placed
    /// path starting now, sampled every `SAMPLE` frames (its first point is where the
    /// previous piece ended, counted there).
    fn path_cost(&self, edge: u32, path: &[[f64; 3]], cost: Cost<'_>) -> f64 {
        let dt = self.graph.frame_time;
        let mut last = 0;
        let mut sum = 0.0;
        for (f, p) in samples_indexed(path).skip(1) {
            sum += cost(edge, *p, f as f64 * dt) * (f - last) as f64 * dt;
            last = f;
        }
        sum
    }

    /// The integral of `cost` along edge `e` placed at `at`, `t` seconds ahead (samples at
    /// the lookahead's stride), and the edge's end on the stage and its duration.
    fn edge_cost(&self, e: u32, at: [f64; 3], t: f64, cost: Cost<'_>) -> (f64, [f64; 3], f64) {
        let traj = &self.graph.edges[e as usize].annotations.trajectory;
        let last = traj.len() - 1;
        let stride = self.lookahead_stride;
        let dt = self.graph.frame_time;
        self.spend(last / stride + 1);
        let mut sum = 0.0;
        let mut prev = 0;
        for f in (stride..=last).filter(|f| f % stride == 0 || *f == last) {
            let q = crate::sim::place(at, traj[f]);
            sum += cost(e, q, t + f as f64 * dt) * (f - prev) as f64 * dt;
            prev = f;
        }
        (sum, crate::sim::place(at, traj[last]), last as f64 * dt)
    }

    /// The least integral of `cost` of any walk from `node` (at `at`, `t` seconds ahead,
    /// `so_far` already spent) until the horizon: best-first on the integral, which only
    /// grows along a walk, so the first walk taken from the queue that reaches the horizon is
    /// the best (ties go to the walk that reaches farthest, so a walk that costs nothing is
    /// found by diving). A walk that reaches the horizon also pays for where it ends
    /// ([`TERMINAL`]). Out of budget, the queue's best walk is finished greedily. Returns the
    /// value and the expansions used.
    #[allow(
        clippy::too_many_arguments,
        reason = "the search's starting state, passed as values so it allocates nothing else"
    )]
    fn least_cost(
        &self,
        node: u32,
        at: [f64; 3],
        t: f64,
        so_far: f64,
        budget: usize,
        look: Lookahead,
        cost: Cost<'_>,
    ) -> (f64, usize) {
        let mut pool: Vec<(u32, [f64; 3])> = vec![(node, at)];
        let mut heap = BinaryHeap::from([(
            std::cmp::Reverse(Ordered(so_far)),
            Ordered(t),
            std::cmp::Reverse(0_usize),
        )]);
        let mut used = 0;
        while let Some((std::cmp::Reverse(Ordered(v)), Ordered(t), std::cmp::Reverse(id))) =
            heap.pop()
        {
            if t >= look.horizon {
                return (v, used);
            }
            let (node, at) = pool[id];
            if used == budget || !self.spend(0) {
                return (self.finish_greedily(node, at, t, v, look, cost), used);
            }
            used += 1;
            for e in self.graph.out_edges(node) {
                let (v, t, end) = self.step_cost(e, at, t, v, look, cost);
                pool.push((self.graph.edges[e as usize].to, end));
                heap.push((
                    std::cmp::Reverse(Ordered(v)),
                    Ordered(t),
                    std::cmp::Reverse(pool.len() - 1),
                ));
            }
        }
        (f64::INFINITY, used)
    }

    /// A walk at `at`, `t` seconds ahead with `v` meter-seconds off so far, extended by edge
    /// `e`: its new value (with the terminal cost once it reaches the horizon), time and end.
    fn step_cost(
        &self,
        e: u32,
        at: [f64; 3],
        t: f64,
        v: f64,
        look: Lookahead,
        cost: Cost<'_>,
    ) -> (f64, f64, [f64; 3]) {
        let (off, end, dur) = self.edge_cost(e, at, t, cost);
        let t = t + dur;
        let mut v = v + off;
        if t >= look.horizon {
            v += TERMINAL * cost(e, end, t);
        }
        (v, t, end)
    }

    /// The value of the walk from `node` that takes the edge costing least each time, until
    /// the horizon (or the decision's work runs out).
    fn finish_greedily(
        &self,
        mut node: u32,
        mut at: [f64; 3],
        mut t: f64,
        mut v: f64,
        look: Lookahead,
        cost: Cost<'_>,
    ) -> f64 {
        while t < look.horizon && self.spend(0) {
            let best = self
                .graph
                .out_edges(node)
                .map(|e| (self.step_cost(e, at, t, v, look, cost), e))
                .min_by(|a, b| a.0.0.total_cmp(&b.0.0));
            let Some(((nv, nt, end), e)) = best else {
                break;
            };
            (v, t, at, node) = (nv, nt, end, self.graph.edges[e as usize].to);
        }
        v
    }

    /// Whether `edge` was played within the last [`RECENT`] seconds.
    fn played_recently(&self, edge: u32) -> bool {
        self.recent.iter().any(|&(e, _)| e == edge)
    }

    /// Per candidate, the least integral of `cost` (per second, at a stage point and a time
    /// ahead) of any walk starting with it over the lookahead's horizon.
    pub(in crate::sim) fn least_costs(
        &self,
        cands: &[Candidate],
        look: Lookahead,
        cost: Cost<'_>,
    ) -> Vec<f64> {
        let dt = self.graph.frame_time;
        let mut left = look.budget;
        cands
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let first = self.path_cost(c.edge, &c.path, cost);
                let end = c.path[c.path.len() - 1];
                let t = (c.path.len() - 1) as f64 * dt;
                let node = self.graph.edges[c.edge as usize].to;
                let share = (left / (cands.len() - i)).max(STAGE_MIN_SHARE);
                let (v, used) = self.least_cost(node, end, t, first, share, look, cost);
                left = left.saturating_sub(used);
                v
            })
            .collect()
    }

    pub(in crate::sim) fn decide_random(&mut self, cands: &[Candidate], why: &str) -> Decision {
        self.decide_random_preferring(cands, why, None)
    }

    /// The random walk, picking by `prefer` (see [`Sim::pick_preferred`]) when given.
    pub(in crate::sim) fn decide_random_preferring(
        &mut self,
        cands: &[Candidate],
        why: &str,
        prefer: Option<&[f64]>,
    ) -> Decision {
        let off = self.least_costs(cands, STAGE_LOOKAHEAD, &|_, q, _| {
            self.stage_cost(q[0], q[1])
        });
        let scores: Vec<f64> = off.iter().map(|v| -v).collect();
        let on_stage: Vec<usize> = (0..cands.len()).filter(|&i| off[i] <= ON_STAGE).collect();
        let k = on_stage.len();
        // A mode's preference first, variety among the moves it likes as much.
        let liked = preferred(&on_stage, prefer);
        let fresh: Vec<usize> = liked
            .iter()
            .copied()
            .filter(|&i| !self.played_recently(cands[i].edge))
            .collect();
        let n = cands.len();
        let (chosen, reason) = if !fresh.is_empty() {
            let repeats = if fresh.len() < liked.len() {
                format!(
                    ", {} played in the last {RECENT:.0} s",
                    liked.len() - fresh.len()
                )
            } else {
                String::new()
            };
            (
                self.pick(&fresh),
                format!("{why}; {k} of {n} stay on stage for {STAGE_HORIZON:.0} s{repeats}"),
            )
        } else if !on_stage.is_empty() {
            (
                self.pick(&liked),
                format!(
                    "{why}; {} of {n} stay on stage, all played in the last {RECENT:.0} s",
                    on_stage.len()
                ),
            )
        } else {
            let best = crate::sim::argmax(&scores);
            (
                best,
                format!(
                    "{why}; every walk leaves the stage, the one back soonest ({:.2} m s off)",
                    off[best]
                ),
            )
        };
        self.decision(cands, scores, chosen, reason)
    }
}
