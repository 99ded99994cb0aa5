//! The streaming minimum search over the all-pairs pass: local minima of every strip, the
//! sampled distance histogram for relative thresholds, and the candidates they make.

use std::ops::Range;

use glam::Vec3;
use multiversion::multiversion;
use rayon::prelude::*;

use crate::error::CoreError;

use super::pass::{Prepared, RowSink, block_rows, strip, strips};
use super::{Progress, check_inputs};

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
    pub(super) fn add(&mut self, v: f32) {
        let bin = (v.to_bits() >> HIST_SHIFT) as usize;
        self.counts[bin.min(HIST_BINS - 1)] += 1;
        self.samples += 1;
    }

    pub(super) fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.samples += other.samples;
    }

    /// The histogram of the same samples multiplied by `factor` (> 0): each bin's count moves
    /// to the bin of its middle value times `factor` (within a bin's width, about 3%).
    #[must_use]
    pub fn scaled(&self, factor: f64) -> Histogram {
        let mut out = Histogram::default();
        for (bin, &c) in self.counts.iter().enumerate().filter(|(_, c)| **c > 0) {
            let lo = f64::from(f32::from_bits((bin as u32) << HIST_SHIFT));
            let hi = f64::from(f32::from_bits(((bin as u32) + 1) << HIST_SHIFT));
            let v = (0.5 * (lo + hi) * factor) as f32;
            let to = (v.to_bits() >> HIST_SHIFT) as usize;
            out.counts[to.min(HIST_BINS - 1)] += c;
        }
        out.samples = self.samples;
        out
    }

    /// The count of every bin (for storing; see [`Histogram::from_counts`]).
    #[must_use]
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }

    /// A histogram from stored bin counts; `None` unless there are exactly as many as bins.
    #[must_use]
    pub fn from_counts(counts: Vec<u64>) -> Option<Self> {
        if counts.len() != HIST_BINS {
            return None;
        }
        let samples = counts.iter().try_fold(0u64, |a, &c| a.checked_add(c))?;
        Some(Histogram { counts, samples })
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
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Minimum {
    /// First frame of the A window.
    pub from: u32,
    /// Last frame of the B window.
    pub to: u32,
    /// The distance there.
    pub distance: f32,
}

/// `Err` naming the first minimum of `minima` with a frame at or past `frames`, or a
/// distance that is not finite and at least 0 (what a stored search must satisfy).
///
/// # Errors
/// The message.
pub fn check_minima(minima: &[Minimum], frames: usize) -> Result<(), String> {
    let bad = |m: &Minimum| {
        m.from as usize >= frames
            || m.to as usize >= frames
            || !(m.distance.is_finite() && m.distance >= 0.0)
    };
    let Some(i) = crate::store::first_where(minima, bad) else {
        return Ok(());
    };
    let m = minima[i];
    if m.from as usize >= frames || m.to as usize >= frames {
        Err(format!("candidate {i} points outside the clips"))
    } else {
        Err(format!("candidate {i}'s distance is {}", m.distance))
    }
}

/// What the all-pairs pass found.
#[derive(Debug, Clone, Default)]
pub struct Candidates {
    /// Local minima outside the trivial band, sorted by `(from, to)`.
    pub minima: crate::store::Shared<Minimum>,
    /// Sampled distribution of all valid distances (outside the trivial band).
    pub histogram: Histogram,
    /// Frame pairs evaluated with both windows inside a clip.
    pub pairs: u64,
}

impl Candidates {
    /// Add what another block of the same matrix found (blocks must not overlap); call
    /// [`Candidates::sort`] after the last.
    pub fn merge(&mut self, other: &Candidates) {
        self.minima.make_mut().extend_from_slice(&other.minima);
        self.histogram.merge(&other.histogram);
        self.pairs += other.pairs;
    }

    /// Sort the minima by `(from, to)`, the order a search of the whole matrix gives.
    pub fn sort(&mut self) {
        self.minima.make_mut().sort_by_key(|m| (m.from, m.to));
    }

    /// The bytes [`Candidates::from_bytes`] reads: little-endian `pairs: u64`, the number
    /// of minima `u64`, each minimum as `from: u32, to: u32, distance: f32`, then every
    /// histogram bin's count `u64` (the graph file stores them, a cluster's workers send them).
    #[must_use]
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(16 + 12 * self.minima.len() + 8 * HIST_BINS);
        out.extend_from_slice(&self.pairs.to_le_bytes());
        out.extend_from_slice(&(self.minima.len() as u64).to_le_bytes());
        for m in &self.minima {
            out.extend_from_slice(&m.from.to_le_bytes());
            out.extend_from_slice(&m.to.to_le_bytes());
            out.extend_from_slice(&m.distance.to_le_bytes());
        }
        for c in &self.histogram.counts {
            out.extend_from_slice(&c.to_le_bytes());
        }
        out
    }

    /// Candidates from [`Candidates::to_bytes`], checked: whole records, frames below
    /// `frames`, finite distances >= 0, one count per histogram bin.
    ///
    /// # Errors
    /// A message naming what is wrong.
    pub fn from_bytes(bytes: &[u8], frames: usize) -> Result<Candidates, String> {
        let u64_at = |at: usize| -> Option<u64> {
            let b: [u8; 8] = bytes.get(at..at + 8)?.try_into().ok()?;
            Some(u64::from_le_bytes(b))
        };
        let short = || "the candidates are not whole records".to_string();
        let pairs = u64_at(0).ok_or_else(short)?;
        let n = usize::try_from(u64_at(8).ok_or_else(short)?).map_err(|_| short())?;
        let hist_at = n
            .checked_mul(12)
            .and_then(|v| v.checked_add(16))
            .ok_or_else(short)?;
        if bytes.len() != hist_at.saturating_add(8 * HIST_BINS) {
            return Err(short());
        }
        let word = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let minima: Vec<Minimum> = bytes[16..hist_at]
            .chunks_exact(12)
            .map(|r| Minimum {
                from: word(&r[..4]),
                to: word(&r[4..8]),
                distance: f32::from_bits(word(&r[8..])),
            })
            .collect();
        check_minima(&minima, frames)?;
        let counts = bytes[hist_at..]
            .chunks_exact(8)
            .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect();
        let histogram = Histogram::from_counts(counts).ok_or("the distance histogram overflows")?;
        Ok(Candidates {
            minima: minima.into(),
            histogram,
            pairs,
        })
    }

    /// The minima of the whole matrix from those of its upper half (what [`PairSearch`]
    /// finds): each off the diagonal and its mirror image, `D(A_i, B_j) = D(A_{j-k+1},
    /// B_{i+k-1})` with the same windows swapped; sorted. Pairs and histogram already count
    /// both halves.
    #[must_use]
    pub fn mirrored(mut self, window: usize) -> Candidates {
        let k = u32::try_from(window.saturating_sub(1)).unwrap_or(u32::MAX);
        // A minimum of the upper half has `to - k >= from`; anything else has no mirror here.
        let mirror: Vec<Minimum> = self
            .minima
            .iter()
            .filter_map(|m| {
                let from = m.to.checked_sub(k).filter(|&f| f > m.from)?;
                Some(Minimum {
                    from,
                    to: m.from.checked_add(k)?,
                    distance: m.distance,
                })
            })
            .collect();
        self.minima.make_mut().extend(mirror);
        self.sort();
        self
    }
}

/// Finds the local minima of one block's part of the matrix's upper half: the cells whose
/// column window starts at or after the row's (`to − k + 1 >= from`).
struct MinimaSink {
    own: Range<usize>,
    /// The window, `k`: row `i`'s diagonal cell is column `i + k − 1`.
    window: usize,
    /// The block's own rows (the rows above and below only serve the 3 x 3 test).
    own_rows: Range<usize>,
    /// The last three rows: (row index, distances padded with `+inf` on both sides, band).
    ring: [(usize, Vec<f32>, Range<usize>); 3],
    filled: usize,
    mask: Vec<u8>,
    inf_row: Vec<f32>,
    /// Whether the histogram samples this block's rows.
    sample: bool,
    out: Candidates,
}

/// `mask[h] = 1` where `mid[h + 1]` is a local minimum of its 3 x 3 neighbourhood (rows padded
/// by one column each side). The neighbours above and to the left must be strictly larger,
/// those below, to the right and on the anti-diagonal larger or equal: a plateau along a row,
/// a column or the diagonal yields one minimum, and the rule is its own mirror image across
/// the matrix's diagonal (the search finds half the minima and mirrors them). Branch-free, so
/// it vectorises.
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
            & (v <= up[h + 2])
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
    /// A sink for `own` columns of `own_rows`; with `sample`, it also fills the histogram.
    fn new(own: Range<usize>, own_rows: Range<usize>, window: usize, sample: bool) -> Self {
        // Without sampling the histogram stays binless: a refinement searches thousands of
        // small blocks, and zeroing 64 KiB of bins for each cost as much as the search.
        let histogram = if sample {
            Histogram::default()
        } else {
            Histogram {
                counts: Vec::new(),
                samples: 0,
            }
        };
        MinimaSink {
            own,
            window,
            own_rows,
            ring: Default::default(),
            filled: 0,
            mask: Vec::new(),
            inf_row: Vec::new(),
            sample,
            out: Candidates {
                histogram,
                ..Candidates::default()
            },
        }
    }

    /// Keep the middle row's local minima: the 3 × 3 test against the rows above and below
    /// (`above`/`below` absent at the edges).
    fn keep_row_minima(&mut self, c_lo: usize, above: Option<usize>, below: Option<usize>) {
        let (row, band) = (self.ring[1].0, self.ring[1].2.clone());
        if !self.own_rows.contains(&row) {
            return;
        }
        let centre = &self.ring[1].1;
        if self.inf_row.len() != centre.len() {
            self.inf_row = vec![f32::INFINITY; centre.len()];
        }
        let up = above.map_or(&self.inf_row[..], |s| &self.ring[s].1[..]);
        let down = below.map_or(&self.inf_row[..], |s| &self.ring[s].1[..]);
        let diagonal = row + self.window - 1;
        let first = self.own.start.max(diagonal);
        if first >= self.own.end {
            return;
        }
        let own = first - c_lo..self.own.end - c_lo;
        // Padded: column h of the strip is at index h + 1.
        let band_h = band.start.max(first).saturating_sub(c_lo)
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
        // Every cell off the diagonal stands for itself and its mirror image.
        let on_diagonal = u64::from(
            first == diagonal
                && centre[diagonal - c_lo + 1].is_finite()
                && !band_h.contains(&(diagonal - c_lo)),
        );
        self.out.pairs += 2 * (finite - in_band) - on_diagonal;
        // The histogram samples every SAMPLE_ROWS-th row of the whole matrix. In the lower
        // half those rows are, mirrored, the upper half's columns whose window starts on a
        // multiple of SAMPLE_ROWS (the diagonal is its own mirror, counted once).
        let sampled = |v: f32, h: usize| v.is_finite() && !band_h.contains(&h);
        if self.sample && row % SAMPLE_ROWS == 0 {
            for h in own.clone() {
                if sampled(centre[h + 1], h) {
                    self.out.histogram.add(centre[h + 1]);
                }
            }
        }
        let first_start = c_lo + own.start + 1 - self.window;
        let skip = (SAMPLE_ROWS - first_start % SAMPLE_ROWS) % SAMPLE_ROWS;
        let sampled_cols = if self.sample {
            own.start + skip
        } else {
            own.end
        };
        for h in (sampled_cols..own.end).step_by(SAMPLE_ROWS) {
            if c_lo + h != diagonal && sampled(centre[h + 1], h) {
                self.out.histogram.add(centre[h + 1]);
            }
        }
        if minima == 0 {
            return;
        }
        for (b, _) in self.mask.iter().enumerate().filter(|(_, m)| **m != 0) {
            let h = own.start + b;
            if !band_h.contains(&h) {
                self.out.minima.make_mut().push(Minimum {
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
            self.keep_row_minima(c_lo, above, Some(2));
        }
    }

    fn finish(&mut self, c_lo: usize) {
        if self.filled >= 1 {
            self.ring.rotate_left(1);
            let above = (self.filled >= 2).then_some(0);
            self.keep_row_minima(c_lo, above, None);
        }
    }
}

/// The all-pairs search over a set of clips laid end to end, ready to search any block of
/// its distance matrix. A pair's distance, and so whether it is a local minimum, does not
/// depend on how the matrix is cut into blocks: merging the candidates of blocks that tile
/// the matrix gives exactly [`transition_candidates`] of the whole.
pub struct PairSearch {
    prep: Prepared,
    band: usize,
}

impl PairSearch {
    /// Prepare the search (see [`transition_candidates`] for the arguments).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on bad weights, window or positions.
    pub fn new(
        clips: &[&[Vec3]],
        points: usize,
        weights: &[f64],
        window: usize,
        band: usize,
    ) -> Result<Self, CoreError> {
        for c in clips {
            check_inputs(c, points, weights)?;
        }
        if window == 0 {
            return Err(CoreError::InvalidArgument(
                "window must be at least 1 frame".into(),
            ));
        }
        Ok(PairSearch {
            prep: Prepared::new(clips, points, weights, window)?,
            band,
        })
    }

    /// [`PairSearch::candidates`] of one block searched as one strip, on the calling thread
    /// (for a caller that spreads strips itself, as a cluster's workers do).
    ///
    /// # Errors
    /// [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn strip_candidates(
        &self,
        rows: Range<usize>,
        cols: Range<usize>,
        progress: &Progress,
    ) -> Result<Candidates, CoreError> {
        Ok(self
            .search_block(rows, cols, true, progress)?
            .unwrap_or_default())
    }

    /// The local minima of one block (as [`PairSearch::strip_candidates`] finds them, sorted)
    /// without the histogram or pair count: what refining a few small blocks needs.
    ///
    /// # Errors
    /// [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn strip_minima(
        &self,
        rows: Range<usize>,
        cols: Range<usize>,
        progress: &Progress,
    ) -> Result<Vec<Minimum>, CoreError> {
        Ok(self
            .search_block(rows, cols, false, progress)?
            .map(|c| c.minima.to_vec())
            .unwrap_or_default())
    }

    /// One block searched as one strip, its minima sorted; `None` if it holds no cell.
    fn search_block(
        &self,
        rows: Range<usize>,
        cols: Range<usize>,
        sample: bool,
        progress: &Progress,
    ) -> Result<Option<Candidates>, CoreError> {
        let k = self.prep.window;
        let cols = self.clamp(&cols);
        let own = cols.start.max(k.saturating_sub(1))..cols.end;
        let rows = self.upper_rows(&rows, &cols);
        if rows.is_empty() || cols.is_empty() {
            return Ok(None);
        }
        let mut sink = MinimaSink::new(own, rows.clone(), k, sample);
        strip::<f32, _>(
            &self.prep, &self.prep, self.band, true, rows, cols, &mut sink, progress,
        )?;
        let mut out = sink.out;
        out.sort();
        Ok(Some(out))
    }

    /// Frames of all the clips together (the matrix's rows are window starts, its columns
    /// window ends, both frame indices below this).
    #[must_use]
    pub fn frames(&self) -> usize {
        self.prep.frames
    }

    /// The first frame of each clip, and the end of the last.
    #[must_use]
    pub fn clip_starts(&self) -> Vec<usize> {
        let mut out: Vec<usize> = self.prep.clips.iter().map(|c| c.start).collect();
        out.push(self.prep.frames);
        out
    }

    /// The column strips a search of `cols` runs in parallel.
    #[must_use]
    pub fn strips(&self, cols: Range<usize>) -> Vec<Range<usize>> {
        strips(cols.len())
            .into_iter()
            .map(|s| s.start + cols.start..s.end + cols.start)
            .collect()
    }

    /// Progress units a search of this block reports.
    #[must_use]
    pub fn work(&self, rows: &Range<usize>, cols: &Range<usize>) -> u64 {
        self.strips(self.clamp(cols))
            .iter()
            .map(|c| {
                let (a, b) = block_rows(&self.prep, &self.upper_rows(rows, c));
                (b - a) as u64
            })
            .sum()
    }

    fn clamp(&self, r: &Range<usize>) -> Range<usize> {
        let n = self.prep.frames;
        r.start.min(n)..r.end.min(n)
    }

    /// The rows of `rows` with a cell of the upper half in columns `cols`.
    fn upper_rows(&self, rows: &Range<usize>, cols: &Range<usize>) -> Range<usize> {
        let rows = self.clamp(rows);
        let end = rows
            .end
            .min((cols.end + 1).saturating_sub(self.prep.window));
        rows.start..end.max(rows.start)
    }

    /// The candidates of one block's part of the matrix's upper half: window starts `rows`
    /// against window ends `cols` (ranges of frames; out-of-range parts are empty), where the
    /// column's window starts at or after the row's. Its strips run in parallel; the result
    /// is sorted. The matrix is exactly symmetric, so [`Candidates::mirrored`] of the upper
    /// half's candidates (blocks tiling it, merged) are the whole matrix's.
    ///
    /// # Errors
    /// [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn candidates(
        &self,
        rows: Range<usize>,
        cols: Range<usize>,
        progress: &Progress,
    ) -> Result<Candidates, CoreError> {
        let found: Vec<Candidates> = self
            .strips(self.clamp(&cols))
            .into_par_iter()
            .map(|c| self.strip_candidates(rows.clone(), c, progress))
            .collect::<Result<_, _>>()?;
        let mut all = Candidates::default();
        for f in &found {
            all.merge(f);
        }
        all.sort();
        Ok(all)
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
    let search = PairSearch::new(clips, points, weights, window, band)?;
    let all = 0..search.frames();
    progress.start(search.work(&all, &all));
    Ok(search
        .candidates(all.clone(), all, progress)?
        .mirrored(window))
}
