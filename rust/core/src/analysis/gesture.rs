//! Gestures: short key movements (both arms raised, a clap, a stamp, a turn) recorded once as
//! templates and spotted in the performer's live stream.
//!
//! A pose is read as one sample every [`STEP`] seconds, in the body's own frame (relative to
//! the pelvis, turned so the front is +Z, over the body's size): how fast the head, hands,
//! feet and pelvis height move, the turn rate and the pelvis's floor velocity, and where the
//! head and hands are. Rates more than places, because a gesture is made from whatever
//! stance the dance left the performer in; the feet's places are left out for that reason.
//! So a gesture reads the same wherever on the stage and facing wherever it is made, by any
//! skeleton that names the six landmarks ([`crate::analysis::qualities::Body::landmarks`]), while a
//! turn or a stamp still shows in the rates.
//!
//! Spotting is open-begin dynamic time warping on the stream (SPRING: Sakurai, Faloutsos and
//! Yamamuro, ICDE 2007): each template keeps one column of the warping matrix, so a new
//! sample costs one pass over the template, whatever has come before, and the best match
//! ending now is known at every sample. Its cost over the template's length is the score; a
//! gesture fires at the score's minimum below the template's threshold (a sample after it,
//! [`SETTLE`]), the best template among those matching then, and nothing fires again for
//! the refractory time.

use glam::{Quat, Vec3};

use crate::analysis::qualities::Body;
use crate::error::CoreError;

/// Seconds between the samples a gesture is read at.
pub const STEP: f64 = 0.05;
/// Numbers in a sample.
pub const SAMPLE: usize = 28;
/// The score under which a template matches when its own threshold is not given: the mean
/// distance per template sample, in sample units (body sizes, and body sizes per quarter
/// second for the rates); lower for a
/// template that moves little ([`STILL_SHARE`]). Set on salsa (`tests/test_gestures.py`):
/// 0.3 missed 8% of the gestures made in it, 0.36 fired four times in 15 minutes without.
pub const DEFAULT_THRESHOLD: f64 = 0.33;
/// A template's threshold when not given is at most this share of its score against
/// holding still in its first or last pose: a match must be nearer the gesture than
/// standing still is (a gesture that moves little gets a lower threshold).
pub const STILL_SHARE: f64 = 1.0;
/// Seconds after a gesture in which no other fires, when nothing else is asked.
pub const DEFAULT_REFRACTORY: f64 = 1.5;
/// Samples the score must stay above its minimum before the match there fires.
const SETTLE: u32 = 4;
/// A match may last from this fraction of its template's duration to its inverse times it.
const SPEED: f64 = 0.6;
/// Seconds over which the rates (turning, travelling) are read, so a turn of a quarter of a
/// circle per this time weighs as a hand moved by a quarter of the body's size.
const RATE_SECONDS: f64 = 0.25;
/// A gap in the stream longer than this starts the spotting afresh.
const GAP: f64 = 0.5;
/// The fewest samples a template holds.
const MIN_SAMPLES: usize = 4;

type Sample = [f32; SAMPLE];

/// Reads poses as samples, one every [`STEP`] seconds.
#[derive(Debug, Clone)]
struct Sampler {
    marks: [usize; 6],
    body: Body,
    /// The last sample's time, pelvis, heading and body-frame landmarks.
    last: Option<(f64, Vec3, f64, [f32; 16])>,
}

impl Sampler {
    fn new(body: Body) -> Option<Sampler> {
        Some(Sampler {
            marks: body.landmarks?,
            body,
            last: None,
        })
    }

    /// Whether a pose at `t` starts the stream afresh: the first, one back in time, or one
    /// after a gap.
    fn restarts_at(&self, t: f64) -> bool {
        self.last.is_none_or(|(at, ..)| t < at || t - at > GAP)
    }

    /// The sample of `pose` at `t`, when one is due (the first pose of a run gives none: the
    /// rates need two).
    fn observe(&mut self, t: f64, pose: &[Vec3]) -> Option<Sample> {
        if pose.len() != self.body.joints {
            return None;
        }
        if self.restarts_at(t) {
            self.last = None;
        } else if self.last.is_some_and(|(at, ..)| t - at < STEP - 1e-9) {
            return None;
        }
        let heading = self.body.heading(pose)?;
        let pelvis = pose[self.marks[0]];
        let turn = Quat::from_rotation_y(-heading as f32);
        let size = self.body.size;
        let mut shape = [0.0f32; 16];
        for (k, &j) in self.marks[1..].iter().enumerate() {
            let q = turn * (pose[j] - pelvis) / size;
            shape[3 * k..3 * k + 3].copy_from_slice(&[q.x, q.y, q.z]);
        }
        shape[15] = pelvis.y / size;
        let previous = self.last.replace((t, pelvis, heading, shape));
        let (at, was, turned, before) = previous?;
        let dt = (t - at).max(1e-6);
        // Rates, not places: a gesture made from any stance reads the same.
        let scale = (RATE_SECONDS / dt) as f32;
        let mut out = [0.0f32; SAMPLE];
        for (o, (now, then)) in out.iter_mut().zip(shape.iter().zip(&before)) {
            *o = (now - then) * scale;
        }
        let mut yaw = heading - turned;
        yaw -= std::f64::consts::TAU * (yaw / std::f64::consts::TAU).round();
        // A quarter turn in RATE_SECONDS reads as a quarter of the body's size.
        out[16] = (yaw / dt * RATE_SECONDS / std::f64::consts::TAU) as f32;
        let v = turn * Vec3::new(pelvis.x - was.x, 0.0, pelvis.z - was.z);
        out[17] = v.x * scale / size;
        out[18] = v.z * scale / size;
        // And where the head and hands are: the key pose a gesture passes through (the
        // feet are left out, they tell the stance the dance was in, not the gesture).
        out[19..28].copy_from_slice(&shape[..9]);
        Some(out)
    }
}

fn distance(a: &Sample, b: &Sample) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// One recorded gesture.
#[derive(Debug, Clone, PartialEq)]
pub struct GestureTemplate {
    /// The gesture's name (several templates may share one: recordings of it).
    pub name: String,
    /// The score under which it matches.
    pub threshold: f64,
    samples: Vec<Sample>,
}

impl GestureTemplate {
    /// A template from a recording: `poses` (frames of `body.joints` global positions,
    /// frame-major) `frame_time` apart; its `threshold`, or when `None` the lower of
    /// [`DEFAULT_THRESHOLD`] and [`STILL_SHARE`] of its score against stillness.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a body that does not name the landmarks, a
    /// threshold that is not positive, a pose that is not finite, or a recording shorter
    /// than four samples.
    pub fn new(
        name: &str,
        body: &Body,
        poses: &[Vec3],
        frame_time: f64,
        threshold: Option<f64>,
    ) -> Result<GestureTemplate, CoreError> {
        let bad = |why: String| CoreError::InvalidArgument(format!("gesture '{name}': {why}"));
        if let Some(t) = threshold.filter(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(bad(format!("threshold {t} is not positive")));
        }
        if !(frame_time.is_finite() && frame_time > 0.0) || body.joints == 0 {
            return Err(bad(format!("a frame time of {frame_time} s")));
        }
        if poses.len() % body.joints != 0 || poses.iter().any(|p| !p.is_finite()) {
            return Err(bad(
                "the poses are not whole frames of finite positions".into()
            ));
        }
        let mut sampler = Sampler::new(body.clone())
            .ok_or_else(|| bad("the skeleton does not name a head, hands and feet".into()))?;
        let samples: Vec<Sample> = poses
            .chunks_exact(body.joints)
            .enumerate()
            .filter_map(|(f, pose)| sampler.observe(f as f64 * frame_time, pose))
            .collect();
        if samples.len() < MIN_SAMPLES {
            return Err(bad(format!(
                "{:.2} s recorded; a gesture needs at least {:.2} s",
                poses.len() as f64 / body.joints as f64 * frame_time,
                (MIN_SAMPLES + 1) as f64 * STEP
            )));
        }
        let threshold = threshold.unwrap_or_else(|| {
            let still = [samples[0], samples[samples.len() - 1]]
                .iter()
                .map(|end| {
                    // Holding that pose: its head and hands where they are, no rates.
                    let mut held = [0.0f32; SAMPLE];
                    held[19..].copy_from_slice(&end[19..]);
                    samples.iter().map(|x| distance(x, &held)).sum::<f64>() / samples.len() as f64
                })
                .fold(f64::INFINITY, f64::min);
            DEFAULT_THRESHOLD.min(STILL_SHARE * still)
        });
        if threshold <= 0.0 {
            return Err(bad(
                "the recording does not move: nothing tells it from standing".into(),
            ));
        }
        Ok(GestureTemplate {
            name: name.to_string(),
            threshold,
            samples,
        })
    }

    /// Seconds the template lasts.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.samples.len() as f64 * STEP
    }
}

/// A gesture spotted.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The gesture's name.
    pub name: String,
    /// The template that matched (its index in the spotter's list).
    pub template: usize,
    /// When the matching movement began and ended (the stream's seconds).
    pub start: f64,
    /// See `start`.
    pub end: f64,
    /// When it fired.
    pub time: f64,
    /// The match's score (mean distance per template sample).
    pub score: f64,
    /// `1 - score / threshold`: 0 at the threshold, 1 for the template itself.
    pub confidence: f64,
}

/// The best match ending at a sample: its score, start and end.
#[derive(Debug, Clone, Copy)]
struct Best {
    score: f64,
    start: f64,
    end: f64,
    /// Samples since, the score above it.
    since: u32,
}

/// The warping column of one template.
#[derive(Debug, Clone)]
struct Column {
    cost: Vec<f64>,
    start: Vec<f64>,
    best: Option<Best>,
}

/// Spots templates in a stream of poses.
#[derive(Debug, Clone)]
pub struct GestureSpotter {
    sampler: Sampler,
    templates: Vec<GestureTemplate>,
    columns: Vec<Column>,
    refractory: f64,
    quiet_until: f64,
}

impl GestureSpotter {
    /// A spotter of `templates` in the poses of `body`, none firing within `refractory`
    /// seconds of another.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a body that does not name the landmarks or a
    /// refractory time that is negative or not finite.
    pub fn new(
        body: Body,
        templates: Vec<GestureTemplate>,
        refractory: f64,
    ) -> Result<GestureSpotter, CoreError> {
        if !(refractory.is_finite() && refractory >= 0.0) {
            return Err(CoreError::InvalidArgument(format!(
                "a refractory time of {refractory} s"
            )));
        }
        let sampler = Sampler::new(body).ok_or_else(|| {
            CoreError::InvalidArgument(
                "the performer's skeleton does not name a head, hands and feet: gestures \
                 cannot be read"
                    .into(),
            )
        })?;
        let columns = templates.iter().map(|t| fresh(t.samples.len())).collect();
        Ok(GestureSpotter {
            sampler,
            templates,
            columns,
            refractory,
            quiet_until: f64::NEG_INFINITY,
        })
    }

    /// The templates, in the order [`Detection::template`] counts them.
    #[must_use]
    pub fn templates(&self) -> &[GestureTemplate] {
        &self.templates
    }

    /// Each template's score for the best match ending at the latest sample (infinite before
    /// one can end): what a threshold is set against.
    #[must_use]
    pub fn scores(&self) -> Vec<f64> {
        self.columns
            .iter()
            .map(|c| c.cost[c.cost.len() - 1] / (c.cost.len() - 1) as f64)
            .collect()
    }

    /// The performer's pose at `t` (global positions in the body's joint order): the
    /// gesture it completes, if one fires now.
    pub fn observe(&mut self, t: f64, pose: &[Vec3]) -> Option<Detection> {
        let restarted = self.sampler.restarts_at(t);
        let x = self.sampler.observe(t, pose);
        if restarted {
            for (c, tpl) in self.columns.iter_mut().zip(&self.templates) {
                *c = fresh(tpl.samples.len());
            }
        }
        let x = x?;
        for (c, tpl) in self.columns.iter_mut().zip(&self.templates) {
            step(c, tpl, &x, t);
        }
        // Among the templates whose match has settled, the one furthest under its threshold.
        let mut fired: Option<(f64, usize, Best)> = None;
        for (i, (c, tpl)) in self.columns.iter().zip(&self.templates).enumerate() {
            if let Some(b) = c.best.filter(|b| b.since >= SETTLE) {
                let rel = b.score / tpl.threshold;
                if fired.is_none_or(|f| rel < f.0) {
                    fired = Some((rel, i, b));
                }
            }
        }
        let (rel, i, b) = fired?;
        for c in &mut self.columns {
            c.best = None;
        }
        if b.end < self.quiet_until {
            return None;
        }
        self.quiet_until = t + self.refractory;
        Some(Detection {
            name: self.templates[i].name.clone(),
            template: i,
            start: b.start,
            end: b.end,
            time: t,
            score: b.score,
            confidence: (1.0 - rel).clamp(0.0, 1.0),
        })
    }
}

fn fresh(m: usize) -> Column {
    Column {
        cost: vec![f64::INFINITY; m + 1],
        start: vec![0.0; m + 1],
        best: None,
    }
}

/// One stream sample `x` at `t` through a template's column.
fn step(c: &mut Column, tpl: &GestureTemplate, x: &Sample, t: f64) {
    let m = tpl.samples.len();
    // Row 0 is free: a match may begin at any sample (the open beginning).
    let (mut diag, mut diag_start) = (0.0, t);
    let (mut up, mut up_start) = (0.0, t);
    for i in 1..=m {
        let (left, left_start) = (c.cost[i], c.start[i]);
        let (mut best, mut from) = (diag, diag_start);
        if up < best {
            (best, from) = (up, up_start);
        }
        if left < best {
            (best, from) = (left, left_start);
        }
        let cost = best + distance(x, &tpl.samples[i - 1]);
        (diag, diag_start) = (left, left_start);
        c.cost[i] = cost;
        c.start[i] = from;
        (up, up_start) = (cost, from);
    }
    let score = c.cost[m] / m as f64;
    let length = t - c.start[m] + STEP;
    let fits = (SPEED * tpl.duration()..=tpl.duration() / SPEED).contains(&length);
    match c.best.as_mut() {
        Some(b) if fits && score < b.score => {
            *b = Best {
                score,
                start: c.start[m],
                end: t,
                since: 0,
            };
        }
        Some(b) => b.since += 1,
        None if fits && score < tpl.threshold => {
            c.best = Some(Best {
                score,
                start: c.start[m],
                end: t,
                since: 0,
            });
        }
        None => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stick figure: pelvis, head, hands, feet, shoulders and hips (which give the front).
    fn body() -> Body {
        let names = [
            "Hips",
            "Head",
            "LeftHand",
            "RightHand",
            "LeftFoot",
            "RightFoot",
            "LeftShoulder",
            "RightShoulder",
            "LeftUpLeg",
            "RightUpLeg",
        ];
        let rest = pose(0.0, 0.0, Vec3::ZERO, 0.0);
        Body::new(&names, &rest, 0)
    }

    /// The figure at `at` facing `heading`, its arms raised by `raise` (0 down, 1 overhead)
    /// and its pelvis `bob` meters up.
    fn pose(raise: f32, bob: f32, at: Vec3, heading: f32) -> Vec<Vec3> {
        let hand = |side: f32| {
            let a = raise * std::f32::consts::PI;
            Vec3::new(side * (0.2 + 0.6 * a.sin()), 1.4 - 0.6 * a.cos(), 0.0)
        };
        let local = [
            Vec3::new(0.0, 1.0 + bob, 0.0),
            Vec3::new(0.0, 1.7 + bob, 0.0),
            hand(1.0) + Vec3::Y * bob,
            hand(-1.0) + Vec3::Y * bob,
            Vec3::new(0.1, 0.05, 0.0),
            Vec3::new(-0.1, 0.05, 0.0),
            Vec3::new(0.2, 1.4 + bob, 0.0),
            Vec3::new(-0.2, 1.4 + bob, 0.0),
            Vec3::new(0.1, 0.95 + bob, 0.0),
            Vec3::new(-0.1, 0.95 + bob, 0.0),
        ];
        let turn = Quat::from_rotation_y(heading);
        local.iter().map(|&p| turn * p + at).collect()
    }

    /// Arms up and down over `seconds`, at 100 frames a second.
    fn raise(seconds: f64, at: Vec3, heading: f32) -> Vec<Vec3> {
        let n = (seconds * 100.0) as usize;
        (0..n)
            .flat_map(|f| {
                let u = f as f32 / (n - 1) as f32;
                pose((u * std::f32::consts::PI).sin(), 0.0, at, heading)
            })
            .collect()
    }

    /// Bouncing in place with the arms down, for `seconds` from `t0`.
    fn bounce(t0: f64, seconds: f64, at: Vec3, heading: f32) -> Vec<(f64, Vec<Vec3>)> {
        (0..(seconds * 100.0) as usize)
            .map(|f| {
                let t = t0 + f as f64 / 100.0;
                let bob = 0.05 * (t * 8.0).sin() as f32;
                (t, pose(0.1, bob, at, heading))
            })
            .collect()
    }

    #[test]
    fn a_gesture_is_spotted_wherever_and_facing_wherever_it_is_made() {
        let b = body();
        let tpl =
            GestureTemplate::new("arms_up", &b, &raise(1.0, Vec3::ZERO, 0.0), 0.01, None).unwrap();
        assert!((tpl.duration() - 19.0 * STEP).abs() < 1e-12);
        let mut spotter = GestureSpotter::new(b, vec![tpl], 1.5).unwrap();
        // Bouncing, then the gesture a little slower, turned and moved, then bouncing.
        let (at, heading) = (Vec3::new(2.0, 0.0, -1.5), 2.3);
        let mut stream = bounce(0.0, 3.0, at, heading);
        let frames = raise(1.3, at, heading);
        let start = 3.0;
        for (k, p) in frames.chunks_exact(10).enumerate() {
            stream.push((start + k as f64 / 100.0, p.to_vec()));
        }
        let end = stream.last().unwrap().0;
        stream.extend(bounce(end + 0.01, 3.0, at, heading));
        let found: Vec<Detection> = stream
            .iter()
            .filter_map(|(t, p)| spotter.observe(*t, p))
            .collect();
        assert_eq!(found.len(), 1, "{found:?}");
        let d = &found[0];
        assert_eq!(d.name, "arms_up");
        assert!((d.end - end).abs() <= 0.15, "ended {} for {end}", d.end);
        assert!(d.time - end <= 0.2, "fired {} for {end}", d.time);
        assert!(
            (d.start - start).abs() <= 0.2,
            "began {} for {start}",
            d.start
        );
        // 1.3 times slower than recorded: the rates are lower, the match is still clear.
        assert!(d.confidence > 0.15, "{d:?}");
    }

    #[test]
    fn the_refractory_time_holds_a_second_gesture() {
        let b = body();
        let g = raise(1.0, Vec3::ZERO, 0.0);
        let tpl = GestureTemplate::new("arms_up", &b, &g, 0.01, None).unwrap();
        let mut spotter = GestureSpotter::new(b.clone(), vec![tpl.clone()], 5.0).unwrap();
        let mut quick = GestureSpotter::new(b, vec![tpl], 0.5).unwrap();
        let mut fired = (0, 0);
        for rep in 0..2 {
            for (f, p) in g.chunks_exact(10).enumerate() {
                let t = f64::from(rep) * 1.6 + f as f64 / 100.0;
                fired.0 += usize::from(spotter.observe(t, p).is_some());
                fired.1 += usize::from(quick.observe(t, p).is_some());
            }
            for f in 0..50 {
                let t = f64::from(rep) * 1.6 + 1.0 + f64::from(f) / 100.0;
                let p = pose(0.0, 0.0, Vec3::ZERO, 0.0);
                fired.0 += usize::from(spotter.observe(t, &p).is_some());
                fired.1 += usize::from(quick.observe(t, &p).is_some());
            }
        }
        assert_eq!(fired, (1, 2));
    }

    #[test]
    fn bad_templates_are_refused_with_the_reason() {
        let b = body();
        let short = raise(0.1, Vec3::ZERO, 0.0);
        let e = GestureTemplate::new("clap", &b, &short, 0.01, None).unwrap_err();
        assert!(
            e.to_string().contains("gesture 'clap': 0.10 s recorded"),
            "{e}"
        );
        let e = GestureTemplate::new("clap", &b, &raise(1.0, Vec3::ZERO, 0.0), 0.01, Some(0.0))
            .unwrap_err();
        assert!(e.to_string().contains("threshold 0 is not positive"), "{e}");
        let still: Vec<Vec3> = (0..100)
            .flat_map(|_| pose(0.0, 0.0, Vec3::ZERO, 0.0))
            .collect();
        let e = GestureTemplate::new("clap", &b, &still, 0.01, None).unwrap_err();
        assert!(e.to_string().contains("does not move"), "{e}");
        // A small movement gets a threshold under its distance from standing still.
        let small: Vec<Vec3> = (0..100)
            .flat_map(|f| pose(0.1 * (f as f32 / 99.0 * 3.1).sin(), 0.0, Vec3::ZERO, 0.0))
            .collect();
        let t = GestureTemplate::new("nod", &b, &small, 0.01, None).unwrap();
        assert!(t.threshold < DEFAULT_THRESHOLD, "{}", t.threshold);
        let nameless = Body::new(&["a", "b"], &[Vec3::ZERO, Vec3::Y], 0);
        assert!(GestureSpotter::new(nameless, Vec::new(), 1.0).is_err());
    }
}
