//! Phrases of movement and their retrieval, for call and response (the `echo` mode): what
//! the performer danced in their last seconds, found in the database.
//!
//! A phrase is read from six landmarks of the body (pelvis, head, both hands, both feet,
//! [`Body::landmarks`]) at [`SAMPLES`] instants evenly over its window, all placed relative to
//! the pelvis on the floor and the body's front at the phrase's end, over the body's size. So
//! a phrase is the same wherever on the stage and facing wherever it was danced, by a tall
//! dancer or a short one, in any skeleton that names those six joints: the performer's
//! Motive skeleton and the database's BVH compare directly. Two phrases' distance is the
//! Euclidean distance of their features; the index keeps one feature for every frame of the
//! database (the phrase ending there) and answers a query with one matrix-vector pass.

use glam::Vec3;
use rayon::prelude::*;

use crate::analysis::qualities::Body;
use crate::body::motion::Motion;

/// Instants a phrase is sampled at, evenly over its window (both ends included).
pub const SAMPLES: usize = 10;
/// Landmarks per instant.
pub const LANDMARKS: usize = 6;
/// Numbers in a phrase's feature.
pub const FEATURE: usize = SAMPLES * LANDMARKS * 3;
/// Seconds of phrase the `echo` mode compares when nothing else is asked.
pub const DEFAULT_WINDOW: f64 = 2.0;

/// The feature of a phrase: `at(k)` the six landmarks at instant `k` (oldest first), the
/// body's front at the last instant `heading` (radians, [`Body::heading`]), its `size`.
#[must_use]
pub fn feature(at: impl Fn(usize) -> [Vec3; LANDMARKS], heading: f64, size: f32) -> Vec<f32> {
    let end = at(SAMPLES - 1);
    let origin = Vec3::new(end[0].x, 0.0, end[0].z);
    // Turn the front at the end onto +Z.
    let turn = glam::Quat::from_rotation_y(-heading as f32);
    let mut out = Vec::with_capacity(FEATURE);
    for k in 0..SAMPLES {
        for p in at(k) {
            let q = turn * (p - origin) / size;
            out.extend([q.x, q.y, q.z]);
        }
    }
    out
}

/// Features, frame-major, and `(last frame, frames spanned)` of each.
type Phrases = (Vec<f32>, Vec<(u32, u32)>);

/// The phrases of `window` seconds of a take ending at each of its frames (at `only`, just
/// that one): none if its skeleton does not name the six landmarks.
fn phrases(m: &Motion, window: f64, only: Option<usize>) -> Phrases {
    let root = crate::body::motion::carrier_joint(&[m]);
    let body = Body::of_skeleton(&m.skeleton, root);
    let (Some(marks), true) = (body.landmarks, m.frame_time > 0.0) else {
        return (Vec::new(), Vec::new());
    };
    let jn = m.skeleton.num_joints();
    let pos = crate::body::fk::forward_kinematics(m, false).positions;
    let frame = |f: usize| &pos[f * jn..(f + 1) * jn];
    let off = offsets(window, m.frame_time);
    let mut rows = Vec::new();
    let mut at = Vec::new();
    let ends = match only {
        Some(f) => f..(f + 1).min(m.num_frames()),
        None => off[0]..m.num_frames(),
    };
    for f in ends.filter(|&f| f >= off[0]) {
        let Some(h) = body.heading(frame(f)) else {
            continue;
        };
        rows.extend(feature(
            |k| marks.map(|j| frame(f - off[k])[j]),
            h,
            body.size,
        ));
        at.push((f as u32, off[0] as u32));
    }
    (rows, at)
}

/// The feature of the phrase of `window` seconds of `motion` ending at frame `end`, as the
/// index holds it; `None` before a whole window or without the six landmarks.
#[must_use]
pub fn motion_phrase(motion: &Motion, end: usize, window: f64) -> Option<Vec<f32>> {
    let (rows, _) = phrases(motion, window, Some(end));
    (!rows.is_empty()).then_some(rows)
}

/// Where an indexed phrase ends in the database, and how far it is from a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// The clip (its index in the graph or the list indexed).
    pub clip: u32,
    /// Its first frame.
    pub start: u32,
    /// Its last frame.
    pub end: u32,
    /// The features' distance (over the body's size).
    pub distance: f32,
}

/// One feature per frame of every clip: the phrase of the window's length ending there.
#[derive(Debug, Clone)]
pub struct PhraseIndex {
    window: f64,
    rows: Vec<f32>,
    norms: Vec<f32>,
    /// `(clip, last frame, frames spanned)` of each row.
    at: Vec<(u32, u32, u32)>,
}

/// The frame offsets (back from the end) of a phrase's instants at `frame_time`.
fn offsets(window: f64, frame_time: f64) -> [usize; SAMPLES] {
    std::array::from_fn(|k| {
        let back = window * (SAMPLES - 1 - k) as f64 / (SAMPLES - 1) as f64;
        (back / frame_time).round() as usize
    })
}

impl PhraseIndex {
    /// The index of `clips` (one skeleton each, any frame rate) for phrases of `window`
    /// seconds. A clip whose skeleton does not name the six landmarks, or shorter than the
    /// window, gives no rows.
    #[must_use]
    pub fn new(clips: &[&Motion], window: f64) -> PhraseIndex {
        PhraseIndex::keeping(clips, window, |_, _, _| true)
    }

    /// [`PhraseIndex::new`] with only the phrases `keep(clip, first frame, last frame)`
    /// accepts (those a graph can play, say).
    #[must_use]
    pub fn keeping(
        clips: &[&Motion],
        window: f64,
        keep: impl Fn(u32, u32, u32) -> bool + Sync,
    ) -> PhraseIndex {
        let per_clip: Vec<Phrases> = clips.par_iter().map(|m| phrases(m, window, None)).collect();
        let mut rows = Vec::new();
        let mut at = Vec::new();
        for (c, (r, a)) in per_clip.into_iter().enumerate() {
            for (row, (f, span)) in r.chunks_exact(FEATURE).zip(a) {
                if keep(c as u32, f - span, f) {
                    rows.extend_from_slice(row);
                    at.push((c as u32, f, span));
                }
            }
        }
        let norms = rows
            .chunks_exact(FEATURE)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        PhraseIndex {
            window,
            rows,
            norms,
            at,
        }
    }

    /// Seconds of the phrases it holds.
    #[must_use]
    pub fn window(&self) -> f64 {
        self.window
    }

    /// Phrases indexed (one per frame after the first window of each clip).
    #[must_use]
    pub fn len(&self) -> usize {
        self.at.len()
    }

    /// Whether it holds none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.at.is_empty()
    }

    /// The `k` phrases nearest `query` (a [`feature`]), nearest first, at most one per
    /// `apart` frames of a clip (the frames next to a match are all but the same phrase).
    /// Empty for a query of the wrong length.
    #[must_use]
    pub fn nearest(&self, query: &[f32], k: usize, apart: u32) -> Vec<Match> {
        if query.len() != FEATURE || self.is_empty() {
            return Vec::new();
        }
        let qn: f32 = query.iter().map(|v| v * v).sum();
        // |q - x|^2 = |q|^2 + |x|^2 - 2 q.x: one pass of dot products over the rows.
        let d2: Vec<f32> = self
            .rows
            .par_chunks_exact(FEATURE)
            .zip(self.norms.par_iter())
            .with_min_len(1024)
            .map(|(r, n)| (qn + n - 2.0 * dot(r, query)).max(0.0))
            .collect();
        let mut order: Vec<usize> = (0..d2.len()).collect();
        let take = (k * 64).clamp(k, order.len()).max(1);
        order.select_nth_unstable_by(take - 1, |&a, &b| d2[a].total_cmp(&d2[b]));
        order.truncate(take);
        order.sort_by(|&a, &b| d2[a].total_cmp(&d2[b]));
        let mut out: Vec<Match> = Vec::with_capacity(k);
        for i in order {
            let (clip, end, span) = self.at[i];
            if out
                .iter()
                .any(|m| m.clip == clip && m.end.abs_diff(end) < apart)
            {
                continue;
            }
            out.push(Match {
                clip,
                start: end - span,
                end,
                distance: d2[i].sqrt(),
            });
            if out.len() == k {
                break;
            }
        }
        out
    }
}

/// `a . b` in eight lanes (so the compiler can keep them in one vector register: a single
/// running sum of floats cannot be reordered, and would not vectorise).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0_f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for ((l, p), q) in lanes.iter_mut().zip(x).zip(y) {
            *l += p * q;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// The performer's recent landmarks, and whether each pose moved: a phrase is the movement
/// between two stillnesses of at least a pause.
#[derive(Debug, Clone)]
pub struct PhraseRecorder {
    body: Body,
    /// `(time, landmarks, front, moving)` of every pose, oldest first.
    poses: std::collections::VecDeque<(f64, [Vec3; LANDMARKS], f64, bool)>,
    /// Seconds of poses kept.
    keep: f64,
    /// When the latest moving pose was.
    last_move: Option<f64>,
}

/// Mean landmark speed, in body sizes a second, under which the performer counts as still.
pub const STILL: f64 = 0.1;

impl PhraseRecorder {
    /// A recorder for `body` that keeps `keep` seconds; `None` if its skeleton does not name
    /// the six landmarks.
    #[must_use]
    pub fn new(body: Body, keep: f64) -> Option<PhraseRecorder> {
        body.landmarks?;
        Some(PhraseRecorder {
            body,
            poses: std::collections::VecDeque::new(),
            keep,
            last_move: None,
        })
    }

    /// The pose at `t` seconds (a time not after the last starts afresh).
    pub fn observe(&mut self, t: f64, pose: &[Vec3]) {
        let Some(marks) = self.body.landmarks else {
            return;
        };
        if marks.iter().any(|&j| j >= pose.len()) {
            return;
        }
        if self.poses.back().is_some_and(|b| t <= b.0) {
            self.poses.clear();
            self.last_move = None;
        }
        let now = marks.map(|j| pose[j]);
        let Some(front) = self.body.heading(pose).or(self.poses.back().map(|b| b.2)) else {
            return;
        };
        let moving = self.poses.back().is_some_and(|(t0, before, _, _)| {
            let moved: f32 = now.iter().zip(before).map(|(a, b)| a.distance(*b)).sum();
            f64::from(moved / LANDMARKS as f32 / self.body.size) / (t - t0) > STILL
        });
        if moving {
            self.last_move = Some(t);
        }
        self.poses.push_back((t, now, front, moving));
        while self.poses.front().is_some_and(|f| t - f.0 > self.keep) {
            self.poses.pop_front();
        }
    }

    /// The latest phrase, `(start, end)` seconds: from the first move after the last
    /// stillness of at least `pause` seconds before it to its last move (the start is the
    /// oldest pose kept if no such stillness is kept). `None` before any move.
    #[must_use]
    pub fn latest_phrase(&self, pause: f64) -> Option<(f64, f64)> {
        let last = self.poses.iter().rposition(|p| p.3)?;
        let end = self.poses[last].0;
        let mut start = end;
        let mut still_since: Option<f64> = None;
        for p in self.poses.range(..=last).rev() {
            if p.3 {
                start = p.0;
                still_since = None;
            } else {
                let since = *still_since.get_or_insert(p.0);
                if since - p.0 >= pause {
                    break;
                }
            }
        }
        Some((start, end))
    }

    /// When the performer last moved (cheap: a phrase cannot have ended since before it).
    #[must_use]
    pub fn last_move(&self) -> Option<f64> {
        self.last_move
    }

    /// The time of the latest pose.
    #[must_use]
    pub fn now(&self) -> Option<f64> {
        self.poses.back().map(|b| b.0)
    }

    /// The feature of the phrase of `window` seconds ending at `end` (landmarks linearly
    /// interpolated between poses), or `None` if the poses kept do not cover it.
    #[must_use]
    pub fn feature(&self, end: f64, window: f64) -> Option<Vec<f32>> {
        let first = self.poses.front()?.0;
        let last = self.poses.back()?.0;
        if end - window < first - 1e-9 || end > last + 1e-9 {
            return None;
        }
        let at = |t: f64| -> ([Vec3; LANDMARKS], f64) {
            let i = self.poses.partition_point(|p| p.0 < t);
            let b = &self.poses[i.min(self.poses.len() - 1)];
            if i == 0 || b.0 <= t {
                return (b.1, b.2);
            }
            let a = &self.poses[i - 1];
            let w = ((t - a.0) / (b.0 - a.0)) as f32;
            (std::array::from_fn(|j| a.1[j].lerp(b.1[j], w)), b.2)
        };
        let time = |k: usize| end - window * (SAMPLES - 1 - k) as f64 / (SAMPLES - 1) as f64;
        let heading = at(end).1;
        Some(feature(|k| at(time(k)).0, heading, self.body.size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::analysis::qualities::tests::body;

    /// A pose waving the left hand at phase `s`, placed at `(x, z)` turned by `yaw`.
    fn pose(rest: &[Vec3], s: f32, x: f32, z: f32, yaw: f32) -> Vec<Vec3> {
        let q = glam::Quat::from_rotation_y(yaw);
        let mut p = rest.to_vec();
        p[2].y += 0.3 * s.sin();
        p[4].z += 0.2 * (2.0 * s).sin();
        p.iter().map(|v| q * *v + Vec3::new(x, 0.0, z)).collect()
    }

    #[test]
    fn a_phrase_is_the_same_wherever_and_facing_wherever_it_is_danced() {
        let (names, rest) = body();
        let b = Body::new(&names, &rest, 0);
        assert_eq!(b.landmarks, Some([0, 1, 2, 3, 4, 5]));
        let mut here = PhraseRecorder::new(b.clone(), 5.0).unwrap();
        let mut there = PhraseRecorder::new(b, 5.0).unwrap();
        for f in 0..300 {
            let t = f64::from(f) * 0.01;
            here.observe(t, &pose(&rest, t as f32 * 3.0, 0.0, 0.0, 0.0));
            there.observe(t, &pose(&rest, t as f32 * 3.0, 2.5, -1.0, 2.0));
        }
        let a = here.feature(2.9, 2.0).unwrap();
        let b = there.feature(2.9, 2.0).unwrap();
        let d: f32 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
        assert!(d.sqrt() < 1e-4, "{}", d.sqrt());
        // A different moment of the same movement is another phrase.
        let c = here.feature(2.0, 2.0).unwrap();
        let d: f32 = a.iter().zip(&c).map(|(x, y)| (x - y).powi(2)).sum();
        assert!(d.sqrt() > 0.05, "{}", d.sqrt());
        assert!(
            here.feature(2.9, 3.5).is_none(),
            "older than the poses kept"
        );
        let (start, end) = here.latest_phrase(0.5).unwrap();
        assert!(start < 0.02 && end > 2.98, "{start} {end}");
    }

    #[test]
    fn the_nearest_agrees_with_brute_force() {
        let mut rng = 7_u64;
        let mut next = || {
            rng = rng.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            ((rng >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        let n = 500;
        let rows: Vec<f32> = (0..n * FEATURE).map(|_| next()).collect();
        let norms = rows
            .chunks_exact(FEATURE)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        let at = (0..n as u32).map(|i| (i % 3, 100 + i, 50)).collect();
        let index = PhraseIndex {
            window: 1.0,
            rows: rows.clone(),
            norms,
            at,
        };
        let q: Vec<f32> = (0..FEATURE).map(|_| next()).collect();
        let got = index.nearest(&q, 3, 1);
        let mut brute: Vec<(f32, usize)> = rows
            .chunks_exact(FEATURE)
            .enumerate()
            .map(|(i, r)| {
                let d: f32 = r.iter().zip(&q).map(|(a, b)| (a - b).powi(2)).sum();
                (d.sqrt(), i)
            })
            .collect();
        brute.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (m, (d, i)) in got.iter().zip(&brute) {
            assert_eq!(m.end, 100 + *i as u32);
            assert!((m.distance - d).abs() < 1e-3, "{} {d}", m.distance);
        }
    }
}
