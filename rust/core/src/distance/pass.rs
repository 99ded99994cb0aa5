//! The all-pairs pass: per-frame features, matrix products in column strips, the closed-form
//! combine, and the full matrix for inputs small enough to hold it.

use std::ops::Range;

use glam::Vec3;
use multiversion::multiversion;
use rayon::prelude::*;

use crate::error::CoreError;
use crate::gemm::gemm_abt;

use super::{Progress, check_inputs};

/// Per-frame features and per-window sums of a set of clips, laid end to end.
///
/// Each frame's points are split into the frame's weighted centroid `c` and offsets `r` from
/// it. The cross sums then separate exactly, `Σ_m w p·p' = W_p c·c' + Σ_m w r·r'`, because
/// `Σ_m w r = 0`: the matrix products see only body-sized offsets (where `f32` is ample) and
/// the large centroid terms are added in `f64`.
///
/// Everything here is per clip (each clip is centred on its own floor), so a frame pair's
/// distance depends only on the two clips and the two frames, never on the other clips.
pub(super) struct Prepared {
    pub(super) frames: usize,
    pub(super) points: usize,
    pub(super) window: usize,
    /// `(frames, 2P)`: `[√w r_x | √w r_z]`.
    pub(super) xz: Vec<f32>,
    /// `(frames, P)`: `√w r_y`.
    pub(super) y: Vec<f32>,
    /// Weighted centroid of each frame (clip-centred on the floor).
    pub(super) cx: Vec<f64>,
    pub(super) cy: Vec<f64>,
    pub(super) cz: Vec<f64>,
    /// Weight of one frame's points.
    pub(super) w_frame: f64,
    /// Per window start `s` (window `s .. s + k`): `Σ w x`, `Σ w z`, `Σ w y²` and the centred
    /// floor moment `Σ w ((x − x̄/W)² + (z − z̄/W)²)`.
    pub(super) sx: Vec<f64>,
    pub(super) sz: Vec<f64>,
    pub(super) syy: Vec<f64>,
    pub(super) qxz: Vec<f64>,
    /// Whether the window starting at `s` lies inside one clip (where not, `qxz` is `+inf`).
    pub(super) start_valid: Vec<bool>,
    /// Each clip's frame range.
    pub(super) clips: Vec<Range<usize>>,
    pub(super) clip_of: Vec<u32>,
}

impl Prepared {
    pub(super) fn new(
        clips: &[&[Vec3]],
        points: usize,
        weights: &[f64],
        window: usize,
    ) -> Result<Self, CoreError> {
        let frames: usize = clips.iter().map(|c| c.len() / points).sum();
        let p = points;
        let w_frame: f64 = weights.iter().sum();
        let sqrt_w: Vec<f64> = weights.iter().map(|w| w.sqrt()).collect();
        let mut me = Prepared {
            frames,
            points,
            window,
            xz: vec![0.0; frames * 2 * p],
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
                me.cy[g] = c.y;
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
        me.check_fixed_range(&r2xz, &r2y)?;
        Ok(me)
    }

    /// Whether every window sum of cross terms stays inside the exact range of [`Fixed`]:
    /// by Cauchy-Schwarz one cross term is at most `max Σw|r|² + W max|c|²`.
    fn check_fixed_range(&self, r2xz: &[f64], r2y: &[f64]) -> Result<(), CoreError> {
        let max = |v: &[f64]| v.iter().copied().fold(0.0f64, f64::max);
        let floor = self
            .cx
            .iter()
            .zip(&self.cz)
            .map(|(x, z)| x * x + z * z)
            .fold(0.0f64, f64::max);
        let height = self.cy.iter().map(|y| y * y).fold(0.0f64, f64::max);
        let term = (max(r2xz) + self.w_frame * floor).max(max(r2y) + self.w_frame * height);
        let bound = term * (self.window + 1) as f64;
        if bound.is_finite() && bound < Fixed::LIMIT {
            Ok(())
        } else {
            Err(CoreError::InvalidArgument(format!(
                "positions too large for the distance pass: a window's cross sums reach \
                 {bound:.3e} (weight x m²), over {:.3e}; are the clips in meters?",
                Fixed::LIMIT
            )))
        }
    }
}

/// The fixed-point numbers the window sums run in: each cross term is rounded once to a
/// multiple of 2^-26, so a sum along a diagonal is exact whichever frame it starts from. A
/// pair's distance is then the same bit for bit however the matrix is cut into strips and
/// rows (threads, an incremental build's new pairs, a cluster's workers). The step is far below
/// the `f32` products' own rounding.
pub(super) struct Fixed;

#[allow(
    clippy::inline_always,
    reason = "called in the multiversioned loops: they must inline into each SIMD clone"
)]
impl Fixed {
    const SCALE: f64 = (1u64 << 26) as f64;
    const INV_SCALE: f64 = 1.0 / Self::SCALE;
    /// `1.5 · 2^52`: adding it leaves an integer in the low mantissa bits (|v| < 2^51).
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    /// The largest real value a sum may reach (2^50 steps, a factor 2 inside the exact range).
    const LIMIT: f64 = (1u64 << 50) as f64 / Self::SCALE;

    /// `v` in steps, rounded to nearest; branch-free so loops over it vectorise.
    #[inline(always)]
    fn from_real(v: f64) -> i64 {
        ((v * Self::SCALE + Self::MAGIC).to_bits() as i64) - (Self::MAGIC.to_bits() as i64)
    }

    /// Back to a real value (exact for the sums' range).
    #[inline(always)]
    fn to_real(v: i64) -> f64 {
        (f64::from_bits((v + Self::MAGIC.to_bits() as i64) as u64) - Self::MAGIC) * Self::INV_SCALE
    }
}

/// Rows of G (frames of the row set) per matrix-multiply call.
pub(super) const CHUNK: usize = 64;

/// The element type of a row of distances: `f64` for the matrix the API returns, `f32` for
/// the streaming minimum search (half the memory traffic, twice the SIMD lanes).
pub(super) trait Element: Copy + Send + Sync + PartialOrd + 'static {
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
pub(super) trait RowSink<T: Element>: Send {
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

/// The column frames' per-window sums, sliced to one strip.
struct ColTerms<'a> {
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
    // Grouped so that swapping the two windows gives the same value bit for bit.
    (r.syy + syy) - 2.0 * y + (r.qxz + qxz) - 2.0 * m
}

/// Turn a tile of `f32` products (`m` rows of `[G_a | XZ | ZX | G_y]`, `cg` columns each)
/// into fixed-point cross terms `[E_a | E_b | E_y]`, adding the centroid parts in `f64` first.
///
/// Every term is formed so that swapping the two frames gives the same `E_a` and `E_y` and
/// the negated `E_b` bit for bit (products commute; `XZ − ZX` and the centroids' `x z' − z x'`
/// negate exactly; rounding to nearest is symmetric), so the matrix is exactly symmetric and
/// a search may compute half of it.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma", "aarch64+neon"))]
fn fix_tile(
    tile: &[f32],
    cg: usize,
    wf: f64,
    centroids: &[[f64; 3]],
    cols: [&[f64]; 3],
    out: &mut [i64],
) {
    let (ts, os) = (4 * cg, 3 * cg);
    let [ccx, ccy, ccz] = cols;
    let (ccx, ccy, ccz) = (&ccx[..cg], &ccy[..cg], &ccz[..cg]);
    for (r, &[x, y, z]) in centroids.iter().enumerate() {
        let t = &tile[r * ts..(r + 1) * ts];
        let (ta, txz, tzx, ty) = (
            &t[..cg],
            &t[cg..2 * cg],
            &t[2 * cg..3 * cg],
            &t[3 * cg..4 * cg],
        );
        let o = &mut out[r * os..(r + 1) * os];
        let (oa, rest) = o.split_at_mut(cg);
        let (ob, oy) = rest.split_at_mut(cg);
        let (ob, oy) = (&mut ob[..cg], &mut oy[..cg]);
        for q in 0..cg {
            let (xq, yq, zq) = (ccx[q], ccy[q], ccz[q]);
            oa[q] = Fixed::from_real(f64::from(ta[q]) + wf * (x * xq + z * zq));
            let b = f64::from(txz[q]) - f64::from(tzx[q]);
            ob[q] = Fixed::from_real(b + wf * (x * zq - z * xq));
            oy[q] = Fixed::from_real(f64::from(ty[q]) + wf * (y * yq));
        }
    }
}

/// One step down every diagonal of the window sums, fused with the combine:
/// `H(i, c) = H(i-1, c-1) + E(i+k-1, c) - E(i-1, c-k)` in exact fixed point, then `D(i, c)`,
/// for the strip's columns `h = 1 .. n`. SIMD-dispatched at run time.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma", "aarch64+neon"))]
#[allow(
    clippy::too_many_arguments,
    reason = "the hot loops take their slices unbundled so each call inlines and vectorises"
)]
fn row_kernel<T: Element>(
    k: usize,
    cg: usize,
    add: &[i64],
    sub: &[i64],
    cols: &ColTerms<'_>,
    r: RowTerms,
    prev: &[Vec<i64>; 3],
    next: &mut [Vec<i64>; 3],
    d: &mut [T],
) {
    // `d` is padded: column h is d[h + 1]; this fills columns 1 .. n.
    let n = d.len() - 3;
    let [na, nb, ny] = next;
    let (na, nb, ny) = (&mut na[1..=n], &mut nb[1..=n], &mut ny[1..=n]);
    let (pa, pb, py) = (&prev[0][..n], &prev[1][..n], &prev[2][..n]);
    let (aa, ab, ay) = (
        &add[k..k + n],
        &add[cg + k..cg + k + n],
        &add[2 * cg + k..2 * cg + k + n],
    );
    let (sa, sb, sy) = (&sub[..n], &sub[cg..cg + n], &sub[2 * cg..2 * cg + n]);
    let (csx, csz, csy, cq) = (
        &cols.sx[1..=n],
        &cols.sz[1..=n],
        &cols.syy[1..=n],
        &cols.qxz[1..=n],
    );
    let out = &mut d[2..=n + 1];
    for h in 0..n {
        let ga = pa[h] + aa[h] - sa[h];
        let gb = pb[h] + ab[h] - sb[h];
        let gy = py[h] + ay[h] - sy[h];
        na[h] = ga;
        nb[h] = gb;
        ny[h] = gy;
        let (a, b, y) = (Fixed::to_real(ga), Fixed::to_real(gb), Fixed::to_real(gy));
        // An invalid column window has qxz = +inf, so its distance is +inf too.
        out[h] =
            T::from_f64(combine(T::EXACT, &r, a, b, y, csx[h], csz[h], csy[h], cq[h]).max(0.0));
    }
}

/// One block of the distance matrix, rows (window starts) `rows` by columns (window ends)
/// `cols_range`: matrix products into a ring of fixed-point cross terms, running diagonal
/// window sums, the combine, and the sink. The sink also sees the row above and the row below
/// the block (where they exist) so that it can test the block's edge rows; it keeps only the
/// block's own rows.
#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
#[allow(
    clippy::too_many_arguments,
    reason = "a block is its two inputs, its ranges and its sink"
)]
pub(super) fn strip<T: Element, S: RowSink<T>>(
    rows: &Prepared,
    cols: &Prepared,
    band: usize,
    same: bool,
    row_range: Range<usize>,
    cols_range: Range<usize>,
    sink: &mut S,
    progress: &Progress,
) -> Result<(), CoreError> {
    let k = rows.window;
    let p = rows.points;
    if rows.frames < k || cols.frames < k {
        return Ok(());
    }
    let (first_row, end_row) = block_rows(rows, &row_range);
    let c_lo = cols_range.start.saturating_sub(1).max(k - 1);
    let c_hi = (cols_range.end + 1).min(cols.frames);
    if c_lo >= c_hi || first_row >= end_row {
        return Ok(());
    }
    let g_lo = c_lo + 1 - k;
    let cg = c_hi - g_lo;
    let ch = c_hi - c_lo;
    // The strip's right-hand features.
    let right_xz = &cols.xz[g_lo * 2 * p..c_hi * 2 * p];
    let right_y = &cols.y[g_lo * p..c_hi * p];
    let col_centroids = [
        &cols.cx[g_lo..c_hi],
        &cols.cy[g_lo..c_hi],
        &cols.cz[g_lo..c_hi],
    ];
    let wf = rows.w_frame;
    // Ring of fixed-point cross-term rows, [E_a (cg) | E_b (cg) | E_y (cg)], filled a chunk
    // at a time from one f32 tile. Row i of the distances needs rows i - 1 ..= i + k - 1.
    let cap = CHUNK * (1 + (k + 1).div_ceil(CHUNK));
    let stride = 3 * cg;
    let mut ring = vec![0i64; cap * stride];
    let mut tile = vec![0.0f32; CHUNK * 4 * cg];
    let mut centroids = Vec::with_capacity(CHUNK);
    let mut computed = first_row;
    let mut hp = [vec![0i64; ch], vec![0i64; ch], vec![0i64; ch]];
    let mut hn = hp.clone();
    // Padded with +inf on both sides, for the sinks' 3 x 3 tests.
    let mut d = vec![T::INF; ch + 2];
    let inv_w = 1.0 / (wf * k as f64);
    let s = g_lo..g_lo + ch;
    let col_terms = ColTerms {
        sx: &cols.sx[s.clone()],
        sz: &cols.sz[s.clone()],
        syy: &cols.syy[s.clone()],
        qxz: &cols.qxz[s],
    };
    let slot = |f: usize| (f - first_row) % cap;
    for i in first_row..end_row {
        while computed < i + k {
            let m = CHUNK.min(rows.frames - computed);
            let a = &rows.xz[computed * 2 * p..(computed + m) * 2 * p];
            let ts = 4 * cg;
            let t = &mut tile[..m * ts];
            // [x|z]·[x|z]ᵀ, x·zᵀ and z·xᵀ (E_b is their difference), y·yᵀ.
            gemm_abt(m, cg, 2 * p, a, 2 * p, right_xz, 2 * p, t, ts);
            gemm_abt(m, cg, p, a, 2 * p, &right_xz[p..], 2 * p, &mut t[cg..], ts);
            gemm_abt(
                m,
                cg,
                p,
                &a[p..],
                2 * p,
                right_xz,
                2 * p,
                &mut t[2 * cg..],
                ts,
            );
            let ay = &rows.y[computed * p..(computed + m) * p];
            gemm_abt(m, cg, p, ay, p, right_y, p, &mut t[3 * cg..], ts);
            centroids.clear();
            centroids
                .extend((computed..computed + m).map(|f| [rows.cx[f], rows.cy[f], rows.cz[f]]));
            let at = slot(computed);
            fix_tile(
                t,
                cg,
                wf,
                &centroids,
                col_centroids,
                &mut ring[at * stride..(at + m) * stride],
            );
            computed += m;
        }
        let row = |f: usize| &ring[slot(f) * stride..(slot(f) + 1) * stride];
        let terms = RowTerms {
            sx: rows.sx[i],
            sz: rows.sz[i],
            syy: rows.syy[i],
            qxz: rows.qxz[i],
            inv_w,
        };
        // The first column of the strip (and every column of the first row): k terms directly,
        // equal to the running sums since fixed-point addition is exact.
        let first = if i == first_row { ch } else { 1 };
        for h in 0..first {
            let mut acc = [0i64; 3];
            for t in 0..k {
                let e = row(i + t);
                let q = h + t;
                acc[0] += e[q];
                acc[1] += e[cg + q];
                acc[2] += e[2 * cg + q];
            }
            for (q, hv) in hn.iter_mut().enumerate() {
                hv[h] = acc[q];
            }
            let v = combine(
                T::EXACT,
                &terms,
                Fixed::to_real(acc[0]),
                Fixed::to_real(acc[1]),
                Fixed::to_real(acc[2]),
                col_terms.sx[h],
                col_terms.sz[h],
                col_terms.syy[h],
                col_terms.qxz[h],
            );
            d[h + 1] = T::from_f64(v.max(0.0));
        }
        if i > first_row {
            row_kernel::<T>(
                k,
                cg,
                row(i + k - 1),
                row(i - 1),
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
        if (i - first_row) % 64 == 63 {
            progress.advance(64)?;
        }
    }
    progress.advance(((end_row - first_row) % 64) as u64)?;
    sink.finish(c_lo);
    Ok(())
}

/// The rows a block computes, `first .. end`: its own and one on either side, within the
/// matrix (also the progress units it reports).
pub(super) fn block_rows(rows: &Prepared, own: &Range<usize>) -> (usize, usize) {
    if rows.frames < rows.window {
        return (0, 0);
    }
    let last = rows.frames - rows.window;
    let first = own.start.saturating_sub(1);
    (first, (own.end + 1).min(last + 1).max(first))
}

/// Split `[0, cols)` into strips so that every core gets several and each is at most 512
/// columns wide (its ring of cross terms then stays within a few megabytes).
pub(super) fn strips(cols: usize) -> Vec<Range<usize>> {
    let threads = rayon::current_num_threads().max(1);
    let width = cols.div_ceil(4 * threads).clamp(64, 512);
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
    let ra = Prepared::new(&[a], points, weights, window)?;
    let rb = Prepared::new(&[b], points, weights, window)?;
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
            strip::<f64, _>(&ra, &rb, 0, false, 0..nr, cols, &mut sink, progress).map(|()| sink)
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
