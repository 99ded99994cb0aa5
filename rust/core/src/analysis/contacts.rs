//! Foot contacts: which joints are the legs, and when each foot is planted.
//!
//! **Contact rule** (per clip, per leg, on the ankle joint, in meters): the ankle's floor
//! level is the [`FLOOR_QUANTILE`] of both ankles' heights over the clip (takes are rarely
//! at exactly `y = 0`, and an ankle sits above the floor). A contact starts when the ankle is
//! within [`HEIGHT_ON`] of that level and its horizontal speed is under [`SPEED_ON`], and
//! ends when it rises past [`HEIGHT_OFF`] or moves faster than [`SPEED_OFF`] (hysteresis, so
//! noise near a threshold does not flicker). Gaps shorter than [`MIN_GAP`] are closed, then
//! contacts shorter than [`MIN_CONTACT`] are dropped.
//!

use glam::Vec3;

use crate::body::motion::Motion;
use crate::body::skeleton::Skeleton;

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
    let (rest, _) = crate::body::fk::rest_positions(skeleton);
    let j = &skeleton.joints;
    j.iter()
        .enumerate()
        .filter(|(_, joint)| crate::body::joints::is_foot(&joint.name))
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

/// A motion's legs and, per frame, which of them are planted (one pass of FK): what a
/// database clip's contacts are, for callers that have only the motion.
#[must_use]
pub fn motion_contacts(motion: &Motion) -> (Vec<Leg>, Vec<u8>) {
    let legs = legs(&motion.skeleton);
    let pos = crate::body::fk::forward_kinematics(motion, false).positions;
    let mask = detect_contacts(&pos, motion.skeleton.num_joints(), motion.frame_time, &legs);
    (legs, mask)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
