//! `partner`: keep within a band of distances from the performer (default 1.2 to 2.5 m),
//! facing them; in the band's inner half while they stand still, its outer part while they
//! come closer. Each candidate is judged by the least integral, over the next two seconds,
//! of what being at a point costs each second (the random walk's search,
//! [`Sim::least_costs`], with its own [`PARTNER_LOOKAHEAD`]): meters outside the band and
//! (less) outside the part of it preferred now, the angle off facing them beyond a free
//! cone, far more for coming within `min_distance`, and the stage's own cost. Good positions
//! cost nothing, so the search dives to its horizon. The choice is made among the moves
//! `avoid` judges clear (of the performer and the stage's edges). On top of the moves, the
//! body turns about its root toward the performer ([`Sim::next_turn`]): the root's path,
//! and so every decision, stays the moves' own.

use std::f64::consts::PI;

use super::PartnerParams;
use super::random::Lookahead;
use crate::body::floor::wrap_angle;
use crate::sim::{Candidate, Decision, Mode, Performer, Sim, floor_length};

/// Cost a second of each meter outside the preferred part of the band, against 1 outside
/// the band itself.
const ZONE: f64 = 0.5;
/// Cost a second of facing straight away (pi radians off), in meters outside the band.
const FACE: f64 = 2.0;
/// Radians off facing the performer that cost nothing: inside the band, facing them within
/// this, a walk is as good as any, so the search dives to its horizon instead of spreading
/// over walks that all cost a little.
const FACE_FREE: f64 = 0.5;
/// Cost a second of each meter within `min_distance`: keeping clear outweighs the rest.
const COLLIDE: f64 = 20.0;
/// The partner's lookahead: two seconds, far enough to see a turn through, with budget to
/// search them on short edges (on the salsa graph, 1 s / 512 kept the band 75% of the time
/// and faced 57%; 2 s / 2048, 86% and 75%; looking farther ahead with the same budget did
/// worse, the search spread thinner).
const PARTNER_LOOKAHEAD: Lookahead = Lookahead {
    horizon: 2.0,
    budget: 2048,
};
/// The most the body turns from the move's own heading, degrees: past this it would walk
/// backwards.
pub const MAX_TURN: f64 = 90.0;
/// A performer slower than this (m/s) is still: the partner comes nearer.
const STILL: f64 = 0.15;
/// A performer closing in on the dancer faster than this (m/s): the partner gives way.
const GIVE_WAY: f64 = 0.3;

impl Sim {
    /// The part of the band the partner prefers now (meters from the performer), and why:
    /// its inner part while they stand still, its outer part while they come closer.
    fn partner_zone(&self, p: &Performer, params: &PartnerParams) -> ((f64, f64), &'static str) {
        let here = self.head.root;
        let (ax, az) = (here.x - p.position[0], here.z - p.position[1]);
        let d = floor_length(ax, az).max(1e-9);
        let closing = (p.velocity[0] * ax + p.velocity[1] * az) / d;
        let width = params.far - params.near;
        let (near, far) = (params.near, params.far);
        // Each part keeps off the band's edges: a performer who starts moving crosses a
        // partner standing on one before a move can end.
        if closing > GIVE_WAY {
            ((far - 0.4 * width, far - 0.05 * width), "giving way")
        } else if floor_length(p.velocity[0], p.velocity[1]) < STILL {
            (
                (near + 0.15 * width, near + 0.5 * width),
                "approaching the still performer",
            )
        } else {
            ((near + 0.1 * width, far - 0.1 * width), "keeping the band")
        }
    }

    /// What being at stage point `q` (`(x, z, root heading)`) `t` seconds ahead costs a
    /// second (see the module's docs).
    fn partner_cost(
        &self,
        p: &Performer,
        params: &PartnerParams,
        zone: (f64, f64),
        q: [f64; 3],
        t: f64,
    ) -> f64 {
        let w = self.performer_at(p, &params.avoid, t);
        let (dx, dz) = (w[0] - q[0], w[1] - q[1]);
        let d = floor_length(dx, dz);
        let band = (params.near - d).max(0.0) + (d - params.far).max(0.0);
        let zone = ZONE * ((zone.0 - d).max(0.0) + (d - zone.1).max(0.0));
        let collide = COLLIDE * (params.avoid.min_distance - (d - w[2])).max(0.0);
        let off = wrap_angle(q[2] + self.front - dx.atan2(dz)).abs();
        let face = FACE * (off - FACE_FREE).max(0.0) / PI;
        band + zone + collide + face + self.stage_cost(q[0], q[1])
    }

    pub(in crate::sim) fn decide_partner(
        &mut self,
        cands: &[Candidate],
        params: &PartnerParams,
    ) -> Decision {
        let Some(perf) = self.performer else {
            return self.decide_random(cands, "no performer: random walk");
        };
        let (zone, why) = self.partner_zone(&perf, params);
        let costs = self.least_costs(cands, PARTNER_LOOKAHEAD, &|_, q, t| {
            self.partner_cost(&perf, params, zone, q, t)
        });
        // Keeping clear first, as avoid judges it (its search looks past the performer's
        // path); the band and facing choose among the walks that do.
        let prefer: Vec<f64> = costs.iter().map(|c| -c).collect();
        let mut d = self.decide_clear(cands, &params.avoid, Some(&prefer));
        let here = self.head.root;
        let dist = floor_length(here.x - perf.position[0], here.z - perf.position[1]);
        d.reason = format!(
            "{why}: {dist:.2} m away (band {} to {} m, preferring {:.2} to {:.2}); walk cost \
             {:.2}; {}",
            params.near, params.far, zone.0, zone.1, costs[d.chosen], d.reason
        );
        d
    }

    /// The body's turn about its root for the frame to come (the shown body turned, the
    /// root's path the move's): toward facing the live performer in `partner`, at its
    /// `turn` rate and within [`MAX_TURN`] of the move's heading; back to the move's own
    /// heading otherwise, at the default rate. The lookahead plans the moves' own headings:
    /// counting the turn there made it trade the band for facing the turn already gave
    /// (embedded graph, seeds 0-2: band 0.85 to 0.68).
    pub(in crate::sim) fn next_turn(&self) -> f64 {
        let toward = |target: f64, rate: f64| {
            let step = rate.to_radians() * self.graph.frame_time;
            self.turn + (target - self.turn).clamp(-step, step)
        };
        match (self.mode, self.performer) {
            (Mode::Partner(params), Some(p))
                if params.turn > 0.0 && self.performer_stale() != Some(true) =>
            {
                let here = self.prev.root;
                let (dx, dz) = (p.position[0] - here.x, p.position[1] - here.z);
                // The shown heading already holds the turn: the move's is the rest.
                let moved = self.prev.heading - self.turn + self.front;
                let want = wrap_angle(dx.atan2(dz) - moved);
                let limit = MAX_TURN.to_radians();
                toward(want.clamp(-limit, limit), params.turn)
            }
            _ if self.turn == 0.0 => 0.0,
            _ => toward(0.0, PartnerParams::default().turn),
        }
    }

    /// How far each dancer turns from facing the other, radians (0 to pi): the dancer's
    /// front (read from the pose shown) against the direction to the performer, and the
    /// performer's front (when their pose has told it) against the direction to the dancer.
    /// `None` without a performer.
    #[must_use]
    pub fn facing(&self) -> Option<(f64, Option<f64>)> {
        let p = self.performer?;
        let pose = self.pose();
        let here = pose.root;
        let (dx, dz) = (p.position[0] - here.x, p.position[1] - here.z);
        if floor_length(dx, dz) < 1e-9 {
            return None;
        }
        let front = self
            .body
            .heading(&pose.positions)
            .unwrap_or(pose.heading + self.front);
        let dancer = wrap_angle(front - dx.atan2(dz)).abs();
        let performer = self
            .performer_heading
            .map(|h| wrap_angle(h - (-dx).atan2(-dz)).abs());
        Some((dancer, performer))
    }
}
