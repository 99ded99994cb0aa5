//! Claps in a take: the hands meeting at speed, again and again at a steady interval, as
//! performers do on the beat at the start of a take so that it can be synchronised with its
//! music. A clap's time is the minimum of the distance between the two hand joints (refined
//! between frames by a parabola through the three frames around it); a minimum counts when
//! the hands come within [`CLAP_DISTANCE`] of each other after closing at [`CLAP_SPEED`] or
//! faster. The longest run of at least [`MIN_CLAPS`] claps whose intervals stay within
//! [`STEADY`] of their median is the count-in: a straight line fitted through its times gives
//! the beat period (the tempo) and the first clap is taken as the first downbeat.

use crate::body::motion::Motion;

/// Meters between the hand joints under which a minimum can be a clap.
pub const CLAP_DISTANCE: f64 = 0.15;
/// Meters per second the hands must close at, over the [`APPROACH`] before the clap.
pub const CLAP_SPEED: f64 = 0.8;
/// Seconds before a clap over which the closing speed is measured.
pub const APPROACH: f64 = 0.1;
/// Fewest claps that make a count-in.
pub const MIN_CLAPS: usize = 4;
/// How far (a share of the median) an interval may stray and still be steady.
pub const STEADY: f64 = 0.1;

/// The claps of a take and the tempo they give.
#[derive(Debug, Clone, PartialEq)]
pub struct Claps {
    /// Every clap found, seconds from the take's first frame.
    pub times: Vec<f64>,
    /// The steady run taken as the count-in (indices into `times`), if there is one.
    pub count_in: Option<std::ops::Range<usize>>,
    /// Beats per minute of the count-in (one clap per beat).
    pub bpm: Option<f64>,
    /// Seconds: the count-in's first clap, taken as the first downbeat.
    pub first_downbeat: Option<f64>,
}

/// The two hand joints of a skeleton (named as hands, not fingers), in joint order.
#[must_use]
pub fn hands(skeleton: &crate::Skeleton) -> Option<(usize, usize)> {
    let found: Vec<usize> = skeleton
        .joints
        .iter()
        .enumerate()
        .filter(|(_, j)| crate::body::joints::is_hand(&j.name))
        .map(|(i, _)| i)
        .collect();
    match found[..] {
        [a, b] => Some((a, b)),
        _ => None,
    }
}

/// The claps of `motion` (in meters).
#[must_use]
pub fn find_claps(motion: &Motion) -> Claps {
    let none = Claps {
        times: Vec::new(),
        count_in: None,
        bpm: None,
        first_downbeat: None,
    };
    let Some((l, r)) = hands(&motion.skeleton) else {
        return none;
    };
    let n = motion.num_frames();
    if n < 3 {
        return none;
    }
    let jn = motion.skeleton.num_joints();
    let pos = crate::body::fk::forward_kinematics(motion, false).positions;
    let d: Vec<f64> = (0..n)
        .map(|f| f64::from(pos[f * jn + l].distance(pos[f * jn + r])))
        .collect();
    let dt = motion.frame_time;
    let back = ((APPROACH / dt).round() as usize).max(1);
    let mut times = Vec::new();
    for f in 1..n - 1 {
        // The first of two equal frames counts (a clap halfway between two frames).
        let minimum = d[f] < d[f - 1] && d[f] <= d[f + 1];
        if !minimum || d[f] >= CLAP_DISTANCE {
            continue;
        }
        let from = f.saturating_sub(back);
        let closing = (d[from] - d[f]) / ((f - from) as f64 * dt);
        if closing < CLAP_SPEED {
            continue;
        }
        // The parabola's vertex through the three frames around the minimum.
        let (a, b, c) = (d[f - 1], d[f], d[f + 1]);
        let curve = a - 2.0 * b + c;
        let shift = if curve > 1e-12 {
            (0.5 * (a - c) / curve).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        times.push((f as f64 + shift) * dt);
    }
    let count_in = steady_run(&times);
    let (bpm, first_downbeat) = match &count_in {
        Some(run) => {
            let t = &times[run.clone()];
            let period = fitted_period(t);
            (Some(60.0 / period), Some(t[0]))
        }
        None => (None, None),
    };
    Claps {
        times,
        count_in,
        bpm,
        first_downbeat,
    }
}

/// The longest run of at least [`MIN_CLAPS`] times whose intervals stay within [`STEADY`] of
/// the run's median interval (the first such run on ties).
fn steady_run(times: &[f64]) -> Option<std::ops::Range<usize>> {
    let mut best: Option<std::ops::Range<usize>> = None;
    for start in 0..times.len() {
        for end in (start + MIN_CLAPS..=times.len()).rev() {
            if best.as_ref().is_some_and(|b| b.len() >= end - start) {
                break;
            }
            let mut gaps: Vec<f64> = times[start..end].windows(2).map(|w| w[1] - w[0]).collect();
            gaps.sort_by(f64::total_cmp);
            let median = gaps[gaps.len() / 2];
            if median > 0.0 && gaps.iter().all(|g| (g - median).abs() <= STEADY * median) {
                best = Some(start..end);
                break;
            }
        }
    }
    best
}

/// The slope of the least-squares line through `(k, times[k])`: the beat period.
fn fitted_period(times: &[f64]) -> f64 {
    let n = times.len() as f64;
    let mean_k = (n - 1.0) / 2.0;
    let mean_t = times.iter().sum::<f64>() / n;
    let (mut num, mut den) = (0.0, 0.0);
    for (k, t) in times.iter().enumerate() {
        let dk = k as f64 - mean_k;
        num += dk * (t - mean_t);
        den += dk * dk;
    }
    num / den
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_run_is_found_among_strays() {
        let times = [0.1, 0.9, 1.4, 1.9, 2.4, 2.9, 3.4, 5.0];
        assert_eq!(steady_run(&times), Some(1..7));
        assert_eq!(steady_run(&[0.0, 1.0, 1.3, 3.0]), None);
        assert!((fitted_period(&times[1..7]) - 0.5).abs() < 1e-9);
    }
}
