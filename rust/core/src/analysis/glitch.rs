//! Capture glitches: frames where a joint moves faster than a body can.
//!
//! A joint's speed between two frames is compared with a limit that is the smaller of an
//! absolute human bound ([`SPEED_LIMIT`]) and a multiple of the clip's own fast motion
//! ([`RELATIVE`] times the 99th percentile of every joint's speed, never below
//! [`SPEED_FLOOR`]): a marker swap that throws a hand across the room at 50 m/s is caught in
//! any clip, and so is a 7 m/s jump in a slow one. Fast steps close together (within
//! [`BURST_GAP`]) are one glitch: the joint jumps away and back, and the frames in between
//! are displaced too, so one glitch spans the whole burst.

use std::ops::Range;

use crate::body::motion::Motion;

/// Meters per second no joint of a dancer reaches (a boxer's fist peaks near 10 m/s).
pub const SPEED_LIMIT: f64 = 15.0;
/// How many times the clip's 99th-percentile joint speed a step may reach.
pub const RELATIVE: f64 = 3.0;
/// Meters per second below which no speed is a glitch, however slow the clip.
pub const SPEED_FLOOR: f64 = 6.0;
/// Seconds: glitch steps closer than this belong to one burst.
pub const BURST_GAP: f64 = 0.25;

/// Frames of a clip that are a capture glitch: `frames` (a range of frame indices), in which
/// `joint` moved at `speed` m/s.
#[derive(Debug, Clone, PartialEq)]
pub struct Glitch {
    /// The frames of the glitch.
    pub frames: Range<usize>,
    /// The joint that moved fastest in them.
    pub joint: usize,
    /// Its speed, meters per second.
    pub speed: f64,
}

/// The speed limit of `motion` (in meters) and its glitches, in frame order.
#[must_use]
pub fn find_glitches(motion: &Motion) -> (f64, Vec<Glitch>) {
    let pos = crate::body::fk::forward_kinematics(motion, false).positions;
    glitches_in(&pos, motion.skeleton.num_joints(), motion.frame_time)
}

/// [`find_glitches`] from the global joint positions (`frames × joints`, meters) at
/// `dt` seconds per frame.
#[must_use]
pub fn glitches_in(pos: &[glam::Vec3], jn: usize, dt: f64) -> (f64, Vec<Glitch>) {
    let n = pos.len().checked_div(jn).unwrap_or(0);
    if n < 2 {
        return (SPEED_LIMIT, Vec::new());
    }
    // Every joint's speed over step i (frame i to i + 1), step-major, computed once.
    let speeds: Vec<f64> = (0..(n - 1) * jn)
        .map(|k| f64::from((pos[k + jn] - pos[k]).length()) / dt)
        .collect();
    // Each step's fastest joint and its speed.
    let steps: Vec<(usize, f64)> = speeds
        .chunks_exact(jn)
        .map(|step| {
            step.iter()
                .copied()
                .enumerate()
                .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
        })
        .collect();
    // The 99th percentile: an O(n) selection, the same element a sort would put there.
    let mut speeds = speeds;
    let at = (speeds.len() - 1) * 99 / 100;
    let p99 = *speeds.select_nth_unstable_by(at, f64::total_cmp).1;
    let limit = SPEED_LIMIT.min((RELATIVE * p99).max(SPEED_FLOOR));
    let gap = ((BURST_GAP / dt).round() as usize).max(1);
    let mut out: Vec<Glitch> = Vec::new();
    for (i, &(joint, speed)) in steps.iter().enumerate() {
        if speed <= limit {
            continue;
        }
        // Frames i and i + 1 are on either side of the jump; a burst spans its steps.
        match out.last_mut() {
            Some(g) if i <= g.frames.end + gap => {
                g.frames.end = i + 2;
                if speed > g.speed {
                    (g.joint, g.speed) = (joint, speed);
                }
            }
            _ => out.push(Glitch {
                frames: i..i + 2,
                joint,
                speed,
            }),
        }
    }
    // A glitch at the very start leaves out the frames before it too: the take's first
    // frames are where captures settle.
    if let Some(g) = out.first_mut() {
        if g.frames.start <= gap {
            g.frames.start = 0;
        }
    }
    (limit, out)
}
