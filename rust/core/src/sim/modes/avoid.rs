//! `avoid`: keep clear of the performer. Each candidate is judged by the best clearance any
//! continuation keeps over the horizon (best-first branch and bound on the max-min clearance).
//!
//! The stage's edges count as obstacles too: at every sample the clearance is the lesser of
//! the distance to the performer and `min_distance` plus the distance inside the stage, so a
//! walk keeps clear only if it keeps both, and leaving the stage is as bad as coming close.
//! (Penalising the stage apart let the dancer flee over the edge where long moves are few.)

use super::AvoidParams;
use super::random::STAGE_LOOKAHEAD;
use crate::sim::tuning::{SAFE_MARGIN, STAGE_HORIZON};
use crate::sim::{
    Candidate, Decision, Ordered, Performer, Sim, argmax, floor_length, place, samples_indexed,
};

/// Branching walks the avoid lookahead may expand per decision, shared by the candidates
/// (each gets an equal part of what is left; one that finds a safe walk early leaves its part
/// to the others). It bounds the cost of the worst decision, when nothing is safe.
const AVOID_BUDGET: usize = 512;
/// Fewest expansions a candidate gets, however many there are.
const AVOID_MIN_SHARE: usize = 8;
/// Fraction of the performer's extrapolated travel counted as uncertainty (a performer walking
/// a 1.5 m circle leaves a 2 s straight-line prediction by about a quarter of the way).
const SPREAD: f64 = 0.25;

/// Typical edges a walk must see past to know where it leads: a candidate and the forced
/// moves after it (a measure-synchronous graph's edges are two seconds each).
const WALK_EDGES: f64 = 3.0;

impl Sim {
    /// Seconds the avoid lookahead walks: the performer's horizon, or [`WALK_EDGES`] typical
    /// edges if that is farther (at most the random walk's stage horizon): the performer's
    /// prediction stops at its horizon, the stage's edges do not move.
    pub(in crate::sim) fn walk_horizon(&self, params: &AvoidParams) -> f64 {
        params
            .horizon
            .max((WALK_EDGES * self.edge_seconds).min(STAGE_HORIZON))
    }

    /// Where the performer is predicted `t` seconds from now, as `[x, z, slack]`: the slack
    /// grows with the distance extrapolated (`SPREAD` of it), since a performer who turns
    /// leaves a straight-line prediction; clearances subtract it.
    pub(in crate::sim) fn performer_at(
        &self,
        p: &Performer,
        params: &AvoidParams,
        t: f64,
    ) -> [f64; 3] {
        let age = (self.time() - p.time).max(0.0);
        if age > params.stale_after {
            return [p.position[0], p.position[1], 0.0];
        }
        let dt = (age + t).min(params.horizon);
        let (dx, dz) = (p.velocity[0] * dt, p.velocity[1] * dt);
        [
            p.position[0] + dx,
            p.position[1] + dz,
            SPREAD * floor_length(dx, dz),
        ]
    }

    /// The clearance at `q`, `t` seconds ahead: the distance to the performer (less its
    /// slack), to the nearest other dancer (less its), or `min_distance` plus the distance
    /// inside the stage, whichever is least.
    fn clear_at(&self, p: Option<&Performer>, params: &AvoidParams, q: [f64; 3], t: f64) -> f64 {
        let stage = params.min_distance + self.stage.inside(q[0], q[1]);
        let performer = p.map_or(f64::INFINITY, |p| {
            let w = self.performer_at(p, params, t);
            floor_length(q[0] - w[0], q[1] - w[1]) - w[2]
        });
        // Past the margin every clearance is as good (see `best_clearance`).
        let limit = params.min_distance * SAFE_MARGIN;
        stage.min(performer).min(self.neighbours_clear(q, t, limit))
    }

    /// Least clearance along a path (sampled) that starts `t0` seconds from now, meters.
    fn clearance(
        &self,
        p: Option<&Performer>,
        params: &AvoidParams,
        path: &[[f64; 3]],
        t0: f64,
    ) -> f64 {
        let dt = self.graph.frame_time;
        samples_indexed(path)
            .map(|(f, q)| self.clear_at(p, params, *q, t0 + f as f64 * dt))
            .fold(f64::INFINITY, f64::min)
    }

    /// Least clearance (sampled) along edge `e` placed at `at`, starting `t` seconds ahead;
    /// and the edge's end on the stage.
    fn edge_clearance(
        &self,
        p: Option<&Performer>,
        params: &AvoidParams,
        e: u32,
        at: [f64; 3],
        t: f64,
    ) -> (f64, [f64; 3]) {
        let traj = &self.graph.edges[e as usize].annotations.trajectory;
        let last = traj.len() - 1;
        let dt = self.graph.frame_time;
        let mut closest = f64::INFINITY;
        // Beyond the first edge about every 0.1 s: a centimetre of error at walking pace, and
        // the lookahead's cost is in these samples.
        let stride = self.lookahead_stride;
        self.spend(last / stride + 1);
        for f in (0..=last).filter(|f| f % stride == 0 || *f == last) {
            let q = place(at, traj[f]);
            closest = closest.min(self.clear_at(p, params, q, t + f as f64 * dt));
        }
        (closest, place(at, traj[last]))
    }

    /// The largest closest approach to the performer that any walk from `node` (at `at`, `t`
    /// seconds ahead, `so_far` the closest approach until then) keeps until the horizon:
    /// best-first branch and bound. The closest approach so far bounds every continuation
    /// from above, so the first walk taken from the queue that reaches the horizon is the
    /// best. Values are capped at `SAFE_MARGIN` times the minimum distance: beyond it any
    /// walk will do, and ties go to the walk that reaches farthest ahead, so a safe walk is
    /// found by diving. Forced moves are followed at once; branching nodes spend `budget`,
    /// and when it runs out the best walk in the queue is finished greedily. Returns the
    /// clearance and the expansions used.
    #[allow(
        clippy::too_many_arguments,
        reason = "the search's starting state, passed as values so it allocates nothing else"
    )]
    fn best_clearance(
        &self,
        p: Option<&Performer>,
        params: &AvoidParams,
        node: u32,
        at: [f64; 3],
        t: f64,
        so_far: f64,
        budget: usize,
    ) -> (f64, usize) {
        use std::collections::BinaryHeap;
        let cap = params.min_distance * SAFE_MARGIN;
        let mut pool: Vec<(u32, [f64; 3])> = vec![(node, at)];
        let mut heap = BinaryHeap::from([(Ordered(so_far.min(cap)), Ordered(t), 0_usize)]);
        let mut used = 0;
        while let Some((Ordered(v), Ordered(t), id)) = heap.pop() {
            if t >= self.walk_horizon(params) {
                return (v, used);
            }
            let (node, at) = pool[id];
            if used == budget {
                // Out of budget: the queue's best is only an upper bound, so finish it
                // greedily (the clearest edge each time) to a walk that really exists.
                return (self.dive(p, params, node, at, t, v).min(cap), used);
            }
            used += 1;
            for e in self.graph.out_edges(node) {
                let (v, t, node, at) = self.extend(p, params, e, at, t, v);
                pool.push((node, at));
                heap.push((Ordered(v.min(cap)), Ordered(t), pool.len() - 1));
            }
        }
        (f64::NEG_INFINITY, used)
    }

    /// Walk edge `e` and the forced moves after it, until a branching node or the horizon:
    /// `(closest approach, time, node, end)`.
    fn extend(
        &self,
        p: Option<&Performer>,
        params: &AvoidParams,
        mut e: u32,
        mut at: [f64; 3],
        mut t: f64,
        mut v: f64,
    ) -> (f64, f64, u32, [f64; 3]) {
        loop {
            let (c, end) = self.edge_clearance(p, params, e, at, t);
            let edge = &self.graph.edges[e as usize];
            v = v.min(c);
            let frames = (edge.annotations.trajectory.len() - 1) as f64;
            t += frames * self.graph.frame_time;
            at = end;
            let mut next = self.graph.out_edges(edge.to);
            if !self.spend(0) {
                // The decision's work is spent: this walk ends here, as if at the horizon.
                return (v, t.max(self.walk_horizon(params)), edge.to, at);
            }
            if t >= self.walk_horizon(params) || next.len() != 1 {
                return (v, t, edge.to, at);
            }
            e = next.next().unwrap_or(e);
        }
    }

    /// The closest approach of the walk from `node` that takes the clearest next edge each
    /// time, until the horizon.
    fn dive(
        &self,
        p: Option<&Performer>,
        params: &AvoidParams,
        mut node: u32,
        mut at: [f64; 3],
        mut t: f64,
        mut v: f64,
    ) -> f64 {
        while t < self.walk_horizon(params) {
            let best = self
                .graph
                .out_edges(node)
                .map(|e| self.extend(p, params, e, at, t, v))
                .max_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let Some(step) = best else { break };
            (v, t, node, at) = step;
        }
        v
    }

    pub(in crate::sim) fn decide_avoid(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
    ) -> Decision {
        self.decide_clear(cands, params, None)
    }

    /// Keep clear of the performer (and the stage's edges): among the candidates that do,
    /// with the whole margin when some have it, the one `prefer` scores highest (ties at
    /// random), or one at random without it.
    pub(in crate::sim) fn decide_clear(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        prefer: Option<&[f64]>,
    ) -> Decision {
        self.decide_keeping(cands, params, prefer, true)
    }

    /// [`Sim::decide_clear`]; with `margin` false, `prefer` chooses among every candidate
    /// that keeps `min_distance`, those with the whole margin or not (a mode headed for a
    /// particular move must not be turned from it by a margin it does not need).
    pub(in crate::sim) fn decide_keeping(
        &mut self,
        cands: &[Candidate],
        params: &AvoidParams,
        prefer: Option<&[f64]>,
        margin: bool,
    ) -> Decision {
        if self.performer.is_none() && self.near.is_empty() {
            return self.decide_random_preferring(cands, "no performer: random walk", prefer);
        }
        let perf = self.performer;
        let perf = perf.as_ref();
        let age = perf.map_or(0.0, |p| (self.time() - p.time).max(0.0));
        let stale = perf.is_some() && age > params.stale_after;
        // A candidate is judged by the best clearance any continuation keeps over the next
        // `horizon` seconds: one short edge alone says little about where it leads.
        let mut left = AVOID_BUDGET;
        let scores: Vec<f64> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let first = self.clearance(perf, params, &c.path, 0.0);
                let end = c.path[c.path.len() - 1];
                let t = (c.path.len() - 1) as f64 * self.graph.frame_time;
                let node = self.graph.edges[c.edge as usize].to;
                let share = (left / (cands.len() - i)).max(AVOID_MIN_SHARE);
                let (v, used) = self.best_clearance(perf, params, node, end, t, first, share);
                left = left.saturating_sub(used);
                v
            })
            .collect();
        let safe: Vec<usize> = (0..cands.len())
            .filter(|&i| scores[i] >= params.min_distance)
            .collect();
        // Variety only among walks with the whole margin: a walk that keeps the distance by
        // centimetres leads into a corner the next performer step closes.
        let ample: Vec<usize> = safe
            .iter()
            .copied()
            .filter(|&i| scores[i] >= params.min_distance * SAFE_MARGIN - 1e-9)
            .collect();
        let lead = if stale {
            format!("performer stale ({age:.1} s old): avoiding its last position; ")
        } else {
            String::new()
        };
        let (chosen, reason) = if safe.is_empty() {
            // Nothing keeps clear: the walk that is back to clearance soonest, the shortfall
            // integrated over the walk (the farthest closest approach can be a walk that
            // stays near the performer for good, none of its moves leading away). Among other
            // dancers, who make way too, the shortfall is weighed down with time (1 / (1 + t)):
            // the next second's is the one sure to happen (8 dancers kept apart 89% of the
            // time against 84%; alone with the performer it turned `echo` from its answers).
            let md = params.min_distance;
            let crowd = !self.near.is_empty();
            let short = self.least_costs(cands, STAGE_LOOKAHEAD, &|_, q, t| {
                let s = (md - self.clear_at(perf, params, q, t)).max(0.0);
                if crowd { s / (1.0 + t) } else { s }
            });
            let best = short
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |(i, _)| i);
            (
                best,
                format!(
                    "{lead}no candidate keeps {md} m{}: clear soonest ({:.2} m s short)",
                    self.keeping_from(),
                    short[best]
                ),
            )
        } else {
            (
                match (ample.is_empty() || (!margin && prefer.is_some()), prefer) {
                    (false, _) => self.pick_preferred(&ample, prefer),
                    (true, Some(_)) => self.pick_preferred(&safe, prefer),
                    (true, None) => argmax(&scores),
                },
                format!(
                    "{lead}{} of {} candidates keep {} m{}",
                    safe.len(),
                    cands.len(),
                    params.min_distance,
                    self.keeping_from()
                ),
            )
        };
        self.decision(cands, scores, chosen, reason)
    }

    /// What the clearance is kept from, for a decision's reason: nothing when only the
    /// performer (and the stage).
    fn keeping_from(&self) -> String {
        match (self.performer.is_some(), self.near.len()) {
            (_, 0) => String::new(),
            (true, 1) => " from the performer and 1 dancer".into(),
            (true, n) => format!(" from the performer and {n} dancers"),
            (false, 1) => " from 1 dancer".into(),
            (false, n) => format!(" from {n} dancers"),
        }
    }
}
