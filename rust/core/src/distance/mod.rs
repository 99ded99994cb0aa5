//! Kovar, Gleicher and Pighin's windowed frame distance, one pair at a time or all pairs at
//! matrix-multiply speed.
//!
//! `D(A_i, B_j)` compares the `k` frames starting at `A_i` with the `k` frames ending at `B_j`
//! as weighted point clouds (one point per joint), after the rotation `theta` about the
//! vertical axis and the floor translation `(x0, z0)` of the B window that minimise
//!
//! ```text
//! D = Σ w ‖p − T(p')‖²,   T(x, y, z) = (x cosθ + z sinθ + x0, y, −x sinθ + z cosθ + z0).
//! ```
//!
//! With centred sums `a = Σw(x x' + z z') − (x̄ x̄' + z̄ z̄')/W` and
//! `b = Σw(x z' − x' z) − (x̄ z̄' − x̄' z̄)/W`, the optimum is `theta = atan2(b, a)` and
//! `D = Σw(y − y')² + Q_xz + Q'_xz − 2√(a² + b²)` (`Q` the centred second moments).
//!
//! The all-pairs pass computes the three cross sums for every frame pair as matrix products
//! of per-frame features, sums them along diagonals with a running update, and never holds
//! more than a strip of `N x (strip width)` values; see [`transition_candidates`].

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};

use glam::Vec3;

use crate::body::floor::Floor;
use crate::error::CoreError;

/// The aligning transform and the distance it leaves, for one pair of windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The minimised weighted sum of squared point distances (units²).
    pub distance: f64,
    /// The placement of the B window that aligns it with the A window.
    pub floor: Floor,
}

/// The default weight of a joint, from its name: the root and the legs carry a dance's
/// weight shifts and floor contact, fingers and eyes hardly matter.
#[must_use]
pub fn default_joint_weight(name: &str, is_root: bool) -> f64 {
    if is_root {
        return 2.0;
    }
    if crate::body::joints::is_fine(name) {
        0.1
    } else if crate::body::joints::is_leg(name) {
        1.5
    } else {
        1.0
    }
}

/// Cooperative progress and cancellation for long passes, shared with the caller's thread.
#[derive(Debug, Default)]
pub struct Progress {
    /// Units of work done so far.
    pub done: AtomicU64,
    /// Units of work in the current stage (0 while unknown).
    pub total: AtomicU64,
    /// Set by the caller to stop the pass; it then returns [`CoreError::Cancelled`].
    pub cancel: AtomicBool,
    /// The stage of a multi-stage job (see [`crate::graph::Stage`]).
    pub stage: AtomicU8,
}

impl Progress {
    /// Enter stage `stage` of `total` units.
    pub fn begin(&self, stage: u8, total: u64) {
        self.stage.store(stage, Ordering::Relaxed);
        self.start(total);
    }

    /// Start a stage of `total` units.
    pub fn start(&self, total: u64) {
        self.done.store(0, Ordering::Relaxed);
        self.total.store(total, Ordering::Relaxed);
    }

    /// Record `units` of work; `Err(Cancelled)` if the caller asked to stop.
    ///
    /// # Errors
    /// [`CoreError::Cancelled`] once [`Progress::cancel`] is set.
    pub fn advance(&self, units: u64) -> Result<(), CoreError> {
        self.done.fetch_add(units, Ordering::Relaxed);
        self.check()
    }

    /// `Err(Cancelled)` if the caller asked to stop.
    ///
    /// # Errors
    /// [`CoreError::Cancelled`] once [`Progress::cancel`] is set.
    pub fn check(&self) -> Result<(), CoreError> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(CoreError::Cancelled)
        } else {
            Ok(())
        }
    }
}

fn check_inputs(positions: &[Vec3], points: usize, weights: &[f64]) -> Result<(), CoreError> {
    if points == 0 || weights.len() != points {
        return Err(CoreError::InvalidArgument(format!(
            "{} weights for {points} points per frame",
            weights.len()
        )));
    }
    if positions.len() % points != 0 {
        return Err(CoreError::InvalidArgument(format!(
            "{} positions is not a whole number of frames of {points} points",
            positions.len()
        )));
    }
    if let Some(m) = weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
        return Err(CoreError::InvalidArgument(format!(
            "weight of point {m} is {}, expected a finite number >= 0",
            weights[m]
        )));
    }
    if weights.iter().sum::<f64>() <= 0.0 {
        return Err(CoreError::InvalidArgument(
            "all point weights are zero".into(),
        ));
    }
    Ok(())
}

/// `D(A_i, B_j)` and its alignment, evaluated directly in `f64` (two-pass centred sums).
///
/// `a` and `b` are frame-major `(frames, points)` positions; the A window is frames
/// `i .. i + window`, the B window frames `j + 1 - window ..= j`.
///
/// # Errors
/// [`CoreError::InvalidArgument`] if a window leaves its clip, `window` is 0, or the weights
/// do not fit the points.
pub fn frame_distance(
    a: &[Vec3],
    i: usize,
    b: &[Vec3],
    j: usize,
    points: usize,
    weights: &[f64],
    window: usize,
) -> Result<Alignment, CoreError> {
    check_inputs(a, points, weights)?;
    check_inputs(b, points, weights)?;
    let (fa, fb) = (a.len() / points, b.len() / points);
    if window == 0 {
        return Err(CoreError::InvalidArgument(
            "window must be at least 1 frame".into(),
        ));
    }
    if i + window > fa {
        return Err(CoreError::InvalidArgument(format!(
            "the window of {window} frames starting at frame {i} of A leaves its {fa} frames"
        )));
    }
    if j >= fb || j + 1 < window {
        return Err(CoreError::InvalidArgument(format!(
            "the window of {window} frames ending at frame {j} of B leaves its {fb} frames"
        )));
    }
    let s = j + 1 - window;
    let pairs = || {
        (0..window).flat_map(move |t| {
            (0..points).map(move |m| {
                let p = a[(i + t) * points + m].as_dvec3();
                let q = b[(s + t) * points + m].as_dvec3();
                (weights[m], p, q)
            })
        })
    };
    let (mut w_sum, mut sx, mut sz, mut sx2, mut sz2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (w, p, q) in pairs() {
        w_sum += w;
        sx += w * p.x;
        sz += w * p.z;
        sx2 += w * q.x;
        sz2 += w * q.z;
    }
    let (mx, mz, mx2, mz2) = (sx / w_sum, sz / w_sum, sx2 / w_sum, sz2 / w_sum);
    let (mut dy, mut q1, mut q2, mut ca, mut cb) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (w, p, q) in pairs() {
        let (u, v, u2, v2) = (p.x - mx, p.z - mz, q.x - mx2, q.z - mz2);
        dy += w * (p.y - q.y) * (p.y - q.y);
        q1 += w * (u * u + v * v);
        q2 += w * (u2 * u2 + v2 * v2);
        ca += w * (u * u2 + v * v2);
        cb += w * (u * v2 - u2 * v);
    }
    let theta = cb.atan2(ca);
    let (sin, cos) = theta.sin_cos();
    Ok(Alignment {
        distance: (dy + q1 + q2 - 2.0 * ca.hypot(cb)).max(0.0),
        floor: Floor {
            theta,
            x0: (sx - sx2 * cos - sz2 * sin) / w_sum,
            z0: (sz + sx2 * sin - sz2 * cos) / w_sum,
        },
    })
}

mod minima;
mod pass;
#[cfg(test)]
mod tests;

pub use minima::{Candidates, Histogram, Minimum, PairSearch, check_minima, transition_candidates};
pub use pass::distance_matrix;
