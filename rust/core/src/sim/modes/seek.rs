//! `seek`: reach the choreographer's target, looking ahead with best-first branch and bound
//! (Kovar's path synthesis), keeping clear of the performer and the other dancers.

use super::SeekParams;
use crate::sim::{
    Candidate, Decision, Ordered, PENALTY, Sim, floor_length, place, samples_indexed,
};

impl Sim {
    pub(in crate::sim) fn decide_seek(
        &mut self,
        cands: &[Candidate],
        params: &SeekParams,
    ) -> Decision {
        let Some(target) = self.target else {
            return self.decide_random(cands, "no target: random walk");
        };
        let (costs, expansions, arrives, chosen) = Search::new(self, target, params).run(cands);
        let scores: Vec<f64> = costs.iter().map(|c| -c).collect();
        let reason = if arrives {
            format!(
                "reaches the target in {:.1} s by the best of {expansions} lookahead paths",
                costs[chosen]
            )
        } else {
            format!(
                "no path within {:.1} s reaches the target; closest of {expansions} paths",
                params.lookahead
            )
        };
        self.decision(cands, scores, chosen, reason)
    }
}

/// Weight of the remaining-distance bound (weighted A*; 1 would be exact best-first).
const GREED: f64 = 3.0;

/// A partial walk of the lookahead.
struct Partial {
    node: u32,
    at: [f64; 3],
    t: f64,
    first: usize,
    arrived: Option<f64>,
    closest: f64,
    penalty: f64,
}

/// Best-first branch and bound over walks (Kovar's path synthesis): the cost of a walk is the
/// time at which it comes within `radius` of the target; penalties add seconds. A partial
/// walk is ranked by its time so far plus the remaining distance at the fastest net rate any
/// edge moves (weighted by `GREED`), and the first complete walk (arrived, or at the end of
/// the lookahead) taken from the queue wins; the expansion cap and the decision's
/// [`super::WORK_BUDGET`] bound the work, and when either runs out the walk that came closest
/// leads.
struct Search<'a> {
    sim: &'a Sim,
    target: [f64; 2],
    params: &'a SeekParams,
    rate: f64,
    /// Frames between the samples of walks beyond the first edge (about 0.2 s: 14 cm at a
    /// walk, well inside the arrival radius; the search's cost is in these samples).
    stride: usize,
}

impl<'a> Search<'a> {
    fn new(sim: &'a Sim, target: [f64; 2], params: &'a SeekParams) -> Self {
        let stride = ((0.2 / sim.graph.frame_time).round() as usize).max(1);
        Search {
            sim,
            target,
            params,
            rate: sim.max_speed,
            stride,
        }
    }

    fn dist(&self, p: &[f64; 3]) -> f64 {
        floor_length(p[0] - self.target[0], p[1] - self.target[1])
    }

    fn bound(&self, w: &Partial) -> f64 {
        // Progress can only continue from where the walk ends. The remaining distance is
        // weighted (weighted A*): a walk's cost is then within GREED of the best, and the
        // search digs along walks that make progress instead of widening over standing moves.
        let time = match w.arrived {
            Some(t) => t,
            None => w.t + GREED * (self.dist(&w.at) - self.params.radius).max(0.0) / self.rate,
        };
        time + PENALTY * w.penalty
    }

    fn complete(&self, w: &Partial) -> bool {
        w.arrived.is_some() || w.t >= self.params.lookahead
    }

    /// Extend `w` along a path given by its samples `(frame, point)` (the last one is the
    /// end of the edge).
    fn follow(
        &self,
        w: &Partial,
        node: u32,
        samples: &[(usize, [f64; 3])],
        first: usize,
    ) -> Partial {
        let dt = self.sim.graph.frame_time;
        let (frames, at) = samples[samples.len() - 1];
        let mut next = Partial {
            node,
            at,
            t: w.t + frames as f64 * dt,
            first,
            arrived: w.arrived,
            closest: w.closest,
            penalty: w.penalty,
        };
        let perf = self.sim.performer;
        for &(f, p) in samples {
            let t = w.t + f as f64 * dt;
            let d = self.dist(&p);
            next.closest = next.closest.min(d);
            if next.arrived.is_none() && d <= self.params.radius {
                next.arrived = Some(t);
            }
            next.penalty = next.penalty.max(self.sim.stage.excess(p[0], p[1]));
            let a = &self.params.avoid;
            if let Some(pf) = &perf {
                let q = self.sim.performer_at(pf, a, t);
                next.penalty = next
                    .penalty
                    .max(a.min_distance + q[2] - floor_length(p[0] - q[0], p[1] - q[1]));
            }
            // The other dancers of an ensemble, as the performer.
            next.penalty = next
                .penalty
                .max(a.min_distance - self.sim.neighbours_clear(p, t, a.min_distance));
        }
        next
    }

    /// Extend `w` (ending at stage pose `at`) by edge `e`, placing only the sampled points.
    fn walk(&self, w: &Partial, e: u32, at: [f64; 3], first: usize) -> Partial {
        let edge = &self.sim.graph.edges[e as usize];
        let traj = &edge.annotations.trajectory;
        let last = traj.len() - 1;
        let stride = self.stride;
        let samples: Vec<(usize, [f64; 3])> = (0..=last)
            .filter(|i| i % stride == 0 || *i == last)
            .map(|i| (i, place(at, traj[i])))
            .collect();
        self.sim.spend(samples.len());
        self.follow(w, edge.to, &samples, first)
    }

    /// Per candidate, the cost (or lower bound) of the best walk found that starts with it;
    /// the expansions used; whether the best walk reaches the target; the candidate it starts
    /// with.
    fn run(&self, cands: &[Candidate]) -> (Vec<f64>, usize, bool, usize) {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let g = &self.sim.graph;
        let start = Partial {
            node: 0,
            at: [0.0; 3],
            t: 0.0,
            first: 0,
            arrived: None,
            closest: f64::INFINITY,
            penalty: 0.0,
        };
        let mut best = vec![f64::INFINITY; cands.len()];
        let mut pool: Vec<Partial> = Vec::new();
        let mut heap = BinaryHeap::new();
        for (i, c) in cands.iter().enumerate() {
            let samples: Vec<(usize, [f64; 3])> =
                samples_indexed(&c.path).map(|(f, p)| (f, *p)).collect();
            let w = self.follow(&start, g.edges[c.edge as usize].to, &samples, i);
            heap.push(Reverse((Ordered(self.bound(&w)), pool.len())));
            pool.push(w);
        }
        let mut expansions = 0;
        let mut arrives = false;
        let mut winner = 0;
        while let Some(Reverse((Ordered(lb), id))) = heap.pop() {
            let first = pool[id].first;
            best[first] = best[first].min(lb);
            winner = first;
            if self.complete(&pool[id]) {
                // Best-first: nothing left in the queue can beat it.
                arrives = pool[id].arrived.is_some();
                break;
            }
            if expansions >= self.params.max_expansions || !self.sim.spend(0) {
                // Out of budget: lead with the walk that came closest (penalties counted).
                let key = |w: &Partial| (w.closest + PENALTY * w.penalty, w.t);
                winner = pool
                    .iter()
                    .min_by(|a, b| {
                        key(a)
                            .partial_cmp(&key(b))
                            .unwrap_or(std::cmp::Ordering::Equal)
                    })
                    .map_or(first, |w| w.first);
                break;
            }
            expansions += 1;
            let (node, at) = (pool[id].node, pool[id].at);
            for e in g.out_edges(node) {
                let mut w = self.walk(&pool[id], e, at, first);
                // Forced moves (nodes with one way out) are followed at once: only real
                // choices count against the budget.
                while !self.complete(&w) && g.out_edges(w.node).len() == 1 && self.sim.spend(0) {
                    let next = g.out_edges(w.node).start;
                    w = self.walk(&w, next, w.at, first);
                }
                heap.push(Reverse((Ordered(self.bound(&w)), pool.len())));
                pool.push(w);
            }
        }
        // Candidates the search never reached keep their one-edge bound.
        for (i, b) in best.iter_mut().enumerate() {
            if !b.is_finite() {
                *b = pool[i].t + self.params.lookahead + pool[i].closest / self.rate;
            }
        }
        (best, expansions, arrives, winner)
    }
}
