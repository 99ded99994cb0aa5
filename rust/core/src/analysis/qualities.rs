//! Qualities of movement, one definition for both dancers (the performer's live pose and every
//! frame of the database), in the tradition of the expressive-gesture literature (Camurri and
//! colleagues): how much the body moves, how far it reaches, how high it is, how symmetric.
//!
//! Every quality is normalised by the body's size (its standing height), so a child and a tall
//! dancer, or a skeleton in centimetres and one in metres, compare directly:
//!
//! - `energy`: the mean joint speed over the body's size (1/s): quantity of motion.
//! - `expansion`: the mean distance of the extremities (hands, feet, head) from the body's
//!   centroid over its size: the inverse of the contraction index (a sad body contracts, an
//!   angry one expands).
//! - `level`: the mean height of the pelvis (the root) and the head over the size: about 0.7
//!   standing, lower crouching or on the floor.
//! - `symmetry`: 1 minus the mean distance between each left joint and its right twin mirrored
//!   across the body's sagittal plane (through the centroid, across the left-right axis), over
//!   the size; 1 for a mirror-symmetric pose.
//! - `tempo`: accents per second over the last [`TEMPO_WINDOW`] seconds, an accent a peak of
//!   the body's speed (its energy, lightly smoothed) that stands out from the speed of the
//!   last second ([`Accents`]): how often the movement hits, not how much it moves. One pose
//!   has none (0); a take's frames and a live stream count them causally, the same way.
//!
//! A [`QualityTracker`] smooths them over a window (a first-order filter, time constant the
//! window) for a live stream.

use glam::Vec3;

use crate::body::joints;
use crate::body::skeleton::Skeleton;

/// Seconds over which live qualities are smoothed when nothing else is asked: long enough to
/// smooth a step's peaks, short enough that `mirror` and `contrast` answer within a beat
/// (at 1 s their energy correlation, seeds 0 to 11, was 0.54 and -0.24; at 0.5 s, 0.59 and
/// -0.30; at 0.25 s about the same, 0.58 and -0.31).
pub const DEFAULT_WINDOW: f64 = 0.5;

/// The roles of a skeleton's joints that the qualities read, and its size.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// The pelvis: joint 0, or the carrier below a dummy root.
    pub root: usize,
    /// The head, if the skeleton names one.
    pub head: Option<usize>,
    /// Hands, feet and head.
    pub extremities: Vec<usize>,
    /// Left and right twins (`LeftArm`/`RightArm`, `LHand`/`RHand`, `lfemur`/`rfemur`).
    pub pairs: Vec<(usize, usize)>,
    /// The twins of the hips and shoulders ([`joints::is_girdle`]), which give the front;
    /// all the twins when the names tell none.
    pub girdle: Vec<(usize, usize)>,
    /// Standing height, in the positions' unit.
    pub size: f32,
    /// The pelvis, head, left and right hand, left and right foot (what a phrase is read
    /// from, [`crate::analysis::phrases`]), when the names tell them all.
    pub landmarks: Option<[usize; 6]>,
    /// Joints in the skeleton.
    pub joints: usize,
}

impl Body {
    /// The body of a skeleton: the roles from its joints' names, the size the height its
    /// joints span standing in their rest pose (as [`Body::new`] reads a live performer's
    /// rest positions, so the two compare; End Sites are left out, a live skeleton has
    /// none), `root` the pelvis (the carrier, below any dummy root).
    #[must_use]
    pub fn of_skeleton(skeleton: &Skeleton, root: usize) -> Body {
        let names = skeleton.joint_names();
        let (rest, _) = crate::body::fk::rest_positions(skeleton);
        let rest: Vec<Vec3> = rest.iter().map(glam::DVec3::as_vec3).collect();
        Body::new(&names, &rest, root)
    }

    /// The roles from the joints' names; the size from the rest positions (the pose the
    /// skeleton stands in with no rotation: its height, at least a tenth of a unit).
    #[must_use]
    pub fn new<S: AsRef<str>>(names: &[S], rest: &[Vec3], root: usize) -> Body {
        let (lo, hi) = rest
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.y), hi.max(p.y))
            });
        Body::with_size(names, root, if hi > lo { hi - lo } else { 1.0 })
    }

    /// The roles from the joints' names, with the size given (at least a tenth of a unit).
    #[must_use]
    pub fn with_size<S: AsRef<str>>(names: &[S], root: usize, size: f32) -> Body {
        let name = |i: usize| names[i].as_ref();
        let head = (0..names.len()).find(|&i| joints::is_head(name(i)));
        let extremities = (0..names.len())
            .filter(|&i| joints::is_effector(name(i)))
            .collect();
        let sides: Vec<Option<(bool, String)>> =
            (0..names.len()).map(|i| joints::side(name(i))).collect();
        let mut pairs = Vec::new();
        for (l, s) in sides.iter().enumerate() {
            let Some((true, key)) = s else { continue };
            if let Some(r) = sides
                .iter()
                .position(|o| matches!(o, Some((false, k)) if k == key))
            {
                pairs.push((l, r));
            }
        }
        let size = if size.is_finite() { size.max(0.1) } else { 1.0 };
        let mut girdle: Vec<(usize, usize)> = pairs
            .iter()
            .copied()
            .filter(|&(l, _)| joints::is_girdle(name(l)))
            .collect();
        if girdle.is_empty() {
            girdle.clone_from(&pairs);
        }
        let twin = |part: fn(&str) -> bool| {
            pairs
                .iter()
                .copied()
                .find(|&(l, _)| joints::is_effector(name(l)) && part(name(l)))
        };
        let landmarks = match (head, twin(joints::is_hand), twin(joints::is_foot)) {
            (Some(h), Some((lh, rh)), Some((lf, rf))) => Some([root, h, lh, rh, lf, rf]),
            _ => None,
        };
        Body {
            root,
            head,
            extremities,
            pairs,
            girdle,
            size,
            landmarks,
            joints: names.len(),
        }
    }
}

impl Body {
    /// Which way the body faces in `pose`, as a heading (radians, the yaw of its front from
    /// +Z towards +X, the convention of the simulation's root headings): the front is up
    /// crossed with the left-to-right axis of its hips and shoulders. `None` without twins
    /// or when they stand on one vertical line.
    #[must_use]
    pub fn heading(&self, pose: &[Vec3]) -> Option<f64> {
        let (l, r) = self
            .girdle
            .iter()
            .filter(|&&(a, b)| a < pose.len() && b < pose.len())
            .fold((Vec3::ZERO, Vec3::ZERO), |(l, r), &(a, b)| {
                (l + pose[a], r + pose[b])
            });
        let front = Vec3::Y.cross(Vec3::new(r.x - l.x, 0.0, r.z - l.z));
        (front.length_squared() > 1e-12).then(|| f64::from(front.x).atan2(f64::from(front.z)))
    }
}

/// The qualities of one pose (see the module's docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Qualities {
    /// Mean joint speed over the body's size, 1/s.
    pub energy: f64,
    /// Mean distance of the extremities from the centroid over the size.
    pub expansion: f64,
    /// Mean height of the pelvis and the head over the size.
    pub level: f64,
    /// 1 for a mirror-symmetric pose, less the more the two sides differ.
    pub symmetry: f64,
    /// Accents of the movement per second over the last [`TEMPO_WINDOW`] seconds.
    pub tempo: f64,
}

/// Seconds over which the accents of the movement are counted for its tempo.
pub const TEMPO_WINDOW: f64 = 4.0;

impl Qualities {
    /// How many qualities there are.
    pub const COUNT: usize = 5;
    /// The names of the fields, in order (the binding and the docs read them).
    pub const NAMES: [&'static str; Qualities::COUNT] =
        ["energy", "expansion", "level", "symmetry", "tempo"];

    /// The fields in [`Qualities::NAMES`]' order.
    #[must_use]
    pub fn to_array(&self) -> [f64; Qualities::COUNT] {
        [
            self.energy,
            self.expansion,
            self.level,
            self.symmetry,
            self.tempo,
        ]
    }

    /// The qualities from their values in [`Qualities::NAMES`]' order.
    #[must_use]
    pub fn from_array(a: [f64; Qualities::COUNT]) -> Qualities {
        Qualities {
            energy: a[0],
            expansion: a[1],
            level: a[2],
            symmetry: a[3],
            tempo: a[4],
        }
    }

    /// The mean of several.
    #[must_use]
    pub fn mean(all: &[Qualities]) -> Qualities {
        if all.is_empty() {
            return Qualities::default();
        }
        let mut sum = [0.0; Qualities::COUNT];
        for q in all {
            for (s, v) in sum.iter_mut().zip(q.to_array()) {
                *s += v;
            }
        }
        Qualities::from_array(sum.map(|s| s / all.len() as f64))
    }
}

/// The qualities of `pose` (global positions), its energy from the pose `dt` seconds before
/// (none without it).
#[must_use]
pub fn pose_qualities(body: &Body, pose: &[Vec3], before: Option<(&[Vec3], f64)>) -> Qualities {
    let n = pose.len().max(1) as f32;
    let size = body.size;
    let centroid = pose.iter().copied().sum::<Vec3>() / n;
    let energy = match before {
        Some((prev, dt)) if dt > 0.0 && prev.len() == pose.len() => {
            let moved: f32 = pose.iter().zip(prev).map(|(a, b)| a.distance(*b)).sum();
            f64::from(moved / n / size) / dt
        }
        _ => 0.0,
    };
    let expansion = if body.extremities.is_empty() {
        0.0
    } else {
        let reach: f32 = body
            .extremities
            .iter()
            .map(|&e| pose[e].distance(centroid))
            .sum();
        f64::from(reach / body.extremities.len() as f32 / size)
    };
    let root = pose.get(body.root).map_or(0.0, |p| p.y);
    let level = match body.head {
        Some(h) => 0.5 * (root + pose[h].y),
        None => root,
    };
    let symmetry = if body.pairs.is_empty() {
        1.0
    } else {
        // The left-right axis: from the left joints' mean to the right ones', on the floor.
        let (l, r) = body
            .pairs
            .iter()
            .fold((Vec3::ZERO, Vec3::ZERO), |(l, r), &(a, b)| {
                (l + pose[a], r + pose[b])
            });
        let axis = Vec3::new(r.x - l.x, 0.0, r.z - l.z).normalize_or_zero();
        let apart: f32 = body
            .pairs
            .iter()
            .map(|&(a, b)| {
                let mirrored = pose[b] - 2.0 * (pose[b] - centroid).dot(axis) * axis;
                pose[a].distance(mirrored)
            })
            .sum();
        f64::from((1.0 - apart / body.pairs.len() as f32 / size).clamp(0.0, 1.0))
    };
    Qualities {
        energy,
        expansion,
        level: f64::from(level / size),
        symmetry,
        tempo: 0.0,
    }
}

/// Seconds of the light smoothing of the speed whose peaks are accents.
const ACCENT_SMOOTHING: f64 = 0.08;
/// Seconds of the slow mean an accent must stand out from.
const ACCENT_BASELINE: f64 = 1.0;
/// An accent peaks at least this many times the slow mean of the speed...
const ACCENT_RATIO: f64 = 1.2;
/// ...and at least this fast (body sizes a second: a little above stillness).
const ACCENT_FLOOR: f64 = 0.15;
/// Seconds at least between two accents (no movement accents faster than ~5 a second).
const ACCENT_GAP: f64 = 0.2;

/// Counts the accents of a speed signal as it comes, for the `tempo` quality.
#[derive(Debug, Clone, Default)]
pub struct Accents {
    last: Option<f64>,
    fast: f64,
    slow: f64,
    rising: bool,
    peak: f64,
    times: std::collections::VecDeque<f64>,
}

impl Accents {
    /// The speed (energy) at `t` seconds; returns the accents per second over the last
    /// [`TEMPO_WINDOW`] seconds (a time not after the last starts afresh).
    pub fn observe(&mut self, t: f64, speed: f64) -> f64 {
        let Some(t0) = self.last.filter(|&t0| t > t0) else {
            *self = Accents {
                last: Some(t),
                fast: speed,
                slow: speed,
                ..Accents::default()
            };
            return 0.0;
        };
        let dt = t - t0;
        self.last = Some(t);
        let before = self.fast;
        // Backward Euler filters: stable at any rate.
        self.fast += (speed - self.fast) * dt / (ACCENT_SMOOTHING + dt);
        self.slow += (speed - self.slow) * dt / (ACCENT_BASELINE + dt);
        if self.fast > before {
            self.rising = true;
            self.peak = self.fast;
        } else if self.rising {
            // The smoothed speed has turned down: the sample before was a peak.
            self.rising = false;
            let apart = self.times.back().is_none_or(|&a| t0 - a >= ACCENT_GAP);
            if apart && self.peak >= ACCENT_FLOOR && self.peak >= ACCENT_RATIO * self.slow {
                self.times.push_back(t0);
            }
        }
        while self.times.front().is_some_and(|&a| t - a > TEMPO_WINDOW) {
            self.times.pop_front();
        }
        self.times.len() as f64 / TEMPO_WINDOW
    }
}

/// Per frame, the qualities of a take's global positions (`frames × joints`, frame-major),
/// its energy from the frame before (the first frame's from the one after).
#[must_use]
pub fn take_qualities(body: &Body, positions: &[Vec3], joints: usize, dt: f64) -> Vec<Qualities> {
    let frames = positions.len() / joints.max(1);
    let frame = |f: usize| &positions[f * joints..(f + 1) * joints];
    let mut accents = Accents::default();
    (0..frames)
        .map(|f| {
            let other = if f > 0 {
                f - 1
            } else {
                (f + 1).min(frames - 1)
            };
            let before = (other != f).then(|| (frame(other), dt));
            let mut q = pose_qualities(body, frame(f), before);
            q.tempo = accents.observe(f as f64 * dt, q.energy);
            q
        })
        .collect()
}

/// Live qualities of a pose stream, smoothed over a window.
#[derive(Debug, Clone)]
pub struct QualityTracker {
    body: Body,
    window: f64,
    last: Option<(f64, Vec<Vec3>)>,
    smoothed: Option<Qualities>,
    heading: Option<f64>,
    accents: Accents,
}

impl QualityTracker {
    /// A tracker for `body`, smoothing over `window` seconds (0: none).
    #[must_use]
    pub fn new(body: Body, window: f64) -> QualityTracker {
        QualityTracker {
            body,
            window: window.max(0.0),
            last: None,
            smoothed: None,
            heading: None,
            accents: Accents::default(),
        }
    }

    /// The body it reads.
    #[must_use]
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The pose at `t` seconds; returns the smoothed qualities. A pose of another size, or
    /// at a time not after the last, starts afresh from it.
    pub fn observe(&mut self, t: f64, pose: &[Vec3]) -> Qualities {
        let before = match &self.last {
            Some((t0, p)) if t > *t0 && p.len() == pose.len() => Some((p.as_slice(), t - t0)),
            _ => None,
        };
        let dt = before.map_or(0.0, |b| b.1);
        let mut now = pose_qualities(&self.body, pose, before);
        if before.is_none() {
            self.accents = Accents::default();
        }
        now.tempo = self.accents.observe(t, now.energy);
        let q = match (self.smoothed, before) {
            (Some(s), Some(_)) => {
                // Backward Euler of dq/dt = (now - q) / window: stable at any rate.
                let a = dt / (self.window + dt);
                let (s, n) = (s.to_array(), now.to_array());
                Qualities::from_array(std::array::from_fn(|i| s[i] + a * (n[i] - s[i])))
            }
            _ => now,
        };
        self.smoothed = Some(q);
        self.heading = self.body.heading(pose);
        self.last = Some((t, pose.to_vec()));
        q
    }

    /// Which way the last pose faced ([`Body::heading`]), not smoothed.
    #[must_use]
    pub fn heading(&self) -> Option<f64> {
        self.heading
    }

    /// The qualities as last smoothed.
    #[must_use]
    pub fn current(&self) -> Option<Qualities> {
        self.smoothed
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A standing body: hips, head, hands out to the sides, feet.
    pub(crate) fn body() -> (Vec<&'static str>, Vec<Vec3>) {
        // Hips at 1 m, head at 1.7, hands out at the sides at 1.4, feet at 0.
        let names = vec![
            "Hips",
            "Head",
            "LeftHand",
            "RightHand",
            "LeftFoot",
            "RightFoot",
        ];
        let rest = vec![
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 1.7, 0.0),
            Vec3::new(0.6, 1.4, 0.0),
            Vec3::new(-0.6, 1.4, 0.0),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(-0.1, 0.0, 0.0),
        ];
        (names, rest)
    }

    #[test]
    fn tempo_counts_the_accents_of_the_speed() {
        // A speed beating 2.5 times a second at 100 fps: 2.5 accents a second once the
        // window is full; a steady speed, stillness and a tremor under the floor: none.
        let rate = |f: &dyn Fn(f64) -> f64| {
            let mut a = Accents::default();
            (0..800)
                .map(|k| {
                    let t = f64::from(k) / 100.0;
                    a.observe(t, f(t))
                })
                .last()
                .unwrap()
        };
        let beat = rate(&|t| 0.5 + 0.4 * (std::f64::consts::TAU * 2.5 * t).sin());
        assert!((beat - 2.5).abs() <= 0.25 + 1e-9, "{beat}");
        assert!(rate(&|_| 0.6).abs() < 1e-12);
        assert!(rate(&|_| 0.0).abs() < 1e-12);
        let tremor = rate(&|t| 0.05 + 0.04 * (std::f64::consts::TAU * 3.0 * t).sin());
        assert!(tremor.abs() < 1e-12, "{tremor}");
        // Faster than an accent can come (every 0.2 s at most): counted at most 5 a second.
        let buzz = rate(&|t| 0.5 + 0.4 * (std::f64::consts::TAU * 9.0 * t).sin());
        assert!(buzz <= 5.0 + 1e-9, "{buzz}");
    }

    #[test]
    fn the_qualities_of_an_analytic_pose() {
        let (names, rest) = body();
        let b = Body::new(&names, &rest, 0);
        assert_eq!(b.head, Some(1));
        assert_eq!(b.extremities, vec![1, 2, 3, 4, 5]);
        assert_eq!(b.pairs, vec![(2, 3), (4, 5)]);
        assert!((b.size - 1.7).abs() < 1e-6);
        let q = pose_qualities(&b, &rest, None);
        let c = rest.iter().copied().sum::<Vec3>() / 6.0;
        let reach: f32 = rest[1..].iter().map(|p| p.distance(c)).sum::<f32>() / 5.0;
        assert!((q.expansion - f64::from(reach / 1.7)).abs() < 1e-6);
        assert!((q.level - 1.35 / 1.7).abs() < 1e-6);
        assert!((q.symmetry - 1.0).abs() < 1e-6, "a mirror-symmetric pose");
        assert!(q.energy.abs() < 1e-12);
        // Every joint 1.7 cm further in 0.01 s: 1 size per second.
        let moved: Vec<Vec3> = rest
            .iter()
            .map(|p| *p + Vec3::new(0.0, 0.0, 0.017))
            .collect();
        let q = pose_qualities(&b, &moved, Some((&rest, 0.01)));
        assert!((q.energy - 1.0).abs() < 1e-4, "{}", q.energy);
        // The left hand raised 0.34 m: its mirror twin is 0.34 m off, half the pairs' mean.
        let mut raised = rest.clone();
        raised[2].y += 0.34;
        let q = pose_qualities(&b, &raised, None);
        assert!(
            (q.symmetry - (1.0 - 0.17 / 1.7)).abs() < 1e-4,
            "{}",
            q.symmetry
        );
        // Crouching lowers the level; arms in contract.
        let mut low = rest.clone();
        low[0].y = 0.5;
        low[1].y = 1.1;
        low[2] = Vec3::new(0.1, 1.0, 0.0);
        low[3] = Vec3::new(-0.1, 1.0, 0.0);
        let lq = pose_qualities(&b, &low, None);
        let rq = pose_qualities(&b, &rest, None);
        assert!(lq.level < rq.level && lq.expansion < rq.expansion);
        // The same pose in centimetres has the same qualities.
        let cm: Vec<Vec3> = rest.iter().map(|p| *p * 100.0).collect();
        let qc = pose_qualities(&Body::new(&names, &cm, 0), &cm, None);
        assert!((qc.expansion - rq.expansion).abs() < 1e-5);
        assert!((qc.level - rq.level).abs() < 1e-5);
    }

    #[test]
    fn the_heading_is_the_front_of_the_twins() {
        let (names, rest) = body();
        let b = Body::new(&names, &rest, 0);
        // Left on +X: the body faces +Z, heading 0.
        assert!(b.heading(&rest).unwrap().abs() < 1e-6);
        for yaw in [0.5_f32, 1.7, -2.9] {
            let q = glam::Quat::from_rotation_y(yaw);
            let turned: Vec<Vec3> = rest.iter().map(|p| q * *p).collect();
            let h = b.heading(&turned).unwrap();
            assert!((h - f64::from(yaw)).abs() < 1e-5, "{h} for {yaw}");
        }
        let lone = Body::new(&names[..2], &rest[..2], 0);
        assert_eq!(lone.heading(&rest[..2]), None, "no twins, no front");
    }

    #[test]
    fn the_tracker_smooths_over_its_window() {
        let (names, rest) = body();
        let mut t = QualityTracker::new(Body::new(&names, &rest, 0), 0.5);
        let mut pose = rest.clone();
        t.observe(0.0, &pose);
        // Moving at 1 size per second from t = 0: after the window, 63% of it.
        let dt = 0.001;
        let mut e = 0.0;
        for k in 1..=500 {
            for p in &mut pose {
                p.z += 1.7 * dt as f32;
            }
            e = t.observe(f64::from(k) * dt, &pose).energy;
        }
        assert!((e - 0.632).abs() < 0.01, "{e}");
        assert!(t.current().is_some());
    }
}
