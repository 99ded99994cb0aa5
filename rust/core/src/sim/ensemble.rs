//! The ensemble: the other virtual dancers as obstacles.
//!
//! A dancer's committed move (the rest of the edge it plays) is known exactly, so a dancer
//! deciding plans against where the others will really be; beyond the end of a commitment it
//! plans against where that ends, with a slack that grows at [`NEIGHBOUR_SPREAD`] (the other
//! dancer will be keeping clear too, so it is not a worst case). The caller steps the dancers
//! in a fixed order each tick, handing each the others' commitments as they are then, so runs
//! stay deterministic. Only neighbours that could come near within the decision's horizon are
//! looked at, so the cost of a decision grows with the crowd nearby, not with the ensemble.
//! A commitment carries its dancer's slide (`steer.rs`): how far the path has slid since the
//! edge began, known, and the slide's velocity, extrapolated for `SLIDE_AHEAD` seconds.

use std::sync::Arc;

use super::tuning::{SAFE_MARGIN, SLIDE_AHEAD, STAGE_HORIZON};
use super::{Mode, Sim, StepResult, floor_length, place, root_pose};
use crate::error::CoreError;

/// How fast (m/s) the region another dancer may be in grows past the end of its commitment:
/// slow, since it keeps clear too (0.25 or a straight-line extrapolation beyond the end did no
/// better over 8 dancers on the embedded graph).
pub const NEIGHBOUR_SPREAD: f64 = 0.1;

/// Most dancers an ensemble may have: the one bound the command line, the setup file and
/// the API all read.
pub const MAX_DANCERS: usize = 100;

/// Most neighbours a decision looks at: in a crowd, the nearest (beyond them, the ones
/// between are in the way first).
pub const NEAR_MOST: usize = 16;

/// Meters added to the reach test: the sampled commitment is linear between its points.
const REACH_PAD: f64 = 0.5;

/// Another dancer's committed move: where its root will be on the floor until the end of the
/// edge it plays, and when.
#[derive(Debug, Clone, PartialEq)]
pub struct Committed {
    /// Floor `(x, z)` of the root every `stride` frames of the edge from its first frame,
    /// and at its end (frame `last`).
    points: Arc<Vec<[f64; 2]>>,
    stride: usize,
    last: usize,
    /// The edge's frame playing at `time` (the dancer's simulation time, seconds).
    frame: f64,
    time: f64,
    /// Seconds per frame played (the frame time over the playback rate).
    per_frame: f64,
    /// How far the dancer's path has slid since the edge began (see `steer.rs`), and how
    /// fast it slides now.
    slid: [f64; 2],
    slide: [f64; 2],
}

impl Committed {
    /// Where the dancer is at simulation time `at`, as `[x, z, slack]`: on its committed
    /// edge, slid as far as it has and as its slide goes on for `SLIDE_AHEAD` seconds, and
    /// past its end at the end with a slack of [`NEIGHBOUR_SPREAD`] a second.
    #[must_use]
    pub fn at(&self, at: f64) -> [f64; 3] {
        let w = self.on_edge(at);
        // The slide so far is known; the one to come is its velocity for a little while.
        let ahead = (at - self.time).clamp(0.0, SLIDE_AHEAD);
        [
            w[0] + self.slid[0] + self.slide[0] * ahead,
            w[1] + self.slid[1] + self.slide[1] * ahead,
            w[2],
        ]
    }

    /// The dancer's floor velocity `(vx, vz)` at simulation time `at`, m/s: over the tenth of
    /// a second after it (about a sample of the commitment).
    #[must_use]
    pub fn velocity(&self, at: f64) -> [f64; 2] {
        const STEP: f64 = 0.1;
        let (a, b) = (self.at(at), self.at(at + STEP));
        [(b[0] - a[0]) / STEP, (b[1] - a[1]) / STEP]
    }

    /// [`Committed::at`] on the edge's path as it was placed, before any slide.
    fn on_edge(&self, at: f64) -> [f64; 3] {
        let f = (self.frame + (at - self.time) / self.per_frame).max(0.0);
        let last = self.last as f64;
        let pts = &self.points;
        if pts.len() < 2 {
            // (Never made so: a commitment holds an edge's first frame and its end.)
            let p = pts.first().copied().unwrap_or_default();
            return [p[0], p[1], 0.0];
        }
        if f >= last {
            let end = pts[pts.len() - 1];
            return [
                end[0],
                end[1],
                NEIGHBOUR_SPREAD * (f - last) * self.per_frame,
            ];
        }
        let k = (f as usize / self.stride).min(pts.len() - 2);
        let f0 = (k * self.stride) as f64;
        let f1 = (((k + 1) * self.stride).min(self.last)) as f64;
        let w = ((f - f0) / (f1 - f0).max(1e-9)).clamp(0.0, 1.0);
        let (a, b) = (pts[k], pts[k + 1]);
        [a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w, 0.0]
    }

    /// The floor box (`[x min, x max, z min, z max]`) the dancer's commitment spans from
    /// `now` on: where it is at any later time, within its slack then.
    fn bounds(&self, now: f64) -> [f64; 4] {
        let first = ((self.frame + (now - self.time) / self.per_frame).max(0.0) as usize
            / self.stride)
            .min(self.points.len().saturating_sub(1));
        let mut b = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let w = self.on_edge(now);
        for p in self.points[first..]
            .iter()
            .chain(std::iter::once(&[w[0], w[1]]))
        {
            b = [
                b[0].min(p[0]),
                b[1].max(p[0]),
                b[2].min(p[1]),
                b[3].max(p[1]),
            ];
        }
        // Slid so far, and by as much as the slide to come may add.
        let pad = SLIDE_AHEAD * floor_length(self.slide[0], self.slide[1]);
        [
            b[0] + self.slid[0] - pad,
            b[1] + self.slid[0] + pad,
            b[2] + self.slid[1] - pad,
            b[3] + self.slid[1] + pad,
        ]
    }

    /// The slack at simulation time `at` (0 before the commitment's end).
    fn slack(&self, at: f64) -> f64 {
        NEIGHBOUR_SPREAD * (at - self.ends()).max(0.0)
    }

    /// Simulation time at which the commitment ends.
    #[must_use]
    pub fn ends(&self) -> f64 {
        self.time + (self.last as f64 - self.frame) * self.per_frame
    }

    /// Whether a dancer at `here` at time `now`, whose walks carry it at most `walk(t)`
    /// meters in `t` seconds, could come within `reach` meters of this one before
    /// `now + horizon`: a lower bound on the distance at each sample of the commitment and at
    /// the horizon.
    fn may_come_within(
        &self,
        here: [f64; 2],
        now: f64,
        horizon: f64,
        walk: &dyn Fn(f64) -> f64,
        reach: f64,
    ) -> bool {
        let until = now + horizon;
        // On the edge's path as placed: this dancer moved back by its slide, the reach grown
        // by the slide to come.
        let reach = reach + REACH_PAD + SLIDE_AHEAD * floor_length(self.slide[0], self.slide[1]);
        let here = [here[0] - self.slid[0], here[1] - self.slid[1]];
        let near = |q: [f64; 3], t: f64| {
            floor_length(q[0] - here[0], q[1] - here[1]) - q[2] - walk((t - now).max(0.0)) < reach
        };
        if near(self.on_edge(now), now) {
            return true;
        }
        let first = (self.frame / self.stride as f64).ceil() as usize;
        for (k, p) in self.points.iter().enumerate().skip(first) {
            let f = ((k * self.stride).min(self.last)) as f64;
            let t = self.time + (f - self.frame) * self.per_frame;
            if t > until {
                return false;
            }
            if near([p[0], p[1], 0.0], t) {
                return true;
            }
        }
        // Past the end the slack and the reach grow together: the horizon is the nearest.
        near(self.on_edge(until), until)
    }
}

/// Every dancer's committed move in an ensemble, by index: what each dancer keeps clear of
/// when it decides ([`Sim::step_among`]).
#[derive(Debug, Clone)]
pub struct Commitments {
    slots: Vec<Option<Committed>>,
}

impl Commitments {
    /// Room for `dancers` dancers' commitments, none known yet.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] outside 1 to [`MAX_DANCERS`].
    pub fn new(dancers: usize) -> Result<Commitments, CoreError> {
        if !(1..=MAX_DANCERS).contains(&dancers) {
            return Err(CoreError::InvalidArgument(format!(
                "an ensemble has 1 to {MAX_DANCERS} dancers, not {dancers}"
            )));
        }
        Ok(Commitments {
            slots: vec![None; dancers],
        })
    }

    /// The dancers there is room for.
    #[must_use]
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Never: an ensemble has at least one dancer.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// # Errors
    /// [`CoreError::InvalidArgument`] for an index that is not one of the dancers.
    pub fn check(&self, index: usize) -> Result<(), CoreError> {
        if index >= self.slots.len() {
            return Err(CoreError::InvalidArgument(format!(
                "dancer {index} is not one of the ensemble's {}",
                self.slots.len()
            )));
        }
        Ok(())
    }

    /// Dancer `index`'s commitment, once it has stepped.
    #[must_use]
    pub fn get(&self, index: usize) -> Option<&Committed> {
        self.slots.get(index).and_then(Option::as_ref)
    }

    /// Leave dancer `index`'s commitment as `sim` has it now (after a choice from outside).
    ///
    /// # Errors
    /// As [`Commitments::check`].
    pub fn update(&mut self, index: usize, sim: &Sim) -> Result<(), CoreError> {
        self.check(index)?;
        self.slots[index] = Some(sim.committed());
        Ok(())
    }

    fn others(&self, index: usize) -> impl Iterator<Item = &Committed> {
        self.slots
            .iter()
            .enumerate()
            .filter(move |&(i, _)| i != index)
            .filter_map(|(_, c)| c.as_ref())
    }
}

impl Sim {
    /// One tick as dancer `index` of the ensemble whose moves are in `board`: the others'
    /// commitments handed over when a decision is near, the slide sensing them, and this
    /// dancer's commitment left on the board for those after it. The caller steps the
    /// dancers in a fixed order (so runs stay deterministic) and checks `index` once.
    pub fn step_among(&mut self, board: &mut Commitments, index: usize) -> StepResult {
        if self.decision_near() {
            self.set_neighbours(board.others(index).cloned().collect());
        }
        self.sense_crowd(board.others(index));
        let result = self.step();
        board.slots[index] = Some(self.committed());
        result
    }

    /// This dancer's committed move, for the others of an ensemble to keep clear of.
    #[must_use]
    pub fn committed(&self) -> Committed {
        Committed {
            points: Arc::clone(&self.committed_points),
            stride: self.lookahead_stride,
            last: self.graph.edges[self.edge as usize].frames as usize,
            frame: f64::from(self.frame),
            time: self.time(),
            per_frame: self.graph.frame_time / self.lock.rate.max(1e-3),
            slid: [
                self.transform.x0 - self.committed_at[0],
                self.transform.z0 - self.committed_at[1],
            ],
            slide: self.slide,
        }
    }

    /// The other dancers of the ensemble, as they are committed now: every mode but the
    /// random walk keeps `min_distance` from them as from the performer.
    pub fn set_neighbours(&mut self, neighbours: Vec<Committed>) {
        self.neighbours = neighbours;
    }

    /// Whether the tick to come may end the current edge (and decide): when the others'
    /// commitments are worth handing over.
    #[must_use]
    pub fn decision_near(&self) -> bool {
        // A tick plays at most two frames (the warp's band is well under one frame more).
        self.frame + 3 >= self.graph.edges[self.edge as usize].frames
    }

    /// The other dancers this one was last told of.
    #[must_use]
    pub fn neighbours(&self) -> &[Committed] {
        &self.neighbours
    }

    /// Place the current edge's root path on the stage (at each edge start and after a jump).
    pub(super) fn commit(&mut self) {
        let e = self.edge as usize;
        let origin = root_pose(
            &self.graph.edge_pose(e, 0),
            self.graph.carrier(),
            &self.transform,
        );
        self.committed_at = [self.transform.x0, self.transform.z0];
        let traj = &self.graph.edges[e].annotations.trajectory;
        let last = traj.len() - 1;
        let stride = self.lookahead_stride;
        self.committed_points = Arc::new(
            (0..=last)
                .filter(|f| f % stride == 0 || *f == last)
                .map(|f| {
                    let q = place(origin, traj[f]);
                    [q[0], q[1]]
                })
                .collect(),
        );
    }

    /// Before a decision: the neighbours that could come within the mode's reach over its
    /// horizon (the others cannot change its choice).
    pub(super) fn select_near(&mut self) {
        self.near.clear();
        if self.neighbours.is_empty() || self.mode == Mode::Random {
            return;
        }
        let Some(avoid) = self.mode.avoid().copied() else {
            return;
        };
        let horizon = match self.mode {
            Mode::Seek(p) => p.lookahead,
            _ => self.walk_horizon(&avoid),
        }
        .max(STAGE_HORIZON);
        let here = [self.head.root.x, self.head.root.z];
        let reach = avoid.min_distance * SAFE_MARGIN;
        let now = self.time();
        let graph = Arc::clone(&self.graph);
        let walk = |t: f64| graph.walk_reach(t);
        let mut near: Vec<Committed> = self
            .neighbours
            .iter()
            .filter(|n| n.may_come_within(here, now, horizon, &walk, reach))
            .cloned()
            .collect();
        if near.len() > NEAR_MOST {
            // A crowd: the nearest now, so a decision's cost stays bounded.
            let gap = |n: &Committed| {
                let w = n.at(now);
                floor_length(w[0] - here[0], w[1] - here[1])
            };
            near.sort_by(|a, b| gap(a).total_cmp(&gap(b)));
            near.truncate(NEAR_MOST);
        }
        self.near = near
            .into_iter()
            .map(|n| {
                let b = n.bounds(now);
                (n, b)
            })
            .collect();
    }

    /// The least distance from `q`, `t` seconds ahead, to a neighbour that may come near
    /// (less its slack), or `limit` if none comes nearer: the callers tell no distance
    /// beyond it apart, so a neighbour whose box is farther is not looked at.
    pub(super) fn neighbours_clear(&self, q: [f64; 3], t: f64, limit: f64) -> f64 {
        let at = self.time() + t;
        let mut best = limit;
        for (n, b) in &self.near {
            let dx = (b[0] - q[0]).max(q[0] - b[1]).max(0.0);
            let dz = (b[2] - q[1]).max(q[1] - b[3]).max(0.0);
            if floor_length(dx, dz) - n.slack(at) >= best {
                continue;
            }
            let w = n.at(at);
            best = best.min(floor_length(q[0] - w[0], q[1] - w[1]) - w[2]);
        }
        best
    }

    /// How many neighbours the last decision looked at.
    #[must_use]
    pub fn neighbours_near(&self) -> usize {
        self.near.len()
    }
}
