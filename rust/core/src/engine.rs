//! The simulation: a deterministic, clock-free, fixed-timestep walk of a motion graph under
//! the three influences of the seed report (the database, the performer, the choreographer).
//!
//! One [`Sim::step`] advances one frame of the graph (`frame_time` seconds). At the end of an
//! edge (a decision point) the active mode chooses the next edge among the candidates; the
//! stage transform is composed with the edge's alignment so the dancer moves on without a jump.
//! Real time lives outside: callers run an accumulator and call `step` as often as needed.
//!
//! The same graph, seed and inputs (performer updates and mode changes at the same ticks) give
//! bit-identical output: there is no clock, no hash-order iteration and one seeded generator.

use std::sync::Arc;

use glam::{DVec3, Quat, Vec3};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::error::CoreError;
use crate::graph::{Floor, LocalPose, MotionGraph, wrap_angle};

/// The stage: a rectangle of the floor centred at the origin, in meters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stage {
    /// Extent along x.
    pub width: f64,
    /// Extent along z.
    pub depth: f64,
}

impl Default for Stage {
    fn default() -> Self {
        Stage {
            width: 8.0,
            depth: 6.0,
        }
    }
}

impl Stage {
    /// How far `(x, z)` is outside the stage, meters (0 inside).
    #[must_use]
    pub fn excess(&self, x: f64, z: f64) -> f64 {
        let dx = (x.abs() - self.width / 2.0).max(0.0);
        let dz = (z.abs() - self.depth / 2.0).max(0.0);
        len2(dx, dz)
    }
}

/// The performer as last measured: floor position and velocity at a simulation time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Performer {
    /// Floor position `(x, z)`, meters.
    pub position: [f64; 2],
    /// Floor velocity `(vx, vz)`, m/s.
    pub velocity: [f64; 2],
    /// Simulation time of the measurement, seconds.
    pub time: f64,
}

/// Parameters of the `avoid` rule, also used by `seek` to keep clear of the performer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidParams {
    /// Closest the dancer may come to the performer, meters.
    pub min_distance: f64,
    /// Seconds ahead the performer's position is extrapolated from its velocity, at most.
    pub horizon: f64,
    /// A measurement older than this (seconds) makes the performer stale: the dancer then
    /// avoids the last known position, standing still, and says so in its decisions.
    pub stale_after: f64,
}

impl Default for AvoidParams {
    fn default() -> Self {
        AvoidParams {
            min_distance: 1.0,
            horizon: 2.0,
            stale_after: 1.0,
        }
    }
}

/// Parameters of `seek`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeekParams {
    /// Distance from the target that counts as arrived, meters.
    pub radius: f64,
    /// Seconds of motion the search looks ahead.
    pub lookahead: f64,
    /// Partial paths the branch and bound may expand per decision (bounds its cost).
    pub max_expansions: usize,
    /// Keeping clear of the performer while seeking.
    pub avoid: AvoidParams,
}

impl Default for SeekParams {
    fn default() -> Self {
        SeekParams {
            radius: 0.5,
            lookahead: 4.0,
            max_expansions: 50,
            avoid: AvoidParams::default(),
        }
    }
}

/// The active behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// A seeded random walk that stays on the stage when it can.
    Random,
    /// Random among the candidates that keep clear of the performer.
    Avoid(AvoidParams),
    /// Reach the target, looking ahead with branch and bound.
    Seek(SeekParams),
    /// The caller decides (a Python plugin): `step` stops at decision points.
    External,
}

impl Mode {
    /// The mode's name as the registry knows it.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Random => "random",
            Mode::Avoid(_) => "avoid",
            Mode::Seek(_) => "seek",
            Mode::External => "external",
        }
    }
}

/// A candidate next edge with its predicted root path on the stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The edge.
    pub edge: u32,
    /// Stage `(x, z, heading)` at every frame of the edge and at its end.
    pub path: Vec<[f64; 3]>,
}

/// What a decision chose and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Tick at which it was taken.
    pub tick: u64,
    /// Mode that took it.
    pub mode: String,
    /// Candidate edges.
    pub candidates: Vec<u32>,
    /// One score per candidate (higher is better; its meaning depends on the mode).
    pub scores: Vec<f64>,
    /// Index into `candidates` of the choice.
    pub chosen: usize,
    /// A short human-readable reason.
    pub reason: String,
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepResult {
    /// One frame was advanced.
    Advanced,
    /// The current edge has ended and the mode is external: call [`Sim::choose`].
    NeedsDecision,
}

/// The dancer's pose on the stage at the current tick.
#[derive(Debug, Clone, PartialEq)]
pub struct StagePose {
    /// Global joint positions, meters, stage coordinates.
    pub positions: Vec<Vec3>,
    /// Global joint rotations.
    pub rotations: Vec<Quat>,
    /// Root position.
    pub root: DVec3,
    /// Root heading (yaw of its +Z axis), radians.
    pub heading: f64,
}

/// Root floor pose `(x, z, heading)` of a local pose after a stage transform.
fn root_pose(pose: &LocalPose, stage: &Floor) -> [f64; 3] {
    let t = stage.apply(pose.translations[0].as_dvec3());
    let fwd = pose.rotations[0] * Vec3::Z;
    let h = f64::from(fwd.x).atan2(f64::from(fwd.z));
    [t.x, t.z, wrap_angle(h + stage.theta)]
}

/// `origin ∘ local`: a point of an edge's start frame placed on the stage.
fn place(origin: [f64; 3], local: [f32; 3]) -> [f64; 3] {
    let (s, c) = origin[2].sin_cos();
    let (x, z) = (f64::from(local[0]), f64::from(local[1]));
    [
        origin[0] + x * c + z * s,
        origin[1] - x * s + z * c,
        wrap_angle(origin[2] + f64::from(local[2])),
    ]
}

/// Every how many frames paths are sampled for distances (plus their last point).
const SAMPLE: usize = 4;
/// Branching walks the avoid lookahead may expand per decision, shared by the candidates
/// (each gets an equal part of what is left; one that finds a safe walk early leaves its part
/// to the others). It bounds the cost of the worst decision, when nothing is safe.
const AVOID_BUDGET: usize = 128;
/// Fewest expansions a candidate gets, however many there are.
const AVOID_MIN_SHARE: usize = 8;
/// Fraction of the performer's extrapolated travel counted as uncertainty (a performer walking
/// a 1.5 m circle leaves a 2 s straight-line prediction by about a quarter of the way).
const SPREAD: f64 = 0.25;
/// Clearance, in minimum distances, beyond which the avoid lookahead stops telling walks apart.
const SAFE_MARGIN: f64 = 1.5;

/// The simulation of one virtual dancer.
#[derive(Debug, Clone)]
pub struct Sim {
    graph: Arc<MotionGraph>,
    /// The stage.
    pub stage: Stage,
    rng: Pcg64Mcg,
    tick: u64,
    edge: u32,
    frame: u32,
    transform: Floor,
    performer: Option<Performer>,
    target: Option<[f64; 2]>,
    mode: Mode,
    last: Option<Decision>,
    arrived: bool,
    max_speed: f64,
    /// Frames between samples of lookahead walks (about 0.1 s).
    lookahead_stride: usize,
}

impl Sim {
    /// A dancer on `graph`, starting on a random node (from `seed`) with its root at `start`
    /// `(x, z, heading)` on the stage.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for an empty graph or a stage that is not positive.
    pub fn new(
        graph: Arc<MotionGraph>,
        seed: u64,
        stage: Stage,
        start: [f64; 3],
    ) -> Result<Sim, CoreError> {
        if graph.edges.is_empty() {
            return Err(CoreError::InvalidArgument("the graph has no edges".into()));
        }
        if !(stage.width > 0.0 && stage.depth > 0.0) {
            return Err(CoreError::InvalidArgument(format!(
                "the stage must have a positive size, got {} x {} m",
                stage.width, stage.depth
            )));
        }
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        #[allow(clippy::cast_possible_truncation)]
        let edge = (rng.next_u64() % graph.edges.len() as u64) as u32;
        // The fastest net floor progress of any edge: a walk cannot close distance faster.
        let max_speed = graph
            .edges
            .iter()
            .map(|e| {
                let a = &e.annotations;
                len2(a.displacement[0], a.displacement[1]) / a.duration.max(1e-9)
            })
            .fold(0.05, f64::max);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let lookahead_stride = ((0.1 / graph.frame_time).round() as usize).max(1);
        let mut sim = Sim {
            graph,
            stage,
            rng,
            tick: 0,
            edge,
            frame: 0,
            transform: Floor::IDENTITY,
            performer: None,
            target: None,
            mode: Mode::Random,
            last: None,
            arrived: false,
            max_speed,
            lookahead_stride,
        };
        sim.place_at(start);
        Ok(sim)
    }

    /// Move the dancer so that its root is at `(x, z, heading)` now.
    pub fn place_at(&mut self, at: [f64; 3]) {
        let here = root_pose(
            &self
                .graph
                .edge_pose(self.edge as usize, self.frame as usize),
            &Floor::IDENTITY,
        );
        let theta = wrap_angle(at[2] - here[2]);
        let rot = Floor {
            theta,
            x0: 0.0,
            z0: 0.0,
        };
        let p = rot.apply(DVec3::new(here[0], 0.0, here[1]));
        self.transform = Floor {
            theta,
            x0: at[0] - p.x,
            z0: at[1] - p.z,
        };
    }

    /// The graph.
    #[must_use]
    pub fn graph(&self) -> &Arc<MotionGraph> {
        &self.graph
    }

    /// Ticks done.
    #[must_use]
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulation time, seconds.
    #[must_use]
    #[allow(clippy::cast_precision_loss)]
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.graph.frame_time
    }

    /// Current edge and frame within it.
    #[must_use]
    pub fn position(&self) -> (u32, u32) {
        (self.edge, self.frame)
    }

    /// The stage transform of the current edge.
    #[must_use]
    pub fn transform(&self) -> Floor {
        self.transform
    }

    /// The active mode.
    #[must_use]
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Switch modes; the motion goes on with the current edge, the new mode decides next.
    pub fn set_mode(&mut self, mode: Mode) {
        self.mode = mode;
        self.arrived = false;
    }

    /// The performer's latest measurement (`None` to forget it).
    pub fn set_performer(&mut self, performer: Option<Performer>) {
        self.performer = performer;
    }

    /// The performer as last set.
    #[must_use]
    pub fn performer(&self) -> Option<Performer> {
        self.performer
    }

    /// Seconds since the performer was measured, if known.
    #[must_use]
    pub fn performer_age(&self) -> Option<f64> {
        self.performer.map(|p| (self.time() - p.time).max(0.0))
    }

    /// The choreographer's target on the stage (`None` to clear it).
    pub fn set_target(&mut self, target: Option<[f64; 2]>) {
        self.target = target;
        self.arrived = false;
    }

    /// The target.
    #[must_use]
    pub fn target(&self) -> Option<[f64; 2]> {
        self.target
    }

    /// Whether `seek` has brought the root within its radius of the target.
    #[must_use]
    pub fn arrived(&self) -> bool {
        self.arrived
    }

    /// The last decision taken.
    #[must_use]
    pub fn last_decision(&self) -> Option<&Decision> {
        self.last.as_ref()
    }

    /// The pose at the current tick, on the stage.
    #[must_use]
    pub fn pose(&self) -> StagePose {
        let mut local = self
            .graph
            .edge_pose(self.edge as usize, self.frame as usize);
        local.transform(&self.transform);
        let (positions, rotations) = crate::fk::forward_kinematics_frame(
            &self.graph.skeleton,
            &local.rotations,
            &local.translations,
        );
        let fwd = rotations[0] * Vec3::Z;
        StagePose {
            root: positions[0].as_dvec3(),
            heading: f64::from(fwd.x).atan2(f64::from(fwd.z)),
            positions,
            rotations,
        }
    }

    /// Advance one frame. At the end of an edge the mode chooses the next one (or, with
    /// [`Mode::External`], the step stops there until [`Sim::choose`]).
    pub fn step(&mut self) -> StepResult {
        let len = self.graph.edges[self.edge as usize].frames;
        if self.frame + 1 < len {
            self.frame += 1;
            self.tick += 1;
            self.update_arrival();
            return StepResult::Advanced;
        }
        if self.mode == Mode::External {
            return StepResult::NeedsDecision;
        }
        let cands = self.candidates();
        let decision = match self.mode {
            Mode::Avoid(p) => self.decide_avoid(&cands, &p),
            Mode::Seek(p) => self.decide_seek(&cands, &p),
            Mode::Random | Mode::External => self.decide_random(&cands, "random walk"),
        };
        self.apply(&cands, decision);
        StepResult::Advanced
    }

    /// Take the external mode's choice: `chosen` indexes [`Sim::candidates`].
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if no decision is pending or `chosen` is out of range.
    pub fn choose(
        &mut self,
        chosen: usize,
        scores: Vec<f64>,
        mode: &str,
        reason: String,
    ) -> Result<(), CoreError> {
        let len = self.graph.edges[self.edge as usize].frames;
        if self.frame + 1 < len {
            return Err(CoreError::InvalidArgument(
                "no decision is pending: the current edge has frames left".into(),
            ));
        }
        let cands = self.candidates();
        if chosen >= cands.len() {
            return Err(CoreError::InvalidArgument(format!(
                "choice {chosen} is not one of the {} candidates",
                cands.len()
            )));
        }
        let d = Decision {
            tick: self.tick,
            mode: mode.to_string(),
            candidates: cands.iter().map(|c| c.edge).collect(),
            scores,
            chosen,
            reason,
        };
        self.apply(&cands, d);
        Ok(())
    }

    fn apply(&mut self, cands: &[Candidate], d: Decision) {
        let edge = &self.graph.edges[self.edge as usize];
        self.transform = self.transform.then_after(&edge.align);
        self.edge = cands[d.chosen].edge;
        self.frame = 0;
        self.tick += 1;
        self.last = Some(d);
        self.update_arrival();
    }

    fn update_arrival(&mut self) {
        if let (Mode::Seek(p), Some(t)) = (self.mode, self.target) {
            let local = self
                .graph
                .edge_pose(self.edge as usize, self.frame as usize);
            let r = root_pose(&local, &self.transform);
            if len2(r[0] - t[0], r[1] - t[1]) <= p.radius {
                self.arrived = true;
            }
        }
    }

    /// The candidates at the end of the current edge, with their predicted stage paths.
    #[must_use]
    pub fn candidates(&self) -> Vec<Candidate> {
        let edge = &self.graph.edges[self.edge as usize];
        let next = self.transform.then_after(&edge.align);
        self.graph
            .out_edges(edge.to)
            .map(|c| {
                let origin = root_pose(&self.graph.edge_pose(c as usize, 0), &next);
                let path = self.graph.edges[c as usize]
                    .annotations
                    .trajectory
                    .iter()
                    .map(|&p| place(origin, p))
                    .collect();
                Candidate { edge: c, path }
            })
            .collect()
    }

    /// Largest excess over the stage along a path (sampled).
    fn stage_excess(&self, path: &[[f64; 3]]) -> f64 {
        samples(path)
            .map(|p| self.stage.excess(p[0], p[1]))
            .fold(0.0, f64::max)
    }

    fn decision(
        &self,
        cands: &[Candidate],
        scores: Vec<f64>,
        chosen: usize,
        reason: String,
    ) -> Decision {
        Decision {
            tick: self.tick,
            mode: self.mode.name().to_string(),
            candidates: cands.iter().map(|c| c.edge).collect(),
            scores,
            chosen,
            reason,
        }
    }

    fn pick(&mut self, among: &[usize]) -> usize {
        #[allow(clippy::cast_possible_truncation)]
        among[(self.rng.next_u64() % among.len() as u64) as usize]
    }

    fn decide_random(&mut self, cands: &[Candidate], why: &str) -> Decision {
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

    /// Where the performer is predicted `t` seconds from now, as `[x, z, slack]`: the slack
    /// grows with the distance extrapolated (`SPREAD` of it), since a performer who turns
    /// leaves a straight-line prediction; clearances subtract it.
    fn performer_at(&self, p: &Performer, params: &AvoidParams, t: f64) -> [f64; 3] {
        let age = (self.time() - p.time).max(0.0);
        if age > params.stale_after {
            return [p.position[0], p.position[1], 0.0];
        }
        let dt = (age + t).min(params.horizon);
        let (dx, dz) = (p.velocity[0] * dt, p.velocity[1] * dt);
        [
            p.position[0] + dx,
            p.position[1] + dz,
            SPREAD * len2(dx, dz),
        ]
    }

    /// Closest approach to the performer along a path (sampled) that starts `t0` seconds
    /// from now, meters.
    fn clearance(&self, p: &Performer, params: &AvoidParams, path: &[[f64; 3]], t0: f64) -> f64 {
        let dt = self.graph.frame_time;
        samples_indexed(path)
            .map(|(f, q)| {
                #[allow(clippy::cast_precision_loss)]
                let w = self.performer_at(p, params, t0 + f as f64 * dt);
                len2(q[0] - w[0], q[1] - w[1]) - w[2]
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Closest approach (sampled, stage excess counted against it) along edge `e` placed at
    /// `at`, starting `t` seconds ahead; and the edge's end on the stage.
    fn edge_clearance(
        &self,
        p: &Performer,
        params: &AvoidParams,
        e: u32,
        at: [f64; 3],
        t: f64,
    ) -> (f64, [f64; 3]) {
        let traj = &self.graph.edges[e as usize].annotations.trajectory;
        let last = traj.len() - 1;
        let dt = self.graph.frame_time;
        let mut closest = f64::INFINITY;
        let mut excess = 0.0_f64;
        // Beyond the first edge about every 0.1 s: a centimetre of error at walking pace, and
        // the lookahead's cost is in these samples.
        let stride = self.lookahead_stride;
        for f in (0..=last).filter(|f| f % stride == 0 || *f == last) {
            let q = place(at, traj[f]);
            #[allow(clippy::cast_precision_loss)]
            let w = self.performer_at(p, params, t + f as f64 * dt);
            closest = closest.min(len2(q[0] - w[0], q[1] - w[1]) - w[2]);
            excess = excess.max(self.stage.excess(q[0], q[1]));
        }
        (closest - PENALTY * excess, place(at, traj[last]))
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
    #[allow(clippy::too_many_arguments)]
    fn best_clearance(
        &self,
        p: &Performer,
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
            if t >= params.horizon {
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
        p: &Performer,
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
            #[allow(clippy::cast_precision_loss)]
            let frames = (edge.annotations.trajectory.len() - 1) as f64;
            t += frames * self.graph.frame_time;
            at = end;
            let mut next = self.graph.out_edges(edge.to);
            if t >= params.horizon || next.len() != 1 {
                return (v, t, edge.to, at);
            }
            e = next.next().unwrap_or(e);
        }
    }

    /// The closest approach of the walk from `node` that takes the clearest next edge each
    /// time, until the horizon.
    fn dive(
        &self,
        p: &Performer,
        params: &AvoidParams,
        mut node: u32,
        mut at: [f64; 3],
        mut t: f64,
        mut v: f64,
    ) -> f64 {
        while t < params.horizon {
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

    fn decide_avoid(&mut self, cands: &[Candidate], params: &AvoidParams) -> Decision {
        let Some(perf) = self.performer else {
            return self.decide_random(cands, "no performer: random walk");
        };
        let age = (self.time() - perf.time).max(0.0);
        let stale = age > params.stale_after;
        // A candidate is judged by the best clearance any continuation keeps over the next
        // `horizon` seconds: one short edge alone says little about where it leads.
        let mut left = AVOID_BUDGET;
        let scores: Vec<f64> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let first = self.clearance(&perf, params, &c.path, 0.0)
                    - PENALTY * self.stage_excess(&c.path);
                let end = c.path[c.path.len() - 1];
                #[allow(clippy::cast_precision_loss)]
                let t = (c.path.len() - 1) as f64 * self.graph.frame_time;
                let node = self.graph.edges[c.edge as usize].to;
                let share = (left / (cands.len() - i)).max(AVOID_MIN_SHARE);
                let (v, used) = self.best_clearance(&perf, params, node, end, t, first, share);
                left = left.saturating_sub(used);
                v
            })
            .collect();
        let safe: Vec<usize> = (0..cands.len())
            .filter(|&i| scores[i] >= params.min_distance)
            .collect();
        let lead = if stale {
            format!("performer stale ({age:.1} s old): avoiding its last position; ")
        } else {
            String::new()
        };
        let (chosen, reason) = if safe.is_empty() {
            (
                argmax(&scores),
                format!(
                    "{lead}no candidate keeps {} m: farthest",
                    params.min_distance
                ),
            )
        } else {
            (
                self.pick(&safe),
                format!(
                    "{lead}{} of {} candidates keep {} m",
                    safe.len(),
                    cands.len(),
                    params.min_distance
                ),
            )
        };
        self.decision(cands, scores, chosen, reason)
    }

    fn decide_seek(&mut self, cands: &[Candidate], params: &SeekParams) -> Decision {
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

/// Seconds of cost per meter off the stage or inside the performer's clearance.
const PENALTY: f64 = 10.0;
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
/// the lookahead) taken from the queue wins; the expansion cap bounds the work, and when it
/// runs out the walk that came closest leads.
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
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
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
        len2(p[0] - self.target[0], p[1] - self.target[1])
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
            #[allow(clippy::cast_precision_loss)]
            t: w.t + frames as f64 * dt,
            first,
            arrived: w.arrived,
            closest: w.closest,
            penalty: w.penalty,
        };
        let perf = self.sim.performer;
        for &(f, p) in samples {
            #[allow(clippy::cast_precision_loss)]
            let t = w.t + f as f64 * dt;
            let d = self.dist(&p);
            next.closest = next.closest.min(d);
            if next.arrived.is_none() && d <= self.params.radius {
                next.arrived = Some(t);
            }
            next.penalty = next.penalty.max(self.sim.stage.excess(p[0], p[1]));
            if let Some(pf) = &perf {
                let a = &self.params.avoid;
                let q = self.sim.performer_at(pf, a, t);
                next.penalty = next
                    .penalty
                    .max(a.min_distance + q[2] - len2(p[0] - q[0], p[1] - q[1]));
            }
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
            if expansions >= self.params.max_expansions {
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
                while !self.complete(&w) && g.out_edges(w.node).len() == 1 {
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

/// An `f64` ordered by `total_cmp`, for the search queue.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ordered(f64);

impl Eq for Ordered {}

impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Length of a floor vector. `sqrt` is correctly rounded on every platform (libm's `hypot` is
/// not), so runs stay bit-identical across machines; stage distances never overflow.
fn len2(x: f64, z: f64) -> f64 {
    (x * x + z * z).sqrt()
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(bi, bv), (i, &x)| {
            if x > bv { (i, x) } else { (bi, bv) }
        })
        .0
}

fn samples(path: &[[f64; 3]]) -> impl Iterator<Item = &[f64; 3]> {
    samples_indexed(path).map(|(_, p)| p)
}

fn samples_indexed(path: &[[f64; 3]]) -> impl Iterator<Item = (usize, &[f64; 3])> {
    let last = path.len().saturating_sub(1);
    path.iter()
        .enumerate()
        .filter(move |(i, _)| i % SAMPLE == 0 || *i == last)
}
