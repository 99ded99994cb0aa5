//! Steering: a bounded slide of the dancer's whole path, on top of its moves, out of the way
//! of a body about to come too close (and, in `partner`, back into the band).
//!
//! Choosing among edges is not always enough: the embedded takes carry the body at most about
//! 0.7 m in a second, a walking performer covers 0.75, and in a crowd the way out may be
//! closed for the length of a move. So every frame the dancer's stage transform slides by a
//! velocity that heads, at most [`ACCEL`] m/s² away, for a goal of at most the mode's `steer`
//! (m/s): the sum of pushes from each body (the performer, the ensemble's other dancers) whose
//! closest approach over the next [`CLOSING`] seconds, at the velocities seen now, comes
//! within `min_distance` times the avoid margin (or within `min_distance` when they are not
//! closing), each `(radius - gap) / radius`, weighed down by `1 / (1 + t)` with the time `t`
//! to that approach. The push is taken along the gap at the closest approach, so a head-on
//! body is stepped around, not fled. Near the stage's edges the part of the slide that would
//! leave is taken away (the edges are walls, not threats: pushing off them slid twice as
//! much for the same keeping apart). It is a reciprocal velocity-obstacle rule in the spirit
//! of ORCA, small enough to write out: the other dancers take their share because they run
//! it too; the performer, who does not, is kept from in the same way (a larger radius for
//! them kept apart no better and slid more).
//!
//! The slide moves the transform, so what the lookaheads plan, the commitments the others
//! plan against ([`super::Committed`] carries the slide), the recording and the outputs all
//! see the path as it is. Planted feet stay planted through the foot locker. The random walk
//! never slides (it is the blind baseline); `steer = 0` is the moves alone.
//!
//! On the embedded graph, 8 dancers and a walking performer over 10 minutes: apart 99.1-99.8%
//! of the time (88-92% without the slide), a dancer sliding faster than 0.1 m/s 4-5% of it;
//! planted ankles still (at most 0.015 m/s either way), ankles near the floor no faster.

use super::ensemble::NEAR_MOST;
use super::tuning::SAFE_MARGIN;
use super::{Committed, Mode, Performer, Sim, floor_length};

/// Seconds ahead a closest approach is looked for: a move and the start of the next (2.5 s
/// slid as much and kept apart no better).
const CLOSING: f64 = 1.5;
/// Summed push at which the slide reaches full speed.
const GAIN: f64 = 3.0;
/// How fast the slide may change, m/s²: it starts and stops like a step, not a jerk.
pub const ACCEL: f64 = 3.0;
/// Share of `min_distance` from a stage edge within which the slide's outward part is taken
/// away (all of it at the edge).
const WALL: f64 = 0.5;
/// Share of the partner's band, inside each of its edges, past which the slide pulls back
/// toward its middle; the pull is full [`BAND_RAMP`] meters further out.
const BAND_EDGE: f64 = 0.1;
/// Meters past that inset over which the partner's pull grows to full.
const BAND_RAMP: f64 = 0.5;
/// Faster than any dancer's root moves, m/s, its moves and slide together: others farther
/// than this can reach are not sensed.
const FASTEST: f64 = 4.0;
/// Meters inside each stage edge from which every mode's path is held in (see
/// [`Sim::guarded`]): the stage guard, which keeps a dancer on the stage whatever its moves.
pub const GUARD_INSET: f64 = 0.4;
/// The guard's pull back in, m/s, at [`GUARD_INSET`] past its line (twice at the edge).
const GUARD_PULL: f64 = 0.4;
/// The fastest the guard slides, m/s: faster than any captured root travels out.
const GUARD_SPEED: f64 = 3.0;
/// How fast the guard's slide may change, m/s²: it must stop a dancer running out within the
/// inset (3 m/s² stops 1.5 m/s in 0.38 m).
const GUARD_ACCEL: f64 = 6.0;

impl Sim {
    /// The ensemble's other dancers as they are now, from their commitments: each one's floor
    /// position and velocity `[x, z, vx, vz]`, for those that could come within the slide's
    /// reach over `CLOSING` seconds. Called every tick (the decisions' neighbours are only
    /// handed over near a decision).
    pub fn sense_crowd<'a>(&mut self, others: impl Iterator<Item = &'a Committed>) {
        self.crowd.clear();
        let Some(avoid) = self.mode.avoid().copied() else {
            return;
        };
        if avoid.steer == 0.0 || self.mode == Mode::Random {
            return;
        }
        let now = self.time();
        let here = self.path_root;
        // Both bodies at their fastest toward each other for the whole look.
        let reach = avoid.min_distance * SAFE_MARGIN + (avoid.steer + FASTEST) * CLOSING;
        let mut near: Vec<(f64, &Committed, [f64; 3])> = others
            .filter_map(|c| {
                let w = c.at(now);
                let gap = floor_length(w[0] - here[0], w[1] - here[1]);
                (gap < reach).then_some((gap, c, w))
            })
            .collect();
        if near.len() > NEAR_MOST {
            // A crowd: the nearest, as a decision looks at (the ones beyond are behind them).
            near.select_nth_unstable_by(NEAR_MOST - 1, |a, b| a.0.total_cmp(&b.0));
            near.truncate(NEAR_MOST);
            // The same pushes in the same order whatever the selection left.
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        for (_, c, w) in near {
            let v = c.velocity(now);
            self.crowd.push([w[0], w[1], v[0], v[1]]);
        }
    }

    /// The slide velocity now, m/s on the floor `(x, z)`.
    #[must_use]
    pub fn slide(&self) -> [f64; 2] {
        self.slide
    }

    /// Where the performer is now and how fast they move, as the avoid rule sees them (a
    /// stale measurement stands still where it was).
    fn performer_now(&self, p: &Performer, stale_after: f64) -> [f64; 4] {
        let age = (self.time() - p.time).max(0.0);
        if age > stale_after {
            return [p.position[0], p.position[1], 0.0, 0.0];
        }
        [
            p.position[0] + p.velocity[0] * age,
            p.position[1] + p.velocity[1] * age,
            p.velocity[0],
            p.velocity[1],
        ]
    }

    /// The slide velocity to head for now.
    pub(super) fn slide_goal(&self) -> [f64; 2] {
        let Some(avoid) = self.mode.avoid().copied() else {
            return [0.0; 2];
        };
        if avoid.steer == 0.0 || self.mode == Mode::Random {
            return [0.0; 2];
        }
        let me = self.path_root;
        let closing_radius = avoid.min_distance * SAFE_MARGIN;
        let mut push = [0.0_f64; 2];
        let mut away_from = |o: [f64; 4]| {
            let p = [me[0] - o[0], me[1] - o[1]];
            let v = [self.slide[0] - o[2], self.slide[1] - o[3]];
            let vv = v[0] * v[0] + v[1] * v[1];
            let t = if vv > 1e-12 {
                (-(p[0] * v[0] + p[1] * v[1]) / vv).clamp(0.0, CLOSING)
            } else {
                0.0
            };
            let r = if t > 0.0 {
                closing_radius
            } else {
                avoid.min_distance
            };
            let c = [p[0] + v[0] * t, p[1] + v[1] * t];
            let gap = floor_length(c[0], c[1]);
            if gap >= r {
                return;
            }
            // Along the gap at the closest approach; dead ahead, straight away from them now.
            let (dir, l) = if gap > 1e-6 {
                (c, gap)
            } else {
                (p, floor_length(p[0], p[1]))
            };
            let (ux, uz) = if l > 1e-6 {
                (dir[0] / l, dir[1] / l)
            } else {
                (1.0, 0.0)
            };
            let w = (r - gap) / r / (1.0 + t);
            push[0] += ux * w;
            push[1] += uz * w;
        };
        if let Some(p) = &self.performer {
            away_from(self.performer_now(p, avoid.stale_after));
        }
        for &o in &self.crowd {
            away_from(o);
        }
        if let (Mode::Partner(band), Some(p)) = (self.mode, &self.performer) {
            let p = self.performer_now(p, avoid.stale_after);
            let (ax, az) = (p[0] - me[0], p[1] - me[1]);
            let d = floor_length(ax, az).max(1e-9);
            let inset = BAND_EDGE * (band.far - band.near);
            let pull = if d > band.far - inset {
                ((d - band.far + inset) / BAND_RAMP).min(1.0)
            } else if d < band.near + inset {
                -((band.near + inset - d) / BAND_RAMP).min(1.0)
            } else {
                0.0
            };
            push[0] += ax / d * pull;
            push[1] += az / d * pull;
        }
        let l = floor_length(push[0], push[1]);
        if l < 1e-12 {
            return [0.0; 2];
        }
        let k = (l * GAIN).min(1.0) * avoid.steer / l;
        let mut goal = [push[0] * k, push[1] * k];
        let (hw, hd) = (self.stage.width / 2.0, self.stage.depth / 2.0);
        let wall = WALL * avoid.min_distance;
        let edges = [
            (hw - me[0], [1.0, 0.0]),
            (me[0] + hw, [-1.0, 0.0]),
            (hd - me[1], [0.0, 1.0]),
            (me[1] + hd, [0.0, -1.0]),
        ];
        for (inside, out) in edges {
            let o = goal[0] * out[0] + goal[1] * out[1];
            if inside < wall && o > 0.0 {
                let k = ((wall - inside) / wall.max(1e-9)).min(1.0);
                goal[0] -= out[0] * o * k;
                goal[1] -= out[1] * o * k;
            }
        }
        goal
    }

    /// The slide's goal with the stage's edges kept, for every mode: within [`GUARD_INSET`]
    /// of an edge, the part of the moves (and of the goal) that heads out is cancelled and the
    /// path pulled back in, harder the nearer the edge (`true` while it acts).
    fn guarded(&self, mut goal: [f64; 2]) -> ([f64; 2], bool) {
        let me = self.path_root;
        let half = [self.stage.width / 2.0, self.stage.depth / 2.0];
        let mut acting = false;
        for axis in 0..2 {
            let side = me[axis].signum();
            let into = me[axis].abs() - (half[axis] - GUARD_INSET);
            if into <= 0.0 {
                continue;
            }
            // Outward speed of the moves and of the goal on this axis, and the pull back in.
            let moves_out = (self.moves_velocity[axis] * side).max(0.0);
            let pull = GUARD_PULL * (into / GUARD_INSET).min(2.0);
            let want = -(moves_out + pull).min(GUARD_SPEED);
            if goal[axis] * side > want {
                goal[axis] = want * side;
                acting = true;
            }
        }
        (goal, acting)
    }

    /// Advance the slide by one frame of `seconds` and move the path by it.
    pub(super) fn slide_frame(&mut self, seconds: f64) {
        let (goal, guarding) = self.guarded(self.slide_goal());
        let d = [goal[0] - self.slide[0], goal[1] - self.slide[1]];
        let l = floor_length(d[0], d[1]);
        let accel = if guarding { GUARD_ACCEL } else { ACCEL };
        let k = if l > accel * seconds {
            accel * seconds / l
        } else {
            1.0
        };
        self.slide = [self.slide[0] + d[0] * k, self.slide[1] + d[1] * k];
        self.transform.x0 += self.slide[0] * seconds;
        self.transform.z0 += self.slide[1] * seconds;
    }
}
