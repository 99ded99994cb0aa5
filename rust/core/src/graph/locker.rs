//! The foot locker: keeping a planted foot where it was planted while the motion around it is
//! blended (two-bone leg IK). Which joints are the legs and when a foot is planted is
//! [`crate::analysis::contacts`].
//!
//! **Locking** ([`FootLocker`]): a planted foot is held at the position it had when its
//! contact began (in stage coordinates, so a lock survives edge ends), solved with an
//! analytic two-bone IK of hip, knee and ankle that keeps the foot's world orientation.
//! When the contact ends, the offset between the held and the played position decays to
//! zero over [`RELEASE`] seconds (smoothstep), so the foot lifts off without a jump; a lock
//! the played motion has left by [`MAX_DRIFT`] lets go and waits for the next contact. A leg
//! is never stretched past a soft limit ([`SOFT`] of its length, approached exponentially,
//! so the knee never snaps straight); what the held legs cannot reach moves the root, a free
//! foot stays where the motion puts it when the root moves, and no target goes past
//! [`MAX_REACH`] of the leg (two held feet can pull the root apart).

use glam::{DQuat, DVec3, Quat, Vec3};

use crate::analysis::contacts::MAX_LEGS;
use crate::body::fk::forward_kinematics_frame;
use crate::graph::{LocalPose, MotionGraph};

/// Seconds over which a released foot returns to the played motion.
pub const RELEASE: f64 = 0.2;
/// The share of a leg's length past which its extension is softened.
pub const SOFT: f32 = 0.97;
/// The share of a leg's length no IK target goes past (the knee stays a few degrees bent).
pub const MAX_REACH: f32 = 0.999;
/// Meters: a lock further than this from the played foot (horizontally) lets go, since the
/// played motion has really left (a slide in the source, a blend to another place).
pub const MAX_DRIFT: f32 = 0.3;
/// Where foot locking applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FootLock {
    /// Never: frames play exactly as built.
    Off,
    /// Locks start in blend frames (where two source frames both have the foot planted) and
    /// hold until that contact ends, even past the blend; plain clip frames start none, so
    /// they replay their source exactly.
    #[default]
    Blends,
    /// Locks start on every contact (also removing the source's own sliding).
    Everywhere,
}

impl FootLock {
    /// Every mode's name, the default first.
    pub const NAMES: [&'static str; 3] = ["blends", "everywhere", "off"];

    /// Its name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            FootLock::Blends => "blends",
            FootLock::Everywhere => "everywhere",
            FootLock::Off => "off",
        }
    }

    /// The mode named `name`, if any.
    #[must_use]
    pub fn from_name(name: &str) -> Option<FootLock> {
        [FootLock::Blends, FootLock::Everywhere, FootLock::Off]
            .into_iter()
            .find(|m| m.name() == name)
    }
}

/// World rotations that bring the ankle `c` of the chain hip `a`, knee `b` onto `t` (as near
/// as the bones allow): the new hip rotation is `hip * old`, the new knee rotation
/// `hip * knee * old` (the analytic solution: the knee angle from the law of cosines, then
/// the whole leg turned onto the target). `bend` is the knee's bending axis to use when the
/// leg is straight (the plane of the three joints is then undefined).
#[must_use]
pub fn two_bone_ik(a: Vec3, b: Vec3, c: Vec3, t: Vec3, bend: Vec3) -> (Quat, Quat) {
    // In f64: the law of cosines' acos is ill-conditioned near a straight leg.
    let (a, b, c, t, bend) = (
        a.as_dvec3(),
        b.as_dvec3(),
        c.as_dvec3(),
        t.as_dvec3(),
        bend.as_dvec3(),
    );
    let eps = 1e-9;
    let (lab, lcb) = (a.distance(b), b.distance(c));
    if lab < eps || lcb < eps {
        return (Quat::IDENTITY, Quat::IDENTITY);
    }
    let lat = a.distance(t).clamp(eps, lab + lcb - eps);
    let angle = |u: DVec3, v: DVec3| {
        u.normalize_or_zero()
            .dot(v.normalize_or_zero())
            .clamp(-1.0, 1.0)
            .acos()
    };
    let ac_ab_0 = angle(c - a, b - a);
    let ba_bc_0 = angle(a - b, c - b);
    let cos = |x: f64| x.clamp(-1.0, 1.0).acos();
    let ac_ab_1 = cos((lcb * lcb - lab * lab - lat * lat) / (-2.0 * lab * lat));
    let ba_bc_1 = cos((lat * lat - lab * lab - lcb * lcb) / (-2.0 * lab * lcb));
    let mut axis0 = (c - a).cross(b - a);
    if axis0.length() < 1e-12 {
        axis0 = bend;
    }
    let axis0 = axis0.normalize_or_zero();
    if axis0 == DVec3::ZERO {
        return (Quat::IDENTITY, Quat::IDENTITY);
    }
    let r0 = DQuat::from_axis_angle(axis0, ac_ab_1 - ac_ab_0);
    let r1 = DQuat::from_axis_angle(axis0, ba_bc_1 - ba_bc_0);
    let axis1 = (c - a).cross(t - a);
    let r2 = if axis1.length() < 1e-12 {
        DQuat::IDENTITY
    } else {
        DQuat::from_axis_angle(axis1.normalize(), angle(c - a, t - a))
    };
    ((r2 * r0).normalize().as_quat(), r1.as_quat())
}

/// A leg's extension `d` (meters) softened past `start` towards its length `full`: equal below
/// `start`, then `start + r(1 − e^{−(d − start)/r})` with `r = full − start`, which has the
/// same slope at `start` and only approaches `full` (the IK clamps what rounding leaves).
#[must_use]
pub fn soft_reach(d: f32, start: f32, full: f32) -> f32 {
    if d <= start {
        return d;
    }
    let r = full - start;
    if r <= 1e-6 {
        return start;
    }
    start + r * (1.0 - (-(d - start) / r).exp())
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct FootState {
    /// Where the planted foot is held, stage coordinates.
    lock: Option<Vec3>,
    /// Held minus played position when the lock let go, decaying over `release_left`.
    offset: Vec3,
    /// Frames of the release still to play.
    release_left: usize,
    /// Let go for drifting: no new lock until this contact ends.
    wait: bool,
}

/// The running state of foot locking along a walk: the same in the engine (one frame per
/// tick) and in [`MotionGraph::synthesize`], so a recording matches what was shown.
#[derive(Debug, Clone, PartialEq)]
pub struct FootLocker {
    mode: FootLock,
    feet: Vec<FootState>,
    release_frames: usize,
}

impl FootLocker {
    /// A locker for `graph`'s legs.
    #[must_use]
    pub fn new(mode: FootLock, graph: &MotionGraph) -> FootLocker {
        FootLocker {
            mode,
            feet: vec![FootState::default(); graph.legs().len()],
            release_frames: ((RELEASE / graph.frame_time).round() as usize).max(1),
        }
    }

    /// Its mode.
    #[must_use]
    pub fn mode(&self) -> FootLock {
        self.mode
    }

    /// Forget every lock (after a jump of the dancer).
    pub fn reset(&mut self) {
        self.feet.fill(FootState::default());
    }

    /// Feet held now (bit per leg).
    #[must_use]
    pub fn locked(&self) -> u8 {
        self.feet
            .iter()
            .enumerate()
            .filter(|(_, f)| f.lock.is_some())
            .fold(0, |m, (i, _)| m | 1 << i)
    }

    /// Frame `p` of edge `e`, whose local pose `pose` is already on the stage: advance the
    /// locks by one frame, change `pose` so the held feet stay put, and return its global
    /// positions and rotations.
    pub fn apply(
        &mut self,
        graph: &MotionGraph,
        e: usize,
        p: usize,
        pose: &mut LocalPose,
    ) -> (Vec<Vec3>, Vec<Quat>) {
        let sk = &graph.skeleton;
        let (mut pos, rot) = forward_kinematics_frame(sk, &pose.rotations, &pose.translations);
        if self.mode == FootLock::Off || self.feet.is_empty() {
            return (pos, rot);
        }
        let (blend, contacts) = graph.frame_contacts(e, p);
        let legs = graph.legs();
        let played: Vec<Vec3> = legs.iter().map(|l| pos[l.ankle]).collect();
        let mut targets = [None; MAX_LEGS];
        let release = self.release_frames;
        for (i, foot) in self.feet.iter_mut().enumerate() {
            let played = played[i];
            let planted = contacts & (1 << i) != 0;
            if !planted {
                foot.wait = false;
            }
            let fading = |f: &FootState| {
                let w = f.release_left as f32 / release as f32;
                played + f.offset * (w * w * (3.0 - 2.0 * w))
            };
            let may_lock = blend || self.mode == FootLock::Everywhere;
            if planted && foot.lock.is_none() && !foot.wait && may_lock {
                // Held where it is shown now: a fading foot where its release has got to.
                foot.lock = Some(fading(foot));
                foot.release_left = 0;
            }
            if let Some(held) = foot.lock {
                let drift = held - played;
                if !planted || drift.x.hypot(drift.z) > MAX_DRIFT {
                    foot.lock = None;
                    foot.offset = drift;
                    foot.release_left = release;
                    // A lock the motion has left is not taken again within the same contact.
                    foot.wait = planted;
                }
            }
            targets[i] = match foot.lock {
                Some(held) => Some(held),
                None if foot.release_left > 0 => {
                    let t = fading(foot);
                    foot.release_left -= 1;
                    Some(t)
                }
                None => None,
            };
        }
        if targets.iter().all(Option::is_none) {
            return (pos, rot);
        }
        // What the held legs cannot reach moves the root (every joint with it).
        let mut shift = Vec3::ZERO;
        for (leg, t) in legs.iter().zip(&targets) {
            let Some(t) = *t else { continue };
            let (h, k, a) = (pos[leg.hip], pos[leg.knee], pos[leg.ankle]);
            let full = h.distance(k) + k.distance(a);
            let d = h.distance(t);
            let start = (SOFT * full).max(h.distance(a)).min(full * 0.9999);
            if d > 1e-6 {
                shift += (t - h) / d * (d - soft_reach(d, start, full));
            }
        }
        if shift != Vec3::ZERO {
            let carrier = graph.carrier();
            pose.translations[carrier.joint] += carrier.local_shift(shift);
            for q in &mut pos {
                *q += shift;
            }
        }
        let side = rot[graph.carrier().joint] * Vec3::X;
        for (i, leg) in legs.iter().enumerate() {
            // A free foot stays where the motion puts it when the root moves.
            let Some(t) = targets[i].or((shift != Vec3::ZERO).then_some(played[i])) else {
                continue;
            };
            // Never straight: two held feet can pull the root apart further than the shift
            // (which gives each alone its soft reach) makes up for.
            let (h, k, a) = (pos[leg.hip], pos[leg.knee], pos[leg.ankle]);
            let reach = MAX_REACH * (h.distance(k) + k.distance(a));
            let d = h.distance(t);
            let t = if d > reach {
                h + (t - h) / d * reach
            } else {
                t
            };
            let (hip, knee) = two_bone_ik(h, k, a, t, side);
            let above = sk.joints[leg.hip].parent.map_or(Quat::IDENTITY, |q| rot[q]);
            let hip_world = hip * rot[leg.hip];
            let knee_world = hip * knee * rot[leg.knee];
            pose.rotations[leg.hip] = (above.conjugate() * hip_world).normalize();
            pose.rotations[leg.knee] = (hip_world.conjugate() * knee_world).normalize();
            // The foot keeps its orientation in the world.
            pose.rotations[leg.ankle] = (knee_world.conjugate() * rot[leg.ankle]).normalize();
        }
        forward_kinematics_frame(sk, &pose.rotations, &pose.translations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_reaches_a_reachable_target_and_keeps_bone_lengths() {
        let (a, b, c) = (
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.55, 0.05),
            Vec3::new(0.0, 0.1, 0.0),
        );
        for t in [
            Vec3::new(0.1, 0.15, 0.1),
            Vec3::new(-0.2, 0.3, -0.1),
            Vec3::new(0.0, 0.5, 0.3),
        ] {
            let (hip, knee) = two_bone_ik(a, b, c, t, Vec3::X);
            // Rotate the chain: the knee about the hip, the ankle about the new knee.
            let b2 = a + hip * (b - a);
            let c2 = b2 + hip * knee * (c - b);
            assert!(c2.distance(t) < 1e-4, "{t} reached {c2}");
            assert!((b2.distance(a) - b.distance(a)).abs() < 1e-5);
            assert!((c2.distance(b2) - c.distance(b)).abs() < 1e-5);
        }
    }

    #[test]
    fn ik_of_a_straight_leg_bends_about_the_fallback_axis() {
        let (a, b, c) = (Vec3::Y, Vec3::new(0.0, 0.5, 0.0), Vec3::ZERO);
        let t = Vec3::new(0.0, 0.2, 0.3);
        let (hip, knee) = two_bone_ik(a, b, c, t, Vec3::X);
        let b2 = a + hip * (b - a);
        let c2 = b2 + hip * knee * (c - b);
        assert!(c2.distance(t) < 1e-4, "reached {c2}");
    }

    #[test]
    fn soft_reach_is_smooth_and_bounded() {
        assert!((soft_reach(0.5, 0.9, 1.0) - 0.5).abs() < f32::EPSILON);
        let near = soft_reach(0.9001, 0.9, 1.0);
        assert!((near - 0.9001).abs() < 1e-6);
        assert!(soft_reach(5.0, 0.9, 1.0) <= 1.0 && soft_reach(1.2, 0.9, 1.0) < 0.999);
        assert!(soft_reach(1.0, 0.9, 1.0) < 0.97);
    }

    #[test]
    fn modes_round_trip_their_names() {
        for n in FootLock::NAMES {
            assert_eq!(FootLock::from_name(n).map(FootLock::name), Some(n));
        }
        assert_eq!(FootLock::NAMES[0], FootLock::default().name());
        assert_eq!(FootLock::from_name("on"), None);
    }
}
