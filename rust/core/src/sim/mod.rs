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
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

use glam::{DVec3, Quat, Vec3};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::analysis::qualities::Qualities;
use crate::body::floor::{Floor, wrap_angle};
use crate::error::{CoreError, shown};
use crate::graph::locker::{FootLock, FootLocker};
use crate::graph::{Carrier, LocalPose, MotionGraph};

mod ensemble;
pub use ensemble::{Commitments, Committed, MAX_DANCERS, NEIGHBOUR_SPREAD};
pub mod modes;

mod steer;
pub use steer::GUARD_INSET;
pub mod tuning;
use modes::Memories;
pub use modes::{Recognised, SWITCH_AFTER};
pub use tuning::{PERFORMER_HISTORY_STEP, PERFORMER_MEMORY, STAGE_TOLERANCE};
pub mod warp;

pub use modes::{
    AvoidParams, MODES, Mode, ModeSpec, MusicParams, ParamSpec, SeekParams, StyleParams,
};
pub use warp::MusicReading;
use warp::PhaseLock;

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
    /// Where the audience is, a unit direction `(x, z)` on the floor: downstage is +Z. Facing
    /// the house (+Z, Y up, right-handed), a dancer's left is +X: stage left is +X, stage
    /// right -X. Every view marks the stage from this one fact.
    pub const DOWNSTAGE: [f64; 2] = [0.0, 1.0];

    /// The sides a stage may have, meters: a rehearsal room's corner to an arena. Outside it
    /// a number is a typo (or an attack): no view could draw it, no walk could cross it.
    pub const SIDE_RANGE: (f64, f64) = (0.5, 500.0);

    /// Farthest a dancer may start from the stage's centre along either axis, meters (in
    /// the wings is fine; a kilometre away is a typo).
    pub const START_REACH: f64 = 1000.0;

    /// A stage of `width` x `depth` meters, each side within [`Stage::SIDE_RANGE`].
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] naming the side out of range.
    pub fn new(width: f64, depth: f64) -> Result<Stage, CoreError> {
        let (lo, hi) = Self::SIDE_RANGE;
        for (what, v) in [("width", width), ("depth", depth)] {
            if !(lo..=hi).contains(&v) {
                return Err(CoreError::InvalidArgument(format!(
                    "the stage's {what} is {} m; a stage's sides are {lo} to {hi} m",
                    crate::error::shown(v)
                )));
            }
        }
        Ok(Stage { width, depth })
    }

    /// How far `(x, z)` is inside the stage from its nearest edge, meters (negative
    /// outside: minus the distance to the stage).
    #[must_use]
    pub fn inside(&self, x: f64, z: f64) -> f64 {
        let excess = self.excess(x, z);
        if excess > 0.0 {
            -excess
        } else {
            (self.width / 2.0 - x.abs()).min(self.depth / 2.0 - z.abs())
        }
    }

    /// How far `(x, z)` is outside the stage, meters (0 inside).
    #[must_use]
    pub fn excess(&self, x: f64, z: f64) -> f64 {
        let dx = (x.abs() - self.width / 2.0).max(0.0);
        let dz = (z.abs() - self.depth / 2.0).max(0.0);
        floor_length(dx, dz)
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
#[derive(Debug, Clone, PartialEq, Default)]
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

/// Root (the carrier's) floor pose `(x, z, heading)` of a local pose after a stage transform.
fn root_pose(pose: &LocalPose, carrier: &Carrier, stage: &Floor) -> [f64; 3] {
    let (t, q) = carrier.world(pose);
    let t = stage.apply(t.as_dvec3());
    let fwd = q * Vec3::Z;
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

/// Where the dancer is within the music, in a measure-synchronous graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Meter {
    /// Measures completed since the start.
    pub measure: u64,
    /// Position within the current measure, 0 (the downbeat) to 1.
    pub phase: f64,
    /// Beats per measure, when the graph was built from music.
    pub beats: Option<u32>,
    /// The current beat within the measure, 0 for the downbeat (with `beats`).
    pub beat: Option<u32>,
}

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
    /// The velocity last estimated from two measurements (kept for a repeat in one tick).
    estimated_velocity: [f64; 2],
    target: Option<[f64; 2]>,
    mode: Mode,
    last: Option<Decision>,
    arrived: bool,
    max_speed: f64,
    /// Frames between samples of lookahead walks (about 0.1 s).
    lookahead_stride: usize,
    /// Path samples the current decision's search has evaluated (see [`WORK_BUDGET`]).
    work: Work,
    work_budget: usize,
    /// Edges started in the last `tuning::RECENT` seconds, with their start times.
    recent: std::collections::VecDeque<(u32, f64)>,
    /// Foot locking along the walk, advanced once per frame played.
    feet: FootLocker,
    /// The pose of the current frame (the latest played), feet held.
    head: StagePose,
    /// The pose of the frame played before it.
    prev: StagePose,
    /// How far the pose shown lags behind `head`, in frames (0 to 1; 0 but under a warp).
    lag: f64,
    /// The pose `lag` frames before `head` (what [`Sim::pose`] shows when `lag` > 0).
    between: Option<StagePose>,
    /// The phase lock: the playback rate and the music it follows.
    lock: PhaseLock,
    /// A tick has begun (its rate applied) and waits for a decision to finish.
    in_tick: bool,
    /// Frames played by the tick in progress.
    played_in_tick: u32,
    /// Edges begun since the start (measures, in a measure-synchronous graph).
    started: u64,
    /// The median edge's seconds (how far lookaheads must see to pass a typical edge).
    edge_seconds: f64,
    /// How the performer moves, as the engine last measured it.
    performer_qualities: Option<Qualities>,
    /// The performer's qualities over the last [`PERFORMER_MEMORY`] seconds (every
    /// [`PERFORMER_HISTORY_STEP`]): the ranges `mirror` and `contrast` read them against, and the
    /// history plugins are given.
    performer_memory: std::collections::VecDeque<(f64, Qualities)>,
    /// Which way the performer's body faces, as their pose last told it (radians).
    performer_heading: Option<f64>,
    /// How far the database skeleton's front turns from its root's +Z (radians): what the
    /// lookaheads add to a path's root heading.
    front: f64,
    /// How far the shown body is turned about its root from the move's own heading
    /// (radians): `partner` turns it toward the performer (its `turn` rate), every other
    /// mode back to 0. The root's path is the move's, so what the searches plan holds.
    turn: f64,
    /// The database skeleton's body, which reads the shown pose's front.
    body: crate::analysis::qualities::Body,
    /// The performer's skeleton, when the engine told it: their poses' qualities and front.
    performer_tracker: Option<crate::analysis::qualities::QualityTracker>,
    /// The performer's recent landmarks, read for their phrases (`echo`).
    phrases: Option<crate::analysis::phrases::PhraseRecorder>,
    /// What the built-in modes remember, each mode's in its own type (`modes/`).
    memory: Memories,
    /// The gestures the performer's poses are read for, and their refractory seconds.
    gesture_set: Option<(Vec<crate::analysis::gesture::GestureTemplate>, f64)>,
    /// Their spotter, on the performer's body (when both are known).
    spotter: Option<crate::analysis::gesture::GestureSpotter>,
    /// The current edge's root path on the stage, sampled (see [`Sim::committed`]).
    committed_points: Arc<Vec<[f64; 2]>>,
    /// The other dancers of an ensemble, as last told.
    neighbours: Vec<Committed>,
    /// Those the decision in progress looks at, each with the floor box its commitment spans
    /// (see `ensemble.rs`).
    near: Vec<(Committed, [f64; 4])>,
    /// Where the current frame puts the carrier on the floor, before the body's turn and the
    /// foot locker: the path's own point, which the slide reads (so neither changes it).
    path_root: [f64; 2],
    /// How fast the path slides now, m/s on the floor (see `steer.rs`).
    slide: [f64; 2],
    /// How fast the moves alone carry the path now, m/s on the floor (what the stage guard
    /// must cancel near an edge).
    moves_velocity: [f64; 2],
    /// The stage kept: `[past the edge now, most ever, seconds past it]`, meters and seconds,
    /// read from the root shown.
    off_stage: [f64; 3],
    /// The transform's translation when the current edge was committed: what it has slid
    /// since is added to the commitment.
    committed_at: [f64; 2],
    /// The ensemble's other dancers near enough to slide from, as sensed this tick:
    /// `[x, z, vx, vz]`.
    crowd: Vec<[f64; 4]>,
}

/// A counter the searches bump through `&self` (atomic, not a `Cell`, only so a `Sim` stays
/// `Sync`: one thread decides at a time, so relaxed ordering is enough).
#[derive(Debug, Default)]
struct Work(AtomicUsize);

impl Clone for Work {
    fn clone(&self) -> Self {
        Work(AtomicUsize::new(self.0.load(Relaxed)))
    }
}

/// Path samples one decision's lookahead may evaluate, whatever the parameters and the graph
/// (short edges, long horizons, many choices): the hard bound on a decision's time, about
/// 5 ms on one core at ~100 ns a sample with its search. Ordinary decisions on the salsa
/// graph use about 2% of it (`benches/engine.py` prints it); a search that runs out answers
/// with the best walk it has.
pub const WORK_BUDGET: usize = 50_000;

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
        let stage = Stage::new(stage.width, stage.depth)?;
        let reach = Stage::START_REACH;
        if !(start[0].abs() <= reach && start[1].abs() <= reach && start[2].is_finite()) {
            let [x, z, h] = start.map(crate::error::shown);
            return Err(CoreError::InvalidArgument(format!(
                "the start ({x}, {z}, heading {h}) must be finite, within {reach} m of the \
                 stage's centre"
            )));
        }
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let edge = (rng.next_u64() % graph.edges.len() as u64) as u32;
        // The fastest net floor progress of any edge: a walk cannot close distance faster.
        let max_speed = graph
            .edges
            .iter()
            .map(|e| {
                let a = &e.annotations;
                floor_length(a.displacement[0], a.displacement[1]) / a.duration.max(1e-9)
            })
            .fold(0.05, f64::max);
        let lookahead_stride = ((0.1 / graph.frame_time).round() as usize).max(1);
        let feet = FootLocker::new(FootLock::default(), &graph);
        let mut seconds: Vec<f64> = graph.edges.iter().map(|e| e.annotations.duration).collect();
        seconds.sort_by(f64::total_cmp);
        let edge_seconds = seconds[seconds.len() / 2];
        let body =
            crate::analysis::qualities::Body::of_skeleton(&graph.skeleton, graph.carrier().joint);
        let memory = Memories::new(&graph);
        let mut sim = Sim {
            graph,
            stage,
            rng,
            tick: 0,
            edge,
            frame: 0,
            transform: Floor::IDENTITY,
            performer: None,
            estimated_velocity: [0.0; 2],
            target: None,
            mode: Mode::Random,
            last: None,
            arrived: false,
            max_speed,
            lookahead_stride,
            work: Work::default(),
            work_budget: WORK_BUDGET,
            recent: std::collections::VecDeque::new(),
            feet,
            head: StagePose::default(),
            prev: StagePose::default(),
            lag: 0.0,
            between: None,
            lock: PhaseLock::default(),
            in_tick: false,
            played_in_tick: 0,
            started: 0,
            edge_seconds,
            performer_qualities: None,
            performer_memory: std::collections::VecDeque::new(),
            performer_heading: None,
            front: 0.0,
            turn: 0.0,
            body,
            performer_tracker: None,
            phrases: None,
            memory,
            gesture_set: None,
            spotter: None,
            committed_points: Arc::new(Vec::new()),
            neighbours: Vec::new(),
            near: Vec::new(),
            path_root: [0.0; 2],
            slide: [0.0; 2],
            moves_velocity: [0.0; 2],
            off_stage: [0.0; 3],
            committed_at: [0.0; 2],
            crowd: Vec::new(),
        };
        sim.front = sim.graph.front_offset();
        sim.place_at(start);
        Ok(sim)
    }

    /// Move the dancer so that its root is at `(x, z, heading)` now.
    pub fn place_at(&mut self, at: [f64; 3]) {
        let here = root_pose(
            &self
                .graph
                .edge_pose(self.edge as usize, self.frame as usize),
            self.graph.carrier(),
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
        // A jump: no foot stays where it was, and the path is where it was put (the stage
        // guard brings a dancer placed in the wings on at its pace, not at once).
        self.feet.reset();
        self.path_root = [at[0], at[1]];
        self.moves_velocity = [0.0; 2];
        self.replay_frame();
        self.commit();
    }

    /// Where feet are held (see [`crate::graph::locker`]); changing it lets go of every lock.
    pub fn set_foot_lock(&mut self, mode: FootLock) {
        self.feet = FootLocker::new(mode, &self.graph);
        self.replay_frame();
    }

    /// Show the current frame afresh after a jump: nothing to interpolate from (the frame
    /// before it is taken as itself; the playback position stays).
    fn replay_frame(&mut self) {
        self.render_head();
        self.prev.clone_from(&self.head);
        self.between = None;
    }

    /// Where feet are held.
    #[must_use]
    pub fn foot_lock(&self) -> FootLock {
        self.feet.mode()
    }

    /// The feet held now (bit `i` for leg `i` of the graph's legs).
    #[must_use]
    pub fn feet_locked(&self) -> u8 {
        self.feet.locked()
    }

    /// Play the current frame: advance foot locking by it and keep its pose as the head.
    fn play_frame(&mut self) {
        std::mem::swap(&mut self.prev, &mut self.head);
        self.turn = self.next_turn();
        self.slide_frame(self.graph.frame_time / self.lock.rate.max(1e-3));
        self.render_head();
    }

    fn render_head(&mut self) {
        let (e, f) = (self.edge as usize, self.frame as usize);
        let mut local = self.graph.edge_pose(e, f);
        let carrier = self.graph.carrier();
        carrier.transform(&mut local, &self.transform);
        let (mut at, _) = carrier.world(&local);
        let (hw, hd) = (
            self.stage.width / 2.0 + STAGE_TOLERANCE,
            self.stage.depth / 2.0 + STAGE_TOLERANCE,
        );
        let (x, z) = (f64::from(at.x), f64::from(at.z));
        let was_on = self.path_root[0].abs() <= hw && self.path_root[1].abs() <= hd;
        if was_on && (x.abs() > hw || z.abs() > hd) {
            // (A dancer that starts in the wings is brought on by the guard's slide, not
            // moved there at once.)
            let (cx, cz) = (x.clamp(-hw, hw), z.clamp(-hd, hd));
            // The last resort of the stage guarantee: the path moved back to the line.
            self.transform.x0 += cx - x;
            self.transform.z0 += cz - z;
            local = self.graph.edge_pose(e, f);
            carrier.transform(&mut local, &self.transform);
            at = carrier.world(&local).0;
        }
        let root = [f64::from(at.x), f64::from(at.z)];
        let dt = self.graph.frame_time / self.lock.rate.max(1e-3);
        // The moves' own floor velocity: the path's step less what the slide added (none
        // across a jump: the start, a placement, an edge that begins elsewhere).
        let v = [
            (root[0] - self.path_root[0]) / dt - self.slide[0],
            (root[1] - self.path_root[1]) / dt - self.slide[1],
        ];
        self.moves_velocity = if floor_length(v[0], v[1]) < 10.0 {
            v
        } else {
            [0.0; 2]
        };
        self.path_root = root;
        if self.turn != 0.0 {
            carrier.transform(
                &mut local,
                &Floor::about(self.turn, at.x.into(), at.z.into()),
            );
        }
        let (positions, rotations) = self.feet.apply(&self.graph, e, f, &mut local);
        let c = self.graph.carrier().joint;
        let fwd = rotations[c] * Vec3::Z;
        self.head = StagePose {
            root: positions[c].as_dvec3(),
            heading: f64::from(fwd.x).atan2(f64::from(fwd.z)),
            positions,
            rotations,
        };
    }

    /// How the stage is kept: `(meters past its edge now, the most ever, seconds spent past
    /// it)`, from the root shown at each tick.
    #[must_use]
    pub fn off_stage(&self) -> (f64, f64, f64) {
        (self.off_stage[0], self.off_stage[1], self.off_stage[2])
    }

    /// The graph.
    #[must_use]
    pub fn graph(&self) -> &Arc<MotionGraph> {
        &self.graph
    }

    /// Edges begun since the start: each is one decision taken.
    #[must_use]
    pub fn edges_started(&self) -> u64 {
        self.started
    }

    /// Ticks done.
    #[must_use]
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulation time, seconds.
    #[must_use]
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
        if matches!(mode, Mode::Music(_) | Mode::Mirror(_) | Mode::Contrast(_)) {
            self.energy_plan();
        }
        if matches!(mode, Mode::Mirror(_) | Mode::Contrast(_)) {
            self.quality_match();
        }
        if let Mode::Echo(p) = mode {
            self.echo_index(p.window);
        }
        if let Mode::Style(p) = mode {
            self.style_plan(p.window);
            self.recognise_style();
        }
    }

    /// The performer's latest measurement (`None` to forget it).
    pub fn set_performer(&mut self, performer: Option<Performer>) {
        self.performer = performer;
    }

    /// The performer measured now at floor position `(x, z)`. Without a `velocity` it is
    /// estimated from the previous measurement (two in one tick keep the last estimate; the
    /// first one is taken as standing still).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if a value is not finite (the last measurement stays).
    pub fn observe_performer(
        &mut self,
        position: [f64; 2],
        velocity: Option<[f64; 2]>,
    ) -> Result<(), CoreError> {
        if !position
            .iter()
            .chain(velocity.iter().flatten())
            .all(|v| v.is_finite())
        {
            return Err(CoreError::InvalidArgument(format!(
                "performer values must be finite, got position {position:?} velocity {velocity:?}"
            )));
        }
        let now = self.time();
        let velocity = velocity.unwrap_or_else(|| match self.performer {
            Some(prev) if now > prev.time => {
                let dt = now - prev.time;
                [
                    (position[0] - prev.position[0]) / dt,
                    (position[1] - prev.position[1]) / dt,
                ]
            }
            Some(_) => self.estimated_velocity,
            None => [0.0; 2],
        });
        self.estimated_velocity = velocity;
        self.performer = Some(Performer {
            position,
            velocity,
            time: now,
        });
        Ok(())
    }

    /// Seconds after which a performer measurement is stale: the active mode's `stale_after`,
    /// or the table's default for modes that do not keep clear of the performer.
    #[must_use]
    pub fn stale_after(&self) -> f64 {
        self.mode
            .avoid()
            .map_or(AvoidParams::default().stale_after, |a| a.stale_after)
    }

    /// Whether the performer's last measurement is stale (`None` when there is none).
    #[must_use]
    pub fn performer_stale(&self) -> Option<bool> {
        self.performer_age().map(|age| age > self.stale_after())
    }

    /// Where the dancer is in the music of a measure-synchronous graph (`None` in a free
    /// graph): every edge of such a graph is one measure long, so edges count measures and
    /// the frame shown within the edge is the phase.
    #[must_use]
    pub fn meter(&self) -> Option<Meter> {
        let frames = self.graph.info.measure_frames? as f64;
        let shown = f64::from(self.frame) - self.lag;
        // Shown a fraction before the edge's first frame: the end of the previous measure.
        let (measure, phase) = if shown >= 0.0 {
            (self.started, shown / frames)
        } else {
            (self.started.saturating_sub(1), (frames + shown) / frames)
        };
        let phase = phase.clamp(0.0, 1.0 - f64::EPSILON);
        let beats = self.graph.info.measure_beats;
        Some(Meter {
            measure,
            phase,
            beats,
            beat: beats.map(|b| ((phase * f64::from(b)).floor() as u32).min(b - 1)),
        })
    }

    /// How the performer moves now (`None` to forget it): what `mirror` and `contrast`
    /// answer.
    pub fn set_performer_qualities(&mut self, qualities: Option<Qualities>) {
        self.performer_qualities = qualities.filter(|q| q.to_array().iter().all(|v| v.is_finite()));
        let now = self.time();
        if let Some(q) = self.performer_qualities {
            if self
                .performer_memory
                .back()
                .is_none_or(|b| now - b.0 >= PERFORMER_HISTORY_STEP - 1e-9)
            {
                self.performer_memory.push_back((now, q));
                self.recognise_style();
            }
        }
        while self
            .performer_memory
            .front()
            .is_some_and(|f| now - f.0 > PERFORMER_MEMORY)
        {
            self.performer_memory.pop_front();
        }
    }

    /// The gestures to spot in the performer's poses (`None` for none), none firing within
    /// `refractory` seconds of another. They are read once the performer's body is known.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a refractory time that is negative or not finite,
    /// or a performer body that does not name a head, hands and feet (nothing is changed).
    pub fn set_gestures(
        &mut self,
        gestures: Option<(Vec<crate::analysis::gesture::GestureTemplate>, f64)>,
    ) -> Result<(), CoreError> {
        let before = std::mem::replace(&mut self.gesture_set, gestures);
        match self.make_spotter_checked() {
            Ok(s) => {
                self.spotter = s;
                Ok(())
            }
            Err(e) => {
                self.gesture_set = before;
                Err(e)
            }
        }
    }

    fn make_spotter_checked(
        &self,
    ) -> Result<Option<crate::analysis::gesture::GestureSpotter>, CoreError> {
        let (Some((templates, refractory)), Some(tracker)) =
            (&self.gesture_set, &self.performer_tracker)
        else {
            if let Some((_, r)) = &self.gesture_set {
                if !(r.is_finite() && *r >= 0.0) {
                    return Err(CoreError::InvalidArgument(format!(
                        "a refractory time of {r} s"
                    )));
                }
            }
            return Ok(None);
        };
        crate::analysis::gesture::GestureSpotter::new(
            tracker.body().clone(),
            templates.clone(),
            *refractory,
        )
        .map(Some)
    }

    /// The spotter for a new performer body: none when that body cannot be read for
    /// gestures (its qualities still can).
    fn make_spotter(&self) -> Option<crate::analysis::gesture::GestureSpotter> {
        self.make_spotter_checked().ok().flatten()
    }

    /// The performer body's pelvis, head, hands and feet (joint indices), when it names them.
    #[must_use]
    pub fn performer_landmarks(&self) -> Option<[usize; 6]> {
        self.performer_tracker.as_ref()?.body().landmarks
    }

    /// Whether gestures are being read (templates given and a performer body that names a
    /// head, hands and feet).
    #[must_use]
    pub fn reads_gestures(&self) -> bool {
        self.spotter.is_some()
    }

    /// The performer's pose at `t` seconds on the gesture clock (which goes on while the
    /// show is paused, so a gesture can resume it): the gesture it completes, if one fires.
    /// `None` without gestures or a body that names a head, hands and feet.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a pose of another number of joints or with a value
    /// that is not finite, or a time that is not finite (nothing is changed).
    pub fn observe_gesture(
        &mut self,
        t: f64,
        pose: &[Vec3],
    ) -> Result<Option<crate::analysis::gesture::Detection>, CoreError> {
        let Some(spotter) = self.spotter.as_mut() else {
            return Ok(None);
        };
        if !t.is_finite() || pose.iter().any(|p| !p.is_finite()) {
            return Err(CoreError::InvalidArgument(
                "the performer's pose or its time is not finite".into(),
            ));
        }
        let joints = self
            .performer_tracker
            .as_ref()
            .map_or(0, |tr| tr.body().joints);
        if pose.len() != joints {
            return Err(CoreError::InvalidArgument(format!(
                "a pose of {} joints for a performer body of {joints}",
                pose.len()
            )));
        }
        Ok(spotter.observe(t, pose))
    }

    /// The performer's qualities remembered over the last `seconds`, oldest first.
    pub fn performer_history(&self, seconds: f64) -> impl Iterator<Item = &(f64, Qualities)> {
        let now = self.time();
        self.performer_memory
            .iter()
            .filter(move |m| now - m.0 <= seconds + 1e-9)
    }

    /// The performer's skeleton (`None` to forget it), their qualities smoothed over
    /// `window` seconds: from then on [`Sim::observe_performer_pose`] reads each pose's
    /// qualities, front and phrase.
    pub fn set_performer_body(
        &mut self,
        body: Option<crate::analysis::qualities::Body>,
        window: f64,
    ) {
        self.phrases = body
            .clone()
            .and_then(|b| crate::analysis::phrases::PhraseRecorder::new(b, tuning::PHRASE_MEMORY));
        self.performer_tracker =
            body.map(|b| crate::analysis::qualities::QualityTracker::new(b, window));
        self.spotter = self.make_spotter();
        // Another skeleton's qualities do not compare with these.
        self.performer_memory.clear();
        self.memory.style.recognised = None;
        self.set_performer_qualities(None);
        self.set_performer_heading(None);
    }

    /// The performer's pose now (global positions in the order of the body's joints): its
    /// qualities (returned), front and phrase. `None` without a body.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a pose of another number of joints or with a value
    /// that is not finite (nothing is changed).
    pub fn observe_performer_pose(
        &mut self,
        pose: &[Vec3],
    ) -> Result<Option<Qualities>, CoreError> {
        let now = self.time();
        let Some(tracker) = self.performer_tracker.as_mut() else {
            return Ok(None);
        };
        let joints = tracker.body().joints;
        if pose.len() != joints {
            return Err(CoreError::InvalidArgument(format!(
                "a pose of {} joints for a performer body of {joints}",
                pose.len()
            )));
        }
        if pose.iter().any(|p| !p.is_finite()) {
            return Err(CoreError::InvalidArgument(
                "the performer's pose has a value that is not finite".into(),
            ));
        }
        let q = tracker.observe(now, pose);
        let heading = tracker.heading();
        if let Some(r) = self.phrases.as_mut() {
            r.observe(now, pose);
        }

        self.set_performer_qualities(Some(q));
        self.set_performer_heading(heading);
        Ok(self.performer_qualities)
    }

    /// Which way the performer's body faces (radians, [`crate::analysis::qualities::Body::heading`];
    /// `None` to forget it): what the facing relation reads.
    pub fn set_performer_heading(&mut self, heading: Option<f64>) {
        self.performer_heading = heading.filter(|h| h.is_finite());
    }

    /// Which way the performer's body faces (radians, as [`Sim::set_performer_heading`]
    /// keeps it), when their pose has told it.
    #[must_use]
    pub fn performer_heading(&self) -> Option<f64> {
        self.performer_heading
    }

    /// The music the phase lock follows (`None`: the recorded tempo). Only a
    /// measure-synchronous graph is warped; in a free graph the music is only known.
    pub fn set_music(&mut self, music: Option<MusicReading>) {
        self.lock.music = music;
    }

    /// The music as last set.
    #[must_use]
    pub fn music(&self) -> Option<MusicReading> {
        self.lock.music
    }

    /// The playback-rate band of the phase lock: the rate stays within `1 ± band`.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a band outside 0 to [`warp::MAX_WARP_BAND`].
    pub fn set_warp_band(&mut self, band: f64) -> Result<(), CoreError> {
        self.lock.band = PhaseLock::check_band(band)?;
        Ok(())
    }

    /// The playback-rate band.
    #[must_use]
    pub fn warp_band(&self) -> f64 {
        self.lock.band
    }

    /// The playback rate of the last tick: frames of the recording per tick (1 unwarped).
    #[must_use]
    pub fn warp(&self) -> f64 {
        self.lock.rate
    }

    /// Whether the phase lock follows the music: a measure-synchronous graph and a clock
    /// confident enough ([`warp::LOCK_CONFIDENCE`]).
    #[must_use]
    pub fn phase_locked(&self) -> bool {
        self.graph.info.measure_frames.is_some()
            && self
                .lock
                .music
                .is_some_and(|m| m.confidence >= warp::LOCK_CONFIDENCE)
    }

    /// How far the dancer's measure is ahead of the music's now, in seconds of the music
    /// (negative: behind), when a measure-synchronous graph has music to follow.
    #[must_use]
    pub fn phase_error(&self) -> Option<f64> {
        let (m, meter) = (self.lock.music?, self.meter()?);
        Some(warp::wrap_phase(meter.phase - m.phase_at(self.time())) * m.period)
    }

    /// The dancer's phase and the recorded measure's seconds, in a measure-synchronous graph.
    fn dancer_phase(&self) -> Option<(f64, f64)> {
        let frames = self.graph.info.measure_frames?;
        Some((self.meter()?.phase, frames as f64 * self.graph.frame_time))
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
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a target not finite or off the stage (the guard
    /// keeps the dancer on it, so one there could never be reached); the target is kept.
    pub fn set_target(&mut self, target: Option<[f64; 2]>) -> Result<(), CoreError> {
        if let Some([x, z]) = target {
            if !(x.is_finite() && z.is_finite()) {
                return Err(CoreError::InvalidArgument(
                    "the target must be finite".to_string(),
                ));
            }
            if self.stage.excess(x, z) > 0.0 {
                let (w, d) = (self.stage.width / 2.0, self.stage.depth / 2.0);
                return Err(CoreError::InvalidArgument(format!(
                    "the target ({}, {}) is off the {} x {} m stage (x from {} to {}, z from {} \
                     to {})",
                    shown(x),
                    shown(z),
                    shown(self.stage.width),
                    shown(self.stage.depth),
                    shown(-w),
                    shown(w),
                    shown(-d),
                    shown(d)
                )));
            }
        }
        self.target = target;
        self.arrived = false;
        Ok(())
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

    /// The pose at the current tick, on the stage, feet held as the foot lock says (between
    /// the two latest frames under a warp).
    #[must_use]
    pub fn pose(&self) -> &StagePose {
        self.between.as_ref().unwrap_or(&self.head)
    }

    /// Advance one tick: one frame, or the warp's rate of frames under a phase lock. At the
    /// end of an edge the mode chooses the next one (or, with [`Mode::External`], the step
    /// stops there until [`Sim::choose`], which finishes the tick).
    pub fn step(&mut self) -> StepResult {
        self.begin_tick();
        self.advance()
    }

    /// Start a tick (once, however many calls it takes to finish): set its rate.
    fn begin_tick(&mut self) {
        if self.in_tick {
            return;
        }
        let dancer = self.dancer_phase();
        let rate = self.lock.update(self.time(), self.graph.frame_time, dancer);
        self.lag -= rate;
        self.follow_energy();
        self.in_tick = true;
        self.played_in_tick = 0;
    }

    /// Play the frames the tick owes, deciding at edge ends, then finish it.
    fn advance(&mut self) -> StepResult {
        while self.lag < 0.0 {
            let len = self.graph.edges[self.edge as usize].frames;
            if self.frame + 1 < len {
                self.frame += 1;
                self.play_frame();
            } else if matches!(self.mode, Mode::External(_)) {
                if self.played_in_tick == 0 {
                    return StepResult::NeedsDecision;
                }
                // A second decision in one tick (a fast warp at a one-frame edge): it waits
                // for the next tick, and this one shows what it has played.
                self.lag = 0.0;
                break;
            } else {
                let cands = self.candidates();
                self.begin_decision();
                self.select_near();
                let decision = match self.mode {
                    Mode::Avoid(p) => self.decide_avoid(&cands, &p),
                    Mode::Seek(p) => self.decide_seek(&cands, &p),
                    Mode::Music(p) => self.decide_music(&cands, &p),
                    Mode::Mirror(p) => self.decide_mirror(&cands, &p, false),
                    Mode::Contrast(p) => self.decide_mirror(&cands, &p, true),
                    Mode::Partner(p) => self.decide_partner(&cands, &p),
                    Mode::Echo(p) => self.decide_echo(&cands, &p),
                    Mode::Style(p) => self.decide_style(&cands, &p),
                    Mode::Random | Mode::External(_) => self.decide_random(&cands, "random walk"),
                };
                self.apply(&cands, decision);
            }
            self.lag += 1.0;
            self.played_in_tick += 1;
        }
        self.finish_tick();
        StepResult::Advanced
    }

    /// Play a choice taken from outside the step (`choose`, `choose_fallback`): its edge's
    /// first frame counts against the tick, which then finishes.
    fn take_choice(&mut self, cands: &[Candidate], d: Decision) {
        self.begin_tick();
        self.apply(cands, d);
        self.played_decided();
        self.advance();
    }

    /// Count the first frame of an edge chosen from outside (`choose`) against the tick.
    fn played_decided(&mut self) {
        // A choice taken when the tick owed no frame still shows the new edge's first one.
        self.lag = self.lag.min(0.0) + 1.0;
        if self.lag >= 1.0 {
            self.lag = 0.0;
        }
        self.played_in_tick += 1;
    }

    fn finish_tick(&mut self) {
        self.tick += 1;
        self.in_tick = false;
        let past = self.stage.excess(self.head.root.x, self.head.root.z);
        self.off_stage[0] = past;
        self.off_stage[1] = self.off_stage[1].max(past);
        if past > 0.0 {
            self.off_stage[2] += self.graph.frame_time;
        }
        self.update_arrival();
        self.between = (self.lag > 0.0).then(|| interpolate(&self.prev, &self.head, self.lag));
    }

    fn check_pending(&self) -> Result<(), CoreError> {
        let len = self.graph.edges[self.edge as usize].frames;
        if self.frame + 1 < len {
            return Err(CoreError::InvalidArgument(
                "no decision is pending: the current edge has frames left".into(),
            ));
        }
        Ok(())
    }

    /// Take the external mode's choice: `chosen` indexes [`Sim::candidates`], `scores` has
    /// one finite score per candidate.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if no decision is pending, `chosen` is out of range or
    /// the scores are not one finite number per candidate (nothing changes).
    pub fn choose(
        &mut self,
        chosen: usize,
        scores: Vec<f64>,
        mode: &str,
        reason: String,
    ) -> Result<(), CoreError> {
        self.check_pending()?;
        let cands = self.candidates();
        if chosen >= cands.len() {
            return Err(CoreError::InvalidArgument(format!(
                "choice {chosen} is not one of the {} candidates",
                cands.len()
            )));
        }
        if scores.len() != cands.len() {
            return Err(CoreError::InvalidArgument(format!(
                "{} scores for {} candidates",
                scores.len(),
                cands.len()
            )));
        }
        if let Some(k) = scores.iter().position(|s| !s.is_finite()) {
            return Err(CoreError::InvalidArgument(format!(
                "score {k} is {}, not a finite number",
                scores[k]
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
        self.take_choice(&cands, d);
        Ok(())
    }

    /// Decide the pending external decision with the built-in random walk, recorded under
    /// `mode` with `why` first in its reason: the stand-in for a plugin that failed or ran
    /// over its time budget, so the dancer never waits.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if no decision is pending.
    pub fn choose_fallback(&mut self, mode: &str, why: &str) -> Result<(), CoreError> {
        self.check_pending()?;
        let cands = self.candidates();
        self.begin_decision();
        let mut d = self.decide_random(&cands, why);
        d.mode = mode.to_string();
        self.take_choice(&cands, d);
        Ok(())
    }

    /// A new decision's search starts with all of its [`WORK_BUDGET`].
    fn begin_decision(&self) {
        self.work.0.store(0, Relaxed);
    }

    /// Count `samples` more against the decision's [`WORK_BUDGET`]; false once it is spent.
    pub(super) fn spend(&self, samples: usize) -> bool {
        let w = self.work.0.load(Relaxed).saturating_add(samples);
        self.work.0.store(w, Relaxed);
        w <= self.work_budget
    }

    /// Path samples the last decision's search evaluated.
    #[must_use]
    pub fn last_work(&self) -> usize {
        self.work.0.load(Relaxed)
    }

    fn apply(&mut self, cands: &[Candidate], d: Decision) {
        let edge = &self.graph.edges[self.edge as usize];
        self.transform = self.transform.then_after(&edge.align);
        self.edge = cands[d.chosen].edge;
        self.frame = 0;
        self.started += 1;
        // The time the new edge is first shown: the end of the tick in progress.
        let now = (self.tick + 1) as f64 * self.graph.frame_time;
        self.recent.push_back((self.edge, now));
        while self
            .recent
            .front()
            .is_some_and(|&(_, t)| now - t > tuning::RECENT)
        {
            self.recent.pop_front();
        }
        self.last = Some(d);
        self.commit();
        self.play_frame();
    }

    fn update_arrival(&mut self) {
        if let (Mode::Seek(p), Some(t)) = (self.mode, self.target) {
            let local = self
                .graph
                .edge_pose(self.edge as usize, self.frame as usize);
            let r = root_pose(&local, self.graph.carrier(), &self.transform);
            if floor_length(r[0] - t[0], r[1] - t[1]) <= p.radius {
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
                let origin = root_pose(
                    &self.graph.edge_pose(c as usize, 0),
                    self.graph.carrier(),
                    &next,
                );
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
}

/// The pose `lag` frames (0 to 1) before `head`, between it and `prev`: positions along the
/// line, rotations along the shorter arc (normalised linear: a frame apart, as good as a
/// slerp and cheaper).
fn interpolate(prev: &StagePose, head: &StagePose, lag: f64) -> StagePose {
    let w = (1.0 - lag) as f32;
    let positions = prev
        .positions
        .iter()
        .zip(&head.positions)
        .map(|(a, b)| a.lerp(*b, w))
        .collect();
    let rotations: Vec<Quat> = prev
        .rotations
        .iter()
        .zip(&head.rotations)
        .map(|(a, b)| a.lerp(*b, w))
        .collect();
    let root = prev.root.lerp(head.root, 1.0 - lag);
    let turn = wrap_angle(head.heading - prev.heading);
    StagePose {
        positions,
        rotations,
        root,
        heading: wrap_angle(prev.heading + turn * (1.0 - lag)),
    }
}

/// Seconds of cost per meter off the stage or inside the performer's clearance.
const PENALTY: f64 = 10.0;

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
fn floor_length(x: f64, z: f64) -> f64 {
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

fn samples_indexed(path: &[[f64; 3]]) -> impl Iterator<Item = (usize, &[f64; 3])> {
    let last = path.len().saturating_sub(1);
    path.iter()
        .enumerate()
        .filter(move |(i, _)| i % SAMPLE == 0 || *i == last)
}

#[cfg(test)]
pub(crate) mod tests;
