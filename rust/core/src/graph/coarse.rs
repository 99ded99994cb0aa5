//! An analysis rate: the all-pairs search on every `s`-th frame, its minima refined at the
//! full rate.
//!
//! The coarse search compares windows of `k / s` frames of the clips sampled every `s`
//! frames, which costs about `1 / s²` of the full search. Around each coarse minimum that may
//! pass the threshold (mapped to the full rate, frames `i·s`, `j·s`), the full-rate search
//! runs on a block reaching `2s + 1` frames each way: the minima it finds there are exactly
//! the full search's (the pass gives a pair the same bits in any block), so thresholds,
//! alignments and blends are all computed at the full rate. What the coarse search cannot
//! see is a full-rate minimum farther than that from every coarse one (the benchmark reports
//! how many).

use glam::Vec3;
use rayon::prelude::*;

use super::{GraphParams, Threshold};
use crate::distance::{Candidates, Minimum, PairSearch, Progress, transition_candidates};
use crate::error::CoreError;

/// A coarse minimum is refined when its distance, scaled to the full window, is within this
/// factor of the threshold (the coarse distance only estimates the full one). On salsa at
/// 30 fps, 1.1 already refines every coarse minimum near a transition the refinement keeps
/// (1.0 kept 95.2% of the full search's against 96.9%); 1.2 leaves room for other takes, and
/// refines fewer blocks than 1.5 did (the whole build 0.90 s against 1.21 s).
const MARGIN: f64 = 1.2;

/// The full-rate candidates of `views` (clips laid end to end) found by a search at every
/// `params.analysis`-th frame and refined at the full rate.
///
/// # Errors
/// As [`transition_candidates`].
pub(super) fn candidates(
    views: &[&[Vec3]],
    p: usize,
    params: &GraphParams,
    progress: &Progress,
) -> Result<Candidates, CoreError> {
    let s = params.analysis.max(1);
    let k = params.window;
    let kc = (k as f64 / s as f64).round().max(2.0) as usize;
    let band_c = params.band.div_ceil(s);
    let sampled: Vec<Vec<Vec3>> = views
        .iter()
        .map(|v| {
            v.chunks_exact(p)
                .step_by(s)
                .flat_map(|f| f.iter().copied())
                .collect()
        })
        .collect();
    let coarse_views: Vec<&[Vec3]> = sampled.iter().map(Vec::as_slice).collect();
    let coarse = transition_candidates(&coarse_views, p, &params.weights, kc, band_c, progress)?;
    // A window of k full frames sums k frames' terms where the coarse one sums kc.
    let scale = k as f64 / kc as f64;
    let histogram = coarse.histogram.scaled(scale);
    let limit = match params.threshold {
        Threshold::Absolute(v) => v * MARGIN,
        Threshold::Quantile(q) => histogram.quantile(q).unwrap_or(0.0) * MARGIN,
        Threshold::Coverage(_) => f64::INFINITY,
    };
    let starts = |views: &[&[Vec3]]| {
        let mut out = vec![0usize];
        for v in views {
            out.push(out.last().copied().unwrap_or(0) + v.len() / p);
        }
        out
    };
    let (full_off, coarse_off) = (starts(views), starts(&coarse_views));
    let locate = |off: &[usize], g: u32| {
        let g = g as usize;
        let c = off.partition_point(|&o| o <= g) - 1;
        (c, g - off[c])
    };
    let search = PairSearch::new(views, p, &params.weights, k, params.band)?;
    // Two coarse cells each way: one found 93% of salsa's transitions at 30 fps, two 97%.
    let reach = 2 * s + 1;
    // The upper half's coarse minima (their mirror images are the lower half's): each gives
    // a block of the full-rate upper half.
    let found: Vec<Vec<Minimum>> = coarse
        .minima
        .par_iter()
        .filter(|m| f64::from(m.distance) * scale <= limit && m.from + kc as u32 <= m.to + 1)
        .map(|m| {
            let (ca, ic) = locate(&coarse_off, m.from);
            let (cb, jc) = locate(&coarse_off, m.to);
            let (i, j) = (full_off[ca] + ic * s, full_off[cb] + jc * s);
            let rows = i.saturating_sub(reach)..i + reach + 1;
            let cols = j.saturating_sub(reach)..j + reach + 1;
            search.strip_minima(rows, cols, progress)
        })
        .collect::<Result<_, _>>()?;
    let mut minima: Vec<Minimum> = found.into_iter().flatten().collect();
    minima.sort_by_key(|m| (m.from, m.to));
    minima.dedup_by_key(|m| (m.from, m.to));
    let upper = Candidates {
        minima: minima.into(),
        histogram,
        pairs: coarse.pairs * (s * s) as u64,
    };
    Ok(upper.mirrored(k))
}
