//! Feet: which joints are the legs, when a foot is planted, and keeping a planted foot where
//! it was planted while the motion around it is blended (two-bone leg IK).
//!
//! **Contact rule** (per clip, per leg, on the ankle joint, in meters): the ankle's floor
//! level is the [`FLOOR_QUANTILE`] of both ankles' heights over the clip (takes are rarely
//! at exactly `y = 0`, and an ankle sits above the floor). A contact starts when the ankle is
//! within [`HEIGHT_ON`] of that level and its horizontal speed is under [`SPEED_ON`], and
//! ends when it rises past [`HEIGHT_OFF`] or moves faster than [`SPEED_OFF`] (hysteresis, so
//! noise near a threshold does not flicker). Gaps shorter than [`MIN_GAP`] are closed, then
//! contacts shorter than [`MIN_CONTACT`] are dropped.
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

use crate::fk::forward_kinematics_frame;
use crate::graph::{LocalPose, MotionGraph};
use crate::skeleton::Skeleton;

/// Meters above the ankle's floor level under which a contact can start.
pub const HEIGHT_ON: f32 = 0.05;
/// Meters above the ankle's floor level past which a contact ends.
pub const HEIGHT_OFF: f32 = 0.08;
/// Horizontal ankle speed, m/s, under which a contact can start (also the "contact speed"
/// the quality report counts blend frames against).
pub const SPEED_ON: f32 = 0.3;
/// Horizontal ankle speed, m/s, past which a contact ends.
pub const SPEED_OFF: f32 = 0.4;
/// The quantile of the ankles' heights over a clip taken as their floor level.
pub const FLOOR_QUANTILE: f64 = 0.05;
/// Seconds: shorter gaps between two contacts are closed.
pub const MIN_GAP: f64 = 0.05;
/// Seconds: shorter contacts are dropped.
pub const MIN_CONTACT: f64 = 0.1;
/// Seconds over which a released foot returns to the played motion.
pub const RELEASE: f64 = 0.2;
/// The share of a leg's length past which its extension is softened.
pub const SOFT: f32 = 0.97;
/// The share of a leg's length no IK target goes past (the knee stays a few degrees bent).
pub const MAX_REACH: f32 = 0.999;
/// Meters: a lock further than this from the played foot (horizontally) lets go, since the
/// played motion has really left (a slide in the source, a blend to another place).
pub const MAX_DRIFT: f32 = 0.3;
/// At most this many legs are tracked (contacts are a bit mask per frame).
pub const MAX_LEGS: usize = 8;

/// A leg: the joints whose rotations the IK changes, hip to ankle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Leg {
    /// The joint whose rotation swings the thigh (the knee's parent).
    pub hip: usize,
    /// The knee (the ankle's parent).
    pub knee: usize,
    /// The ankle: the joint held in place.
    pub ankle: usize,
}

/// The legs of a skeleton: every joint named as a foot or ankle (not a toe) whose parent and
/// grandparent exist, the grandparent not being the root (so the IK never turns the whole
/// body) and both bones having a length. At most [`MAX_LEGS`], in joint order.
#[must_use]
pub fn legs(skeleton: &Skeleton) -> Vec<Leg> {
    let (rest, _) = crate::fk::rest_positions(skeleton);
    let j = &skeleton.joints;
    j.iter()
        .enumerate()
        .filter(|(_, joint)| crate::joints::is_foot(&joint.name))
        .filter_map(|(ankle, joint)| {
            let knee = joint.parent?;
            let hip = j[knee].parent?;
            j[hip].parent?;
            let long = |a: usize, b: usize| rest[a].distance(rest[b]) > 1e-4;
            (long(hip, knee) && long(knee, ankle)).then_some(Leg { hip, knee, ankle })
        })
        .take(MAX_LEGS)
        .collect()
}

/// Per frame, bit `i` set when leg `i` is planted, from the clip's global joint positions
/// (`frames × joints`, meters) at `frame_time` seconds per frame.
#[must_use]
pub fn detect_contacts(
    positions: &[Vec3],
    joints: usize,
    frame_time: f64,
    legs: &[Leg],
) -> Vec<u8> {
    let n = positions.len().checked_div(joints).unwrap_or(0);
    let mut mask = vec![0u8; n];
    if n == 0 || legs.is_empty() {
        return mask;
    }
    let at = |f: usize, j: usize| positions[f * joints + j];
    let mut heights: Vec<f32> = legs
        .iter()
        .flat_map(|l| (0..n).map(move |f| at(f, l.ankle).y))
        .collect();
    // The quantile by an O(n) selection: the same element a sort would put there.
    let nth = ((heights.len() - 1) as f64 * FLOOR_QUANTILE).round() as usize;
    let floor = *heights.select_nth_unstable_by(nth, f32::total_cmp).1;
    let frames_of = |s: f64| (s / frame_time).round() as usize;
    let (min_gap, min_contact) = (frames_of(MIN_GAP), frames_of(MIN_CONTACT));
    for (i, leg) in legs.iter().enumerate() {
        let speed = |f: usize| {
            let (a, b) = (f.saturating_sub(1), (f + 1).min(n - 1));
            if a == b {
                return 0.0;
            }
            let d = at(b, leg.ankle) - at(a, leg.ankle);
            (f64::from(d.x.hypot(d.z)) / ((b - a) as f64 * frame_time)) as f32
        };
        let mut on = vec![false; n];
        let mut planted = false;
        for (f, o) in on.iter_mut().enumerate() {
            let (h, v) = (at(f, leg.ankle).y - floor, speed(f));
            planted = if planted {
                h <= HEIGHT_OFF && v <= SPEED_OFF
            } else {
                h < HEIGHT_ON && v < SPEED_ON
            };
            *o = planted;
        }
        fill_runs(&mut on, false, min_gap, true);
        fill_runs(&mut on, true, min_contact, false);
        for (m, &o) in mask.iter_mut().zip(&on) {
            if o {
                *m |= 1 << i;
            }
        }
    }
    mask
}

/// Set every run of `value` shorter than `shorter_than` to `!value`; with `inner_only`, runs
/// touching either end are kept (a gap is only a gap between two contacts).
fn fill_runs(on: &mut [bool], value: bool, shorter_than: usize, inner_only: bool) {
    let n = on.len();
    let mut f = 0;
    while f < n {
        if on[f] != value {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && on[f] == value {
            f += 1;
        }
        let inner = start > 0 && f < n;
        if f - start < shorter_than && (inner || !inner_only) {
            on[start..f].fill(!value);
        }
    }
}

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
    fn runs_are_filled_and_dropped() {
        let mut on = [
            true, true, false, true, true, true, false, false, false, true,
        ];
        fill_runs(&mut on, false, 2, true);
        assert_eq!(
            on,
            [
                true, true, true, true, true, true, false, false, false, true
            ]
        );
        fill_runs(&mut on, true, 2, false);
        assert_eq!(
            on,
            [
                true, true, true, true, true, true, false, false, false, false
            ]
        );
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
