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

use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};

use glam::Vec3;
use multiversion::multiversion;
use rayon::prelude::*;

use crate::error::CoreError;
use crate::gemm::gemm_abt;

/// The aligning transform and the distance it leaves, for one pair of windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The minimised weighted sum of squared point distances (units²).
    pub distance: f64,
    /// Rotation of the B window about the vertical axis, radians.
    pub theta: f64,
    /// Floor translation applied after the rotation, x.
    pub x0: f64,
    /// Floor translation applied after the rotation, z.
    pub z0: f64,
}

/// The default weight of a joint, from its name: the root and the legs carry a dance's
/// weight shifts and floor contact, fingers and eyes hardly matter.
#[must_use]
pub fn default_joint_weight(name: &str, is_root: bool) -> f64 {
    if is_root {
        return 2.0;
    }
    if crate::joints::is_fine(name) {
        0.1
    } else if crate::joints::is_leg(name) {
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
        theta,
        x0: (sx - sx2 * cos - sz2 * sin) / w_sum,
        z0: (sz + sx2 * sin - sz2 * cos) / w_sum,
    })
}

/// Per-frame features and per-window sums of a set of clips, laid end to end.
///
/// Each frame's points are split into the frame's weighted centroid `c` and offsets `r` from
/// it. The cross sums then separate exactly, `Σ_m w p·p' = W_p c·c' + Σ_m w r·r'`, because
/// `Σ_m w r = 0`: the matrix products see only body-sized offsets (where `f32` is ample) and
/// the large centroid terms are added in `f64`.
struct Prepared {
    frames: usize,
    points: usize,
    window: usize,
    /// `(frames, 2P)`: `[√w r_x | √w r_z]`.
    xz: Vec<f32>,
    /// `(frames, 2P)`: `[√w r_z | −√w r_x]`, the right-hand side of the `b` products.
    zx: Vec<f32>,
    /// `(frames, P)`: `√w r_y`.
    y: Vec<f32>,
    /// Weighted centroid of each frame (clip-centred on the floor, shifted in y).
    cx: Vec<f64>,
    cy: Vec<f64>,
    cz: Vec<f64>,
    /// Weight of one frame's points.
    w_frame: f64,
    /// Per window start `s` (window `s .. s + k`): `Σ w x`, `Σ w z`, `Σ w y²` and the centred
    /// floor moment `Σ w ((x − x̄/W)² + (z − z̄/W)²)`.
    sx: Vec<f64>,
    sz: Vec<f64>,
    syy: Vec<f64>,
    qxz: Vec<f64>,
    /// Whether the window starting at `s` lies inside one clip (where not, `qxz` is `+inf`).
    start_valid: Vec<bool>,
    /// Each clip's frame range.
    clips: Vec<Range<usize>>,
    clip_of: Vec<u32>,
}

impl Prepared {
    fn new(clips: &[&[Vec3]], points: usize, weights: &[f64], window: usize, y_shift: f64) -> Self {
        let frames: usize = clips.iter().map(|c| c.len() / points).sum();
        let p = points;
        let w_frame: f64 = weights.iter().sum();
        let sqrt_w: Vec<f64> = weights.iter().map(|w| w.sqrt()).collect();
        let mut me = Prepared {
            frames,
            points,
            window,
            xz: vec![0.0; frames * 2 * p],
            zx: vec![0.0; frames * 2 * p],
            y: vec![0.0; frames * p],
            cx: vec![0.0; frames],
            cy: vec![0.0; frames],
            cz: vec![0.0; frames],
            w_frame,
            sx: vec![0.0; frames],
            sz: vec![0.0; frames],
            syy: vec![0.0; frames],
            qxz: vec![f64::INFINITY; frames],
            start_valid: vec![false; frames],
            clips: Vec::with_capacity(clips.len()),
            clip_of: vec![0; frames],
        };
        let mut r2xz = vec![0.0; frames];
        let mut r2y = vec![0.0; frames];
        let mut base = 0;
        for (ci, clip) in clips.iter().enumerate() {
            let nf = clip.len() / p;
            let range = base..base + nf;
            for f in 0..nf {
                let pts = &clip[f * p..(f + 1) * p];
                let mut c = glam::DVec3::ZERO;
                for (q, w) in pts.iter().zip(weights) {
                    c += q.as_dvec3() * *w;
                }
                let c = c / w_frame;
                let g = base + f;
                me.cx[g] = c.x;
                me.cy[g] = c.y - y_shift;
                me.cz[g] = c.z;
                me.clip_of[g] = ci as u32;
                let (mut sxz, mut sy) = (0.0, 0.0);
                for (m, q) in pts.iter().enumerate() {
                    let r = q.as_dvec3() - c;
                    let w = weights[m];
                    sxz += w * (r.x * r.x + r.z * r.z);
                    sy += w * r.y * r.y;
                    let sw = sqrt_w[m];
                    let row = g * 2 * p;
                    me.xz[row + m] = (sw * r.x) as f32;
                    me.xz[row + p + m] = (sw * r.z) as f32;
                    me.zx[row + m] = (sw * r.z) as f32;
                    me.zx[row + p + m] = (-sw * r.x) as f32;
                    me.y[g * p + m] = (sw * r.y) as f32;
                }
                r2xz[g] = sxz;
                r2y[g] = sy;
            }
            // Centre the clip on the floor: the distance ignores floor translation, and small
            // coordinates keep the f64 cancellations in the combine step harmless.
            if nf > 0 {
                let mx = me.cx[range.clone()].iter().sum::<f64>() / nf as f64;
                let mz = me.cz[range.clone()].iter().sum::<f64>() / nf as f64;
                me.cx[range.clone()].iter_mut().for_each(|v| *v -= mx);
                me.cz[range.clone()].iter_mut().for_each(|v| *v -= mz);
            }
            for s in range.clone() {
                if s + window > range.end {
                    break;
                }
                me.start_valid[s] = true;
                let t = s..s + window;
                let (ax, az) = (
                    me.cx[t.clone()].iter().sum::<f64>(),
                    me.cz[t.clone()].iter().sum::<f64>(),
                );
                let (mx, mz) = (ax / window as f64, az / window as f64);
                let mut q = 0.0;
                let mut yy = 0.0;
                for f in t {
                    q += r2xz[f] + w_frame * ((me.cx[f] - mx).powi(2) + (me.cz[f] - mz).powi(2));
                    yy += r2y[f] + w_frame * me.cy[f] * me.cy[f];
                }
                me.sx[s] = w_frame * ax;
                me.sz[s] = w_frame * az;
                me.syy[s] = yy;
                me.qxz[s] = q;
            }
            me.clips.push(range);
            base += nf;
        }
        me
    }
}

/// Rows of G (frames of the row set) per matrix-multiply call.
const CHUNK: usize = 256;

/// The element type of a row of distances: `f64` for the matrix the API returns, `f32` for
/// the streaming minimum search (half the memory traffic, twice the SIMD lanes).
trait Element: Copy + Send + Sync + PartialOrd + 'static {
    const INF: Self;
    /// Whether the combine takes its square root in `f64` (see [`combine`]).
    const EXACT: bool;
    fn from_f64(v: f64) -> Self;
}

impl Element for f64 {
    const INF: Self = f64::INFINITY;
    const EXACT: bool = true;
    fn from_f64(v: f64) -> Self {
        v
    }
}

impl Element for f32 {
    const INF: Self = f32::INFINITY;
    const EXACT: bool = false;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

/// Receives one row of distances of a strip: `d[h + 1]` is `D(i, c_lo + h)`, `+inf` where a
/// window is invalid; `band` is the row's trivial band (columns, possibly empty).
trait RowSink<T: Element>: Send {
    /// `d` is padded: `d[0]` and `d[last]` are `+inf`. A sink may swap the buffer for another
    /// of the same length and padding.
    fn row(&mut self, i: usize, c_lo: usize, d: &mut Vec<T>, band: Range<usize>);
    fn finish(&mut self, c_lo: usize);
}

/// Per-row constants of the combine step: the A window's sums and the window weight.
#[derive(Clone, Copy)]
struct RowTerms {
    sx: f64,
    sz: f64,
    syy: f64,
    qxz: f64,
    inv_w: f64,
}

/// One row frame's centroid, times the frame weight, and its G row (f32, `[G_a|G_b|G_y]`).
#[derive(Clone, Copy)]
struct GRow<'a> {
    g: &'a [f32],
    c: [f64; 3],
}

/// The column frames' centroids and per-window sums, sliced to one strip.
struct ColTerms<'a> {
    cx: &'a [f64],
    cy: &'a [f64],
    cz: &'a [f64],
    sx: &'a [f64],
    sz: &'a [f64],
    syy: &'a [f64],
    /// `+inf` where the window leaves its clip, which makes the distance `+inf`.
    qxz: &'a [f64],
}

/// The closed form of the module docs, for one element.
#[allow(
    clippy::inline_always,
    reason = "the innermost loop of the multiversioned pass: it must inline into each SIMD clone"
)]
#[inline(always)]
#[allow(
    clippy::too_many_arguments,
    reason = "the hot loops take their slices unbundled so each call inlines and vectorises"
)]
fn combine(
    exact: bool,
    r: &RowTerms,
    a: f64,
    b: f64,
    y: f64,
    sx: f64,
    sz: f64,
    syy: f64,
    qxz: f64,
) -> f64 {
    let a = a - (r.sx * sx + r.sz * sz) * r.inv_w;
    let b = b - (r.sx * sz - sx * r.sz) * r.inv_w;
    let m2 = a * a + b * b;
    // The square root is the slowest step; in f32 it costs a third and errs by about 1e-7 of
    // sqrt(a² + b²) (comparable to the f32 products), plenty for finding minima, which are
    // then re-evaluated exactly. The matrix the API returns uses the f64 root.
    let m = if exact {
        m2.sqrt()
    } else {
        f64::from((m2 as f32).sqrt())
    };
    r.syy + syy - 2.0 * y + r.qxz + qxz - 2.0 * m
}

/// One step down every diagonal of the window sums, fused with the combine:
/// `H(i, c) = H(i-1, c-1) + G(i+k-1, c) - G(i-1, c-k)` (G's centroid part added in `f64`), then
/// `D(i, c)`, for the strip's columns `h = 1 .. n`. SIMD-dispatched at run time.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma", "aarch64+neon"))]
#[allow(
    clippy::too_many_arguments,
    reason = "the hot loops take their slices unbundled so each call inlines and vectorises"
)]
fn row_kernel<T: Element>(
    k: usize,
    cg: usize,
    add: GRow<'_>,
    sub: GRow<'_>,
    cols: &ColTerms<'_>,
    r: RowTerms,
    prev: &[Vec<f64>; 3],
    next: &mut [Vec<f64>; 3],
    d: &mut [T],
) {
    // `d` is padded: column h is d[h + 1]; this fills columns 1 .. n.
    let n = d.len() - 3;
    let [na, nb, ny] = next;
    let (na, nb, ny) = (&mut na[1..=n], &mut nb[1..=n], &mut ny[1..=n]);
    let (pa, pb, py) = (&prev[0][..n], &prev[1][..n], &prev[2][..n]);
    let (aa, ab, ay) = (
        &add.g[k..k + n],
        &add.g[cg + k..cg + k + n],
        &add.g[2 * cg + k..2 * cg + k + n],
    );
    let (sa, sb, sy) = (&sub.g[..n], &sub.g[cg..cg + n], &sub.g[2 * cg..2 * cg + n]);
    let (xa, ya, za) = (&cols.cx[k..k + n], &cols.cy[k..k + n], &cols.cz[k..k + n]);
    let (xs, ys, zs) = (&cols.cx[..n], &cols.cy[..n], &cols.cz[..n]);
    let (csx, csz, csy, cq) = (
        &cols.sx[1..=n],
        &cols.sz[1..=n],
        &cols.syy[1..=n],
        &cols.qxz[1..=n],
    );
    let out = &mut d[2..=n + 1];
    let ([ax, ay_, az], [sx_, sy_, sz_]) = (add.c, sub.c);
    for h in 0..n {
        let ga = pa[h] + (f64::from(aa[h]) + ax * xa[h] + az * za[h])
            - (f64::from(sa[h]) + sx_ * xs[h] + sz_ * zs[h]);
        let gb = pb[h] + (f64::from(ab[h]) + ax * za[h] - az * xa[h])
            - (f64::from(sb[h]) + sx_ * zs[h] - sz_ * xs[h]);
        let gy = py[h] + (f64::from(ay[h]) + ay_ * ya[h]) - (f64::from(sy[h]) + sy_ * ys[h]);
        na[h] = ga;
        nb[h] = gb;
        ny[h] = gy;
        // An invalid column window has qxz = +inf, so its distance is +inf too.
        out[h] =
            T::from_f64(combine(T::EXACT, &r, ga, gb, gy, csx[h], csz[h], csy[h], cq[h]).max(0.0));
    }
}

/// One strip of columns `[j0, j1)` over every row: matrix products into a ring of G rows,
/// running diagonal window sums, the combine, and the sink.
#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn strip<T: Element, S: RowSink<T>>(
    rows: &Prepared,
    cols: &Prepared,
    band: usize,
    same: bool,
    cols_range: Range<usize>,
    sink: &mut S,
    progress: &Progress,
) -> Result<(), CoreError> {
    let k = rows.window;
    let p = rows.points;
    if rows.frames < k || cols.frames < k {
        return Ok(());
    }
    let c_lo = cols_range.start.saturating_sub(1).max(k - 1);
    let c_hi = (cols_range.end + 1).min(cols.frames);
    if c_lo >= c_hi {
        return Ok(());
    }
    let g_lo = c_lo + 1 - k;
    let cg = c_hi - g_lo;
    let ch = c_hi - c_lo;
    // The strip's right-hand features, packed: [xz rows of its columns; zx rows of them].
    let mut right_xz = Vec::with_capacity(2 * cg * 2 * p);
    right_xz.extend_from_slice(&cols.xz[g_lo * 2 * p..c_hi * 2 * p]);
    right_xz.extend_from_slice(&cols.zx[g_lo * 2 * p..c_hi * 2 * p]);
    let right_y = &cols.y[g_lo * p..c_hi * p];
    let (ccx, ccy, ccz) = (
        &cols.cx[g_lo..c_hi],
        &cols.cy[g_lo..c_hi],
        &cols.cz[g_lo..c_hi],
    );
    let wf = rows.w_frame;
    // Ring of G rows (f32 products of the offsets): [G_a (cg) | G_b (cg) | G_y (cg)]. Row i
    // of the distances needs rows i - 1 ..= i + k - 1.
    let cap = CHUNK * (1 + (k + 1).div_ceil(CHUNK));
    let stride = 3 * cg;
    let mut ring = vec![0.0f32; cap * stride];
    let mut computed = 0usize;
    let mut hp = [vec![0.0f64; ch], vec![0.0f64; ch], vec![0.0f64; ch]];
    let mut hn = hp.clone();
    // Padded with +inf on both sides, for the sinks' 3 x 3 tests.
    let mut d = vec![T::INF; ch + 2];
    let inv_w = 1.0 / (wf * k as f64);
    let s = g_lo..g_lo + ch;
    let col_terms = ColTerms {
        cx: ccx,
        cy: ccy,
        cz: ccz,
        sx: &cols.sx[s.clone()],
        sz: &cols.sz[s.clone()],
        syy: &cols.syy[s.clone()],
        qxz: &cols.qxz[s],
    };
    let last = rows.frames - k;
    for i in 0..=last {
        while computed < i + k {
            let m = CHUNK.min(rows.frames - computed);
            let slot = computed % cap;
            let out = &mut ring[slot * stride..(slot + m) * stride];
            let a = &rows.xz[computed * 2 * p..(computed + m) * 2 * p];
            gemm_abt(m, 2 * cg, 2 * p, a, 2 * p, &right_xz, 2 * p, out, stride);
            let ay = &rows.y[computed * p..(computed + m) * p];
            gemm_abt(m, cg, p, ay, p, right_y, p, &mut out[2 * cg..], stride);
            computed += m;
        }
        let grow = |f: usize| GRow {
            g: &ring[(f % cap) * stride..(f % cap + 1) * stride],
            c: [wf * rows.cx[f], wf * rows.cy[f], wf * rows.cz[f]],
        };
        // Element (f, q) of the full cross sums: offsets (f32) plus centroids (f64).
        let full = |f: usize, q: usize| -> [f64; 3] {
            let r = grow(f);
            let [x, y, z] = r.c;
            [
                f64::from(r.g[q]) + x * ccx[q] + z * ccz[q],
                f64::from(r.g[cg + q]) + x * ccz[q] - z * ccx[q],
                f64::from(r.g[2 * cg + q]) + y * ccy[q],
            ]
        };
        let terms = RowTerms {
            sx: rows.sx[i],
            sz: rows.sz[i],
            syy: rows.syy[i],
            qxz: rows.qxz[i],
            inv_w,
        };
        // The first column of the strip (and every column of the first row): k terms directly.
        let first = if i == 0 { ch } else { 1 };
        for h in 0..first {
            let mut acc = [0.0f64; 3];
            for t in 0..k {
                let v = full(i + t, h + t);
                for q in 0..3 {
                    acc[q] += v[q];
                }
            }
            for (q, hv) in hn.iter_mut().enumerate() {
                hv[h] = acc[q];
            }
            let v = combine(
                T::EXACT,
                &terms,
                acc[0],
                acc[1],
                acc[2],
                col_terms.sx[h],
                col_terms.sz[h],
                col_terms.syy[h],
                col_terms.qxz[h],
            );
            d[h + 1] = T::from_f64(v.max(0.0));
        }
        if i > 0 {
            row_kernel::<T>(
                k,
                cg,
                grow(i + k - 1),
                grow(i - 1),
                &col_terms,
                terms,
                &hp,
                &mut hn,
                &mut d,
            );
        }
        std::mem::swap(&mut hp, &mut hn);
        if !rows.start_valid[i] {
            d.fill(T::INF);
        }
        let band_range = if same && band > 0 {
            let clip = &rows.clips[rows.clip_of[i] as usize];
            let centre = i + k - 1;
            (centre + 1).saturating_sub(band).max(clip.start)..(centre + band).min(clip.end)
        } else {
            0..0
        };
        sink.row(i, c_lo, &mut d, band_range);
        if i % 64 == 63 {
            progress.advance(64)?;
        }
    }
    progress.advance(((last + 1) % 64) as u64)?;
    sink.finish(c_lo);
    Ok(())
}

/// Split `[0, cols)` into strips so that every core gets several and each is at most 1024
/// columns wide (its ring of G rows then stays within a few megabytes).
fn strips(cols: usize) -> Vec<Range<usize>> {
    let threads = rayon::current_num_threads().max(1);
    let width = cols.div_ceil(4 * threads).clamp(64, 1024);
    (0..cols.div_ceil(width))
        .map(|s| s * width..((s + 1) * width).min(cols))
        .collect()
}

/// The full distance matrix of A against B: element `(i, c)` is `D(A_i, B_{c + window - 1})`,
/// shape `(frames_A - window + 1, frames_B - window + 1)`, row-major.
///
/// Computed by the same tiled pass as [`transition_candidates`]; for inputs small enough to
/// hold the whole matrix.
///
/// # Errors
/// [`CoreError::InvalidArgument`] on bad weights or a clip shorter than the window;
/// [`CoreError::Cancelled`] if `progress` is cancelled.
pub fn distance_matrix(
    a: &[Vec3],
    b: &[Vec3],
    points: usize,
    weights: &[f64],
    window: usize,
    progress: &Progress,
) -> Result<(usize, usize, Vec<f64>), CoreError> {
    check_inputs(a, points, weights)?;
    check_inputs(b, points, weights)?;
    let (fa, fb) = (a.len() / points, b.len() / points);
    if window == 0 || fa < window || fb < window {
        return Err(CoreError::InvalidArgument(format!(
            "a window of {window} frames needs clips of at least that many frames \
             (got {fa} and {fb})"
        )));
    }
    let y_shift = mean_y(&[a, b]);
    let ra = Prepared::new(&[a], points, weights, window, y_shift);
    let rb = Prepared::new(&[b], points, weights, window, y_shift);
    let (nr, nc) = (fa - window + 1, fb - window + 1);
    let parts = strips(fb);
    progress.start((parts.len() * nr) as u64);
    let blocks: Vec<MatrixSink> = parts
        .into_par_iter()
        .map(|cols| {
            let mut sink = MatrixSink {
                cols: cols.start.max(window - 1)..cols.end,
                data: Vec::new(),
            };
            strip::<f64, _>(&ra, &rb, 0, false, cols, &mut sink, progress).map(|()| sink)
        })
        .collect::<Result<_, _>>()?;
    let mut out = vec![0.0; nr * nc];
    for blk in &blocks {
        let w = blk.cols.len();
        if w == 0 {
            continue;
        }
        let c0 = blk.cols.start + 1 - window;
        for (i, row) in blk.data.chunks_exact(w).enumerate() {
            out[i * nc + c0..i * nc + c0 + w].copy_from_slice(row);
        }
    }
    Ok((nr, nc, out))
}

fn mean_y(clips: &[&[Vec3]]) -> f64 {
    let n: usize = clips.iter().map(|c| c.len()).sum();
    if n == 0 {
        return 0.0;
    }
    clips
        .iter()
        .flat_map(|c| c.iter())
        .map(|p| f64::from(p.y))
        .sum::<f64>()
        / n as f64
}

struct MatrixSink {
    cols: Range<usize>,
    data: Vec<f64>,
}

impl RowSink<f64> for MatrixSink {
    fn row(&mut self, _i: usize, c_lo: usize, d: &mut Vec<f64>, _band: Range<usize>) {
        if !self.cols.is_empty() {
            self.data
                .extend_from_slice(&d[self.cols.start - c_lo + 1..=self.cols.end - c_lo]);
        }
    }
    fn finish(&mut self, _c_lo: usize) {}
}

/// Every how many rows the distance histogram samples (cheap, and plenty for a quantile).
const SAMPLE_ROWS: usize = 8;
/// Histogram bins: the top bits of the `f32` value (sign, exponent and 5 mantissa bits).
const HIST_SHIFT: u32 = 18;
const HIST_BINS: usize = 1 << (31 - HIST_SHIFT);

/// A log-spaced histogram of distances, for relative thresholds.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    /// Samples counted.
    pub samples: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: vec![0; HIST_BINS],
            samples: 0,
        }
    }
}

impl Histogram {
    fn add(&mut self, v: f32) {
        let bin = (v.to_bits() >> HIST_SHIFT) as usize;
        self.counts[bin.min(HIST_BINS - 1)] += 1;
        self.samples += 1;
    }

    fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.samples += other.samples;
    }

    /// The `q`-quantile (0..1) of the sampled distances, interpolated within its bin (bins
    /// are about 3% wide); `None` without samples.
    #[must_use]
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.samples == 0 {
            return None;
        }
        let target = (q.clamp(0.0, 1.0) * self.samples as f64).max(0.0);
        let mut seen = 0u64;
        for (bin, &c) in self.counts.iter().enumerate() {
            if c > 0 && (seen + c) as f64 >= target {
                let lo = f64::from(f32::from_bits((bin as u32) << HIST_SHIFT));
                let hi = f64::from(f32::from_bits(((bin as u32) + 1) << HIST_SHIFT));
                let frac = ((target - seen as f64) / c as f64).clamp(0.0, 1.0);
                return Some(lo + (hi - lo) * frac);
            }
            seen += c;
        }
        None
    }
}

/// A local minimum of the distance matrix: the A window starting at frame `from`, the B window
/// ending at frame `to` (indices into the clips laid end to end), and `D` (`f32`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Minimum {
    /// First frame of the A window.
    pub from: u32,
    /// Last frame of the B window.
    pub to: u32,
    /// The distance there.
    pub distance: f32,
}

/// What the all-pairs pass found.
#[derive(Debug, Clone, Default)]
pub struct Candidates {
    /// Local minima outside the trivial band, sorted by `(from, to)`.
    pub minima: Vec<Minimum>,
    /// Sampled distribution of all valid distances (outside the trivial band).
    pub histogram: Histogram,
    /// Frame pairs evaluated with both windows inside a clip.
    pub pairs: u64,
}

struct MinimaSink {
    own: Range<usize>,
    /// The last three rows: (row index, distances padded with `+inf` on both sides, band).
    ring: [(usize, Vec<f32>, Range<usize>); 3],
    filled: usize,
    mask: Vec<u8>,
    inf_row: Vec<f32>,
    out: Candidates,
}

/// `mask[h] = 1` where `mid[h + 1]` is a local minimum of its 3 x 3 neighbourhood (rows padded
/// by one column each side). Earlier neighbours in row-major order must be strictly larger,
/// later ones larger or equal, so a plateau yields one minimum. Branch-free, so it vectorises.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma", "aarch64+neon"))]
#[allow(
    clippy::needless_bitwise_bool,
    reason = "branch-free on purpose: the comparisons vectorise, short-circuits would not"
)]
fn minima_mask(up: &[f32], mid: &[f32], down: &[f32], mask: &mut [u8]) -> (usize, u64) {
    let n = mask.len();
    let (up, mid, down) = (&up[..n + 2], &mid[..n + 2], &down[..n + 2]);
    let (mut minima, mut finite) = (0usize, 0u64);
    for h in 0..n {
        let v = mid[h + 1];
        let m = (v < mid[h])
            & (v <= mid[h + 2])
            & (v < up[h])
            & (v < up[h + 1])
            & (v < up[h + 2])
            & (v <= down[h])
            & (v <= down[h + 1])
            & (v <= down[h + 2]);
        mask[h] = u8::from(m);
        minima += usize::from(m);
        finite += u64::from(v.is_finite());
    }
    (minima, finite)
}

impl MinimaSink {
    fn new(own: Range<usize>) -> Self {
        MinimaSink {
            own,
            ring: Default::default(),
            filled: 0,
            mask: Vec::new(),
            inf_row: Vec::new(),
            out: Candidates::default(),
        }
    }

    /// Test the middle row against its neighbours (`above`/`below` absent at the edges).
    fn test(&mut self, c_lo: usize, above: Option<usize>, below: Option<usize>) {
        let (row, band) = (self.ring[1].0, self.ring[1].2.clone());
        let centre = &self.ring[1].1;
        if self.inf_row.len() != centre.len() {
            self.inf_row = vec![f32::INFINITY; centre.len()];
        }
        let up = above.map_or(&self.inf_row[..], |s| &self.ring[s].1[..]);
        let down = below.map_or(&self.inf_row[..], |s| &self.ring[s].1[..]);
        let own = self.own.start - c_lo..self.own.end - c_lo;
        if own.is_empty() {
            return;
        }
        // Padded: column h of the strip is at index h + 1.
        let band_h = band.start.max(self.own.start).saturating_sub(c_lo)
            ..band.end.min(self.own.end).saturating_sub(c_lo);
        let in_band = if band_h.is_empty() {
            0
        } else {
            centre[band_h.start + 1..=band_h.end]
                .iter()
                .filter(|v| v.is_finite())
                .count() as u64
        };
        self.mask.resize(own.len(), 0);
        let (minima, finite) = minima_mask(
            &up[own.start..own.end + 2],
            &centre[own.start..own.end + 2],
            &down[own.start..own.end + 2],
            &mut self.mask,
        );
        self.out.pairs += finite - in_band;
        if row % SAMPLE_ROWS == 0 {
            for h in own.clone() {
                let v = centre[h + 1];
                if v.is_finite() && !band_h.contains(&h) {
                    self.out.histogram.add(v);
                }
            }
        }
        if minima == 0 {
            return;
        }
        for (b, _) in self.mask.iter().enumerate().filter(|(_, m)| **m != 0) {
            let h = own.start + b;
            if !band_h.contains(&h) {
                self.out.minima.push(Minimum {
                    from: row as u32,
                    to: (c_lo + h) as u32,
                    distance: centre[h + 1],
                });
            }
        }
    }
}

impl RowSink<f32> for MinimaSink {
    fn row(&mut self, i: usize, c_lo: usize, d: &mut Vec<f32>, band: Range<usize>) {
        // Rotate: slot 2 is the newest row; the oldest buffer goes back to the strip.
        self.ring.rotate_left(1);
        let slot = &mut self.ring[2];
        if slot.1.len() != d.len() {
            slot.1 = vec![f32::INFINITY; d.len()];
        }
        std::mem::swap(&mut slot.1, d);
        slot.0 = i;
        slot.2 = band;
        self.filled += 1;
        if self.filled >= 2 {
            let above = (self.filled >= 3).then_some(0);
            self.test(c_lo, above, Some(2));
        }
    }

    fn finish(&mut self, c_lo: usize) {
        if self.filled >= 1 {
            self.ring.rotate_left(1);
            let above = (self.filled >= 2).then_some(0);
            self.test(c_lo, above, None);
        }
    }
}

/// Local minima of `D` over every pair of frames of every pair of clips (a clip with itself
/// included), streaming: the pass never holds more than a ring of rows per strip.
///
/// `clips` are frame-major `(frames, points)` positions in meters. Pairs of the same clip
/// with `|to − (from + window − 1)| < band` form the trivial band (there `D` is near 0 because
/// the windows overlap); they are neither candidates nor sampled.
///
/// # Errors
/// [`CoreError::InvalidArgument`] on bad weights or window; [`CoreError::Cancelled`] if
/// `progress` is cancelled.
pub fn transition_candidates(
    clips: &[&[Vec3]],
    points: usize,
    weights: &[f64],
    window: usize,
    band: usize,
    progress: &Progress,
) -> Result<Candidates, CoreError> {
    for c in clips {
        check_inputs(c, points, weights)?;
    }
    if window == 0 {
        return Err(CoreError::InvalidArgument(
            "window must be at least 1 frame".into(),
        ));
    }
    let prep = Prepared::new(clips, points, weights, window, mean_y(clips));
    let n = prep.frames;
    let parts = strips(n);
    let rows = (n + 1).saturating_sub(window);
    progress.start((parts.len() * rows) as u64);
    let found: Vec<Candidates> = parts
        .into_par_iter()
        .map(|cols| {
            let mut sink = MinimaSink::new(cols.start.max(window.saturating_sub(1))..cols.end);
            strip::<f32, _>(&prep, &prep, band, true, cols, &mut sink, progress).map(|()| sink.out)
        })
        .collect::<Result<_, _>>()?;
    let mut all = Candidates::default();
    for f in &found {
        all.minima.extend_from_slice(&f.minima);
        all.histogram.merge(&f.histogram);
        all.pairs += f.pairs;
    }
    all.minima.sort_by_key(|m| (m.from, m.to));
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wave(frames: usize, points: usize, phase: f32, shift: Vec3, yaw: f32) -> Vec<Vec3> {
        let rot = glam::Quat::from_rotation_y(yaw);
        (0..frames)
            .flat_map(|f| {
                (0..points).map(move |m| {
                    let t = f as f32 * 0.05 + phase;
                    let p = Vec3::new(
                        (t + m as f32).sin() * 0.3 + t * 0.2,
                        1.0 + (t * 1.3 + m as f32 * 0.7).cos() * 0.4,
                        (t * 0.7 - m as f32).cos() * 0.3,
                    );
                    rot * p + shift
                })
            })
            .collect()
    }

    #[test]
    fn matrix_matches_direct_evaluation() {
        let p = 5;
        let w: Vec<f64> = (0..p).map(|m| 0.5 + m as f64 * 0.3).collect();
        let a = wave(70, p, 0.0, Vec3::new(3.0, 0.0, -2.0), 0.4);
        let b = wave(90, p, 1.0, Vec3::new(-1.0, 0.0, 4.0), -1.1);
        let k = 7;
        let (nr, nc, m) = distance_matrix(&a, &b, p, &w, k, &Progress::default()).unwrap();
        assert_eq!((nr, nc), (64, 84));
        // B is A rotated, moved and delayed by 20 frames, so D vanishes on one diagonal: the
        // absolute part of the tolerance is relative to the matrix's typical value.
        let scale = m.iter().sum::<f64>() / m.len() as f64;
        let mut zeros = 0;
        for i in 0..nr {
            for c in 0..nc {
                let want = frame_distance(&a, i, &b, c + k - 1, p, &w, k)
                    .unwrap()
                    .distance;
                let got = m[i * nc + c];
                zeros += usize::from(want < 1e-9 * scale);
                assert!(
                    (got - want).abs() <= 1e-4 * want + 1e-7 * scale,
                    "({i}, {c}): {got} vs {want}"
                );
            }
        }
        assert!(
            zeros > 20,
            "the delayed copy should match on a diagonal ({zeros})"
        );
    }

    #[test]
    fn minima_are_local_minima_of_the_matrix() {
        let p = 4;
        let w = vec![1.0; p];
        let a = wave(150, p, 0.0, Vec3::ZERO, 0.0);
        let k = 5;
        let band = 6;
        let found = transition_candidates(&[&a], p, &w, k, band, &Progress::default()).unwrap();
        let (nr, nc, m) = distance_matrix(&a, &a, p, &w, k, &Progress::default()).unwrap();
        let at = |i: isize, c: isize| -> f64 {
            if i < 0 || c < 0 || i >= nr as isize || c >= nc as isize {
                f64::INFINITY
            } else {
                m[i as usize * nc + c as usize]
            }
        };
        let mut want = Vec::new();
        for i in 0..nr as isize {
            for c in 0..nc as isize {
                let j = c + k as isize - 1;
                if (j - (i + k as isize - 1)).abs() < band as isize {
                    continue;
                }
                let v = at(i, c);
                let ok = [(-1, -1), (-1, 0), (-1, 1), (0, -1)]
                    .iter()
                    .all(|(di, dc)| v < at(i + di, c + dc))
                    && [(0, 1), (1, -1), (1, 0), (1, 1)]
                        .iter()
                        .all(|(di, dc)| v <= at(i + di, c + dc));
                if ok {
                    want.push((i as u32, j as u32));
                }
            }
        }
        let got: Vec<_> = found.minima.iter().map(|m| (m.from, m.to)).collect();
        assert!(!want.is_empty());
        assert_eq!(got, want);
    }

    #[test]
    fn recovers_a_known_alignment() {
        let p = 6;
        let w = vec![1.0; p];
        let a = wave(40, p, 0.3, Vec3::ZERO, 0.0);
        let (theta, x0, z0) = (0.9f64, 1.5f64, -0.7f64);
        // b = T^-1(a): then T(b) = a exactly, D = 0.
        let b: Vec<Vec3> = a
            .iter()
            .map(|q| {
                let (x, z) = (f64::from(q.x) - x0, f64::from(q.z) - z0);
                let (s, c) = theta.sin_cos();
                Vec3::new((x * c - z * s) as f32, q.y, (x * s + z * c) as f32)
            })
            .collect();
        let al = frame_distance(&a, 10, &b, 19, p, &w, 10).unwrap();
        assert!(al.distance < 1e-8, "{al:?}");
        assert!((al.theta - theta).abs() < 1e-5, "{al:?}");
        assert!(
            (al.x0 - x0).abs() < 1e-5 && (al.z0 - z0).abs() < 1e-5,
            "{al:?}"
        );
    }

    #[test]
    fn histogram_quantiles() {
        let mut h = Histogram::default();
        for v in 1..=1000u16 {
            h.add(f32::from(v));
        }
        let q = h.quantile(0.5).unwrap();
        assert!((q - 500.0).abs() < 20.0, "{q}");
        assert!(h.quantile(0.0).unwrap() <= 1.1);
    }
}
