//! The motion graph (Kovar, Gleicher and Pighin 2002): clips split at transition points into
//! edges, blended transition edges between them, pruned to the largest strongly connected
//! component so that every walk can go on forever.
//!
//! Coordinates: every edge plays in its **own coordinates**, those of the clip it starts in.
//! `Edge::align` maps the coordinates of the clip it ends in into them, so a walker that
//! holds the stage transform `S` of the current edge moves to `S ∘ align` at its end.
//! Headings are yaws of the root's local +Z axis, `atan2(f.x, f.z)`.

use std::ops::Range;

use glam::{Quat, Vec3};

use crate::analysis::qualities::Qualities;
use crate::body::motion::Motion;
use crate::body::skeleton::Skeleton;
use crate::store::Shared;

mod annotate;
mod build;
pub mod coarse;
pub mod locker;
mod play;

use crate::body::floor::Floor;
use annotate::head_and_effectors;

/// Stages of a build, as reported through [`Progress::stage`].
pub struct BuildStage;

impl BuildStage {
    /// Frame distances over all pairs (the long one).
    pub const DISTANCES: u8 = 0;
    /// Aligning the transitions kept and assembling the graph.
    pub const TRANSITIONS: u8 = 1;
    /// Annotating the edges.
    pub const ANNOTATIONS: u8 = 2;
    /// Their names, indexed by stage (what progress bars show).
    pub const NAMES: [&'static str; 3] = ["distances", "transitions", "annotations"];
}

/// How the distance threshold for transitions is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Threshold {
    /// Keep candidates with `D <= value` (units², the definition's weighted sum).
    Absolute(f64),
    /// Keep candidates below this quantile (0..1) of the distances of all valid frame pairs
    /// (free graphs: every pair outside the trivial band; measure graphs: every pair of
    /// measure boundaries).
    Quantile(f64),
    /// The lowest threshold whose largest strongly connected component plays at least this
    /// share (0..1) of the database's frames (a single long clip otherwise keeps only the
    /// few transitions of its most similar stretch).
    Coverage(f64),
}

/// How a transition edge moves from its source clip into its destination, chosen per build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TransitionMethod {
    /// Kovar's ease-in/ease-out blend of the two windows.
    #[default]
    Blend,
    /// Holden's inertialization: the destination plays at once, with the difference from the
    /// source (pose and velocity) added on and decaying to nothing over the window, a
    /// critically damped spring with half-life [`INERTIAL_HALF_LIFE`] of the window.
    Inertialize,
}

impl TransitionMethod {
    /// Every method's name, the default first.
    pub const NAMES: [&'static str; 2] = ["blend", "inertialize"];

    /// Its name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            TransitionMethod::Blend => "blend",
            TransitionMethod::Inertialize => "inertialize",
        }
    }

    /// The method named `name`, if any.
    #[must_use]
    pub fn from_name(name: &str) -> Option<TransitionMethod> {
        [TransitionMethod::Blend, TransitionMethod::Inertialize]
            .into_iter()
            .find(|m| m.name() == name)
    }
}

/// The inertializing spring's half-life as a share of the window: the offset is down to 2%
/// by the window's end (the rest is tapered off linearly, so the edge ends exactly on its
/// destination clip).
pub const INERTIAL_HALF_LIFE: f64 = 0.25;

/// The offset of an inertialized transition `p` frames in (of `k`): a critically damped
/// spring from offset `x0` and velocity `v0` (per frame), `(x0 + (v0 + y·x0)·p)·e^(−y·p)`
/// with `y = 2 ln 2 / half-life`, minus its value at `k − 1` scaled by `p / (k − 1)`.
#[must_use]
pub fn inertial_offset(x0: Vec3, v0: Vec3, p: usize, k: usize) -> Vec3 {
    let half_life = (INERTIAL_HALF_LIFE * k as f64).max(0.5);
    let y = (2.0 * std::f64::consts::LN_2 / half_life) as f32;
    let at = |p: f32| (x0 + (v0 + x0 * y) * p) * (-y * p).exp();
    let last = (k.max(2) - 1) as f32;
    at(p as f32) - at(last) * (p as f32 / last)
}

/// The coverage rule's default share of the database's frames.
pub const DEFAULT_COVERAGE: f64 = 0.9;

/// Measure-synchronous construction: nodes only at measure boundaries.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasureSpec {
    /// Frames per measure (the same for every clip).
    pub frames: usize,
    /// Beats per measure, when the measure comes from music (the meter's numerator).
    pub beats: Option<u32>,
    /// Per clip, the frame of the first downbeat.
    pub first_downbeat: Vec<usize>,
}

/// How to build a graph.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphParams {
    /// Window length in frames (Kovar's `k`); also the length of a blend.
    pub window: usize,
    /// Per-joint weights of the distance.
    pub weights: Vec<f64>,
    /// Which candidates become transitions.
    pub threshold: Threshold,
    /// Trivial band: pairs of one clip with `|j − (i + k − 1)| < band` are not candidates.
    pub band: usize,
    /// Measure-synchronous mode.
    pub measure: Option<MeasureSpec>,
    /// How transitions play.
    pub transition: TransitionMethod,
    /// The joint that carries the translation and facing, when the database names it (the
    /// joints above it must never move); `None` detects it ([`crate::body::motion::carrier_joint`]).
    pub carrier: Option<usize>,
    /// Free graphs: search distances on every `analysis`-th frame (1: every frame), then
    /// refine the minima found at the full rate ([`crate::graph::coarse`]).
    pub analysis: usize,
}

/// A clip of the graph's database.
#[derive(Debug, Clone)]
pub struct GraphClip {
    /// Its name in the database.
    pub name: String,
    /// Its motion (meters, the graph's frame time and skeleton).
    pub motion: Motion,
    /// The dance style the manifest tags it with (what the `style` mode recognises and
    /// prefers), if any.
    pub style: Option<String>,
    rotations: Shared<Quat>,
    translations: Shared<Vec3>,
    contacts: Shared<u8>,
    glitches: Vec<Range<usize>>,
    /// Made on first use: only the modes that answer the performer read them, and a graph
    /// loads without the work.
    qualities: std::sync::OnceLock<Vec<Qualities>>,
}

/// What a [`GraphClip`] derives from its motion (local rotations and translations, foot
/// contacts, glitches), as a graph file stores it so that loading skips the FK.
pub(crate) struct StoredClip {
    pub rotations: Shared<Quat>,
    pub translations: Shared<Vec3>,
    pub contacts: Shared<u8>,
    pub glitches: Vec<Range<usize>>,
}

/// A clip's foot contacts and glitch frames, from one pass of FK (derived from the motion,
/// so a graph file older than version 6, which does not store them, gets them too).
fn clip_features(motion: &Motion) -> (Vec<u8>, Vec<Range<usize>>) {
    let legs = crate::analysis::contacts::legs(&motion.skeleton);
    let jn = motion.skeleton.num_joints();
    let pos = crate::body::fk::forward_kinematics(motion, false).positions;
    let contacts = crate::analysis::contacts::detect_contacts(&pos, jn, motion.frame_time, &legs);
    let (_, glitches) = crate::analysis::glitch::glitches_in(&pos, jn, motion.frame_time);
    (contacts, glitches.into_iter().map(|g| g.frames).collect())
}

impl GraphClip {
    /// A clip, with its local rotations and translations cached for playback, its foot
    /// contacts ([`crate::graph::locker`]) and its capture glitches ([`crate::analysis::glitch`]) found.
    #[must_use]
    pub fn new(name: String, motion: Motion) -> Self {
        let (contacts, glitches) = clip_features(&motion);
        let rotations = motion.local_rotations();
        let translations: Shared<Vec3> = motion
            .local_translations()
            .iter()
            .map(glam::DVec3::as_vec3)
            .collect();
        GraphClip {
            name,
            motion,
            style: None,
            rotations: rotations.into(),
            translations,
            contacts: contacts.into(),
            glitches,
            qualities: std::sync::OnceLock::new(),
        }
    }

    /// A clip whose derived arrays were stored (a graph file's), checked for shape only:
    /// `rotations` and `translations` are `(frames, joints)`, `contacts` one per frame.
    ///
    /// # Errors
    /// A message naming the array whose length is wrong.
    pub(crate) fn from_stored(
        name: String,
        motion: Motion,
        derived: StoredClip,
    ) -> Result<Self, String> {
        let cells = motion.num_frames() * motion.skeleton.num_joints();
        let StoredClip {
            rotations,
            translations,
            contacts,
            glitches,
        } = derived;
        for (what, len, want) in [
            ("rotations", rotations.len(), cells),
            ("translations", translations.len(), cells),
            ("contacts", contacts.len(), motion.num_frames()),
        ] {
            if len != want {
                return Err(format!("clip {name}: {len} {what}, not {want}"));
            }
        }
        if glitches
            .iter()
            .any(|g| g.start >= g.end || g.end > motion.num_frames())
        {
            return Err(format!("clip {name}: a glitch outside its frames"));
        }
        Ok(GraphClip {
            name,
            motion,
            style: None,
            rotations,
            translations,
            contacts,
            glitches,
            qualities: std::sync::OnceLock::new(),
        })
    }

    /// Its local rotations and translations, `(frames, joints)`, as a graph file stores them.
    pub(crate) fn local_pose_arrays(&self) -> (&Shared<Quat>, &Shared<Vec3>) {
        (&self.rotations, &self.translations)
    }

    /// The clip tagged with a dance style (`None`, or an empty name, for none).
    #[must_use]
    pub fn with_style(mut self, style: Option<String>) -> Self {
        self.style = style.filter(|s| !s.is_empty());
        self
    }

    /// Per frame, the qualities of movement ([`crate::analysis::qualities`]), the body's pelvis the
    /// carrier (made the first time they are asked for).
    #[must_use]
    pub fn qualities(&self) -> &[Qualities] {
        self.qualities.get_or_init(|| {
            let m = &self.motion;
            let root = crate::body::motion::carrier_joint(&[m]);
            let body = crate::analysis::qualities::Body::of_skeleton(&m.skeleton, root);
            let pos = crate::body::fk::forward_kinematics(m, false).positions;
            crate::analysis::qualities::take_qualities(
                &body,
                &pos,
                m.skeleton.num_joints(),
                m.frame_time,
            )
        })
    }

    /// Frames of capture glitches ([`crate::analysis::glitch`]), which no edge plays.
    #[must_use]
    pub fn glitches(&self) -> &[Range<usize>] {
        &self.glitches
    }

    /// Per frame, bit `i` set when leg `i` of [`MotionGraph::legs`] is planted.
    #[must_use]
    pub fn contacts(&self) -> &[u8] {
        &self.contacts
    }

    /// Frames of the clip.
    #[must_use]
    pub fn num_frames(&self) -> usize {
        self.motion.num_frames()
    }
}

/// A node: the instant before `frame` of `clip` plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Node {
    /// Clip index.
    pub clip: u32,
    /// Frame index in that clip.
    pub frame: u32,
}

/// A transition: the window starting at `from_frame` of `from_clip` blended into the window
/// ending at `to_frame` of `to_clip`, aligned by `align`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Source clip.
    pub from_clip: u32,
    /// First frame of the source window.
    pub from_frame: u32,
    /// Destination clip.
    pub to_clip: u32,
    /// Last frame of the destination window.
    pub to_frame: u32,
    /// `D` at this pair.
    pub distance: f64,
    /// Maps the destination clip's coordinates into the source clip's.
    pub align: Floor,
}

/// What the behaviour modes need to know about an edge, in the edge's start frame (origin at
/// the root's floor position when the edge starts, +Z its heading).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Annotations {
    /// Seconds from the edge's start to the next edge's start.
    pub duration: f64,
    /// Root floor displacement `(dx, dz)` and heading change over the edge.
    pub displacement: [f64; 3],
    /// Root speed (3D), mean and max, m/s.
    pub speed_mean: f64,
    /// See `speed_mean`.
    pub speed_max: f64,
    /// Root acceleration magnitude, mean and max, m/s².
    pub accel_mean: f64,
    /// See `accel_mean`.
    pub accel_max: f64,
    /// World rotation of the head at the edge's last frame (xyzw), in the start frame.
    pub head_end: [f32; 4],
    /// Root `(x, z, heading)` at each frame and at the end (`frames + 1` entries).
    pub trajectory: Shared<[f32; 3]>,
    /// Mean joint speed, m/s (how energetic the move is).
    pub energy: f64,
    /// Mean distance of hands, feet and head from the root, m (how extended the body is).
    pub extension: f64,
}

/// An edge: `frames` frames of motion from one node to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// Start node.
    pub from: u32,
    /// End node.
    pub to: u32,
    /// The transition whose blend opens the edge, if any.
    pub transition: Option<u32>,
    /// The clip the edge ends in, and the frames of it played after the blend.
    pub clip: u32,
    /// See `clip`.
    pub tail: Range<u32>,
    /// Maps `clip`'s coordinates into the edge's own.
    pub align: Floor,
    /// Frames played.
    pub frames: u32,
    /// What the modes need.
    pub annotations: Annotations,
}

/// What was removed by pruning to the largest strongly connected component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pruned {
    /// Nodes removed.
    pub nodes: usize,
    /// Edges removed (clip edges and transitions).
    pub edges: usize,
    /// Transitions removed.
    pub transitions: usize,
    /// Database frames no kept edge plays (as clip frames, tails or blend sources).
    pub frames: usize,
}

/// How the graph was built and what came out.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildInfo {
    /// Window (and blend) length, frames.
    pub window: usize,
    /// Trivial band, frames.
    pub band: usize,
    /// Per-joint weights used.
    pub weights: Vec<f64>,
    /// The rule asked for.
    pub threshold_rule: Threshold,
    /// The distance threshold it resolved to.
    pub threshold: f64,
    /// How transitions play.
    pub transition: TransitionMethod,
    /// The carrier joint the database named, if it named one.
    pub carrier: Option<usize>,
    /// Frames per measure, in measure-synchronous graphs.
    pub measure_frames: Option<usize>,
    /// Beats per measure, in measure-synchronous graphs built from music.
    pub measure_beats: Option<u32>,
    /// Valid frame pairs compared.
    pub pairs: u64,
    /// Candidate transitions (local minima, or boundary pairs in measure mode).
    pub candidates: usize,
    /// Transitions under the threshold, before pruning.
    pub transitions_before: usize,
    /// What pruning removed.
    pub pruned: Pruned,
    /// The analysis stride the search ran at (1: every frame).
    pub analysis: usize,
}

/// A motion graph, ready to walk.
#[derive(Debug, Clone)]
pub struct MotionGraph {
    /// The database skeleton.
    pub skeleton: Skeleton,
    /// Seconds per frame.
    pub frame_time: f64,
    /// The database.
    pub clips: Vec<GraphClip>,
    /// Nodes, sorted by `(clip, frame)`.
    pub nodes: Vec<Node>,
    /// Edges, sorted by start node.
    pub edges: Vec<Edge>,
    /// Transitions kept (referenced by edges).
    pub transitions: Vec<Transition>,
    /// How it was built.
    pub info: BuildInfo,
    out_start: Vec<u32>,
    parents: Vec<Option<usize>>,
    head: usize,
    effectors: Vec<usize>,
    legs: Vec<crate::analysis::contacts::Leg>,
    carrier: Carrier,
    /// How far a walk can carry the root, by frames (see [`MotionGraph::walk_reach`]).
    walk_reach: std::sync::OnceLock<Vec<f32>>,
    /// What the all-pairs search of a free graph found (every local minimum, the distance
    /// histogram), kept so that [`MotionGraph::extend`] searches only the new pairs; `None`
    /// for measure-synchronous graphs and files written before format version 5.
    pub candidates: Option<std::sync::Arc<crate::distance::Candidates>>,
}

/// Seconds of walks [`MotionGraph::walk_reach`] tabulates (beyond, it adds up).
pub const WALK_REACH_SECONDS: f64 = 10.0;

/// A local pose: per joint rotation and translation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LocalPose {
    /// Local rotations.
    pub rotations: Vec<Quat>,
    /// Local translations (OFFSET or position channels).
    pub translations: Vec<Vec3>,
}

/// The joint a walk places on the stage, blends with the alignment's turn and reads the
/// dancer's position and heading from: the one that carries the body's translation and
/// facing ([`crate::body::motion::carrier_joint`]), usually the root. Above it sits a chain of
/// joints that never move, so its parent's world transform is one constant: a floor motion
/// in the world is the same motion conjugated into the carrier's parent frame, and blending
/// its local transform is blending its world transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carrier {
    /// The joint.
    pub joint: usize,
    /// Its parent's world rotation (identity for the root).
    pub parent_rotation: Quat,
    /// Its parent's world position (zero for the root).
    pub parent_translation: Vec3,
}

impl Carrier {
    /// The root itself.
    pub const ROOT: Carrier = Carrier {
        joint: 0,
        parent_rotation: Quat::IDENTITY,
        parent_translation: Vec3::ZERO,
    };

    /// The floor rotation of `f` as a rotation of the carrier's local frame.
    #[must_use]
    pub fn turn(&self, f: &Floor) -> Quat {
        let p = self.parent_rotation;
        (p.conjugate() * f.rotation() * p).normalize()
    }

    /// Apply a floor motion to `pose` (moving the carrier, and with it the body).
    pub fn transform(&self, pose: &mut LocalPose, f: &Floor) {
        self.transform_frame(&mut pose.rotations, &mut pose.translations, f);
    }

    /// [`Carrier::transform`] of one frame's local rotations and translations.
    pub fn transform_frame(&self, rotations: &mut [Quat], translations: &mut [Vec3], f: &Floor) {
        let j = self.joint;
        if j >= rotations.len().min(translations.len()) {
            return;
        }
        let p = self.parent_rotation;
        rotations[j] = (self.turn(f) * rotations[j]).normalize();
        let world = self.parent_translation + p * translations[j];
        let moved = f.apply(world.as_dvec3()).as_vec3();
        translations[j] = p.conjugate() * (moved - self.parent_translation);
    }

    /// The carrier's world position and rotation in `pose`.
    #[must_use]
    pub fn world(&self, pose: &LocalPose) -> (Vec3, Quat) {
        let j = self.joint;
        (
            self.parent_translation + self.parent_rotation * pose.translations[j],
            self.parent_rotation * pose.rotations[j],
        )
    }

    /// The change of the carrier's local translation that moves it by `d` in the world.
    #[must_use]
    pub fn local_shift(&self, d: Vec3) -> Vec3 {
        self.parent_rotation.conjugate() * d
    }
}

/// The ease-in/ease-out weight of the source clip at blend frame `p` of `k`:
/// `α(p) = 2u³ − 3u² + 1`, `u = (p + 1)/k` (1 at the start, exactly 0 at `p = k − 1`).
#[must_use]
pub fn blend_weight(p: usize, k: usize) -> f64 {
    let u = (p + 1) as f64 / k as f64;
    2.0 * u * u * u - 3.0 * u * u + 1.0
}

/// Blend rotation `a` towards `b` by `w` (0 gives `a`, 1 gives `b`), turning by the relative
/// rotation `a⁻¹b` taken in the hemisphere of `reference`: the relative rotation of the
/// neighbouring blend frame (see [`blend_hemispheres`]). Per-frame shortest arcs flip side
/// when the two poses pass half a turn apart during a blend (a wrist's twist, which joint
/// positions barely show), throwing the joint round in one frame; following the relative
/// rotation from frame to frame keeps the turn continuous, and equals the shortest arc
/// whenever the two poses stay under half a turn apart.
#[must_use]
pub fn blend_rotation(a: Quat, b: Quat, reference: Quat, w: f32) -> Quat {
    let mut r = a.conjugate() * b;
    if r.dot(reference) < 0.0 {
        r = -r;
    }
    // The turn of r (up to a whole turn: never shortened again), a fraction w of it.
    let v = glam::Vec3::new(r.x, r.y, r.z);
    let s = v.length();
    if s < 1e-9 {
        return a;
    }
    let angle = 2.0 * s.atan2(r.w);
    (a * Quat::from_axis_angle(v / s, angle * w)).normalize()
}

/// The relative rotation `a⁻¹b` of blend frame `p` of `k`, in the hemisphere reached by
/// following it frame by frame from the blend's middle frame (taken shortest there), so every
/// frame of a blend turns each joint the same way round. `pair(i)` gives frame `i`'s two
/// rotations.
#[must_use]
pub fn blend_hemispheres(p: usize, k: usize, pair: impl Fn(usize) -> (Quat, Quat)) -> Quat {
    let relative = |i: usize| {
        let (a, b) = pair(i);
        a.conjugate() * b
    };
    let mid = k / 2;
    let mut r = relative(mid);
    if r.w < 0.0 {
        r = -r;
    }
    let mut follow = |i: usize| {
        let next = relative(i);
        r = if next.dot(r) < 0.0 { -next } else { next };
    };
    if p >= mid {
        (mid + 1..=p).for_each(&mut follow);
    } else {
        (p..mid).rev().for_each(&mut follow);
    }
    r
}

/// [`blend_hemispheres`] for every frame `0..k` of a blend, in one pass outwards from the
/// middle: the same values, each frame one step from its neighbour's.
#[must_use]
pub fn blend_hemisphere_refs(k: usize, pair: impl Fn(usize) -> (Quat, Quat)) -> Vec<Quat> {
    let relative = |i: usize| {
        let (a, b) = pair(i);
        a.conjugate() * b
    };
    let mut out = vec![Quat::IDENTITY; k];
    if k == 0 {
        return out;
    }
    let mid = k / 2;
    let mut r = relative(mid);
    if r.w < 0.0 {
        r = -r;
    }
    out[mid] = r;
    let follow = |prev: Quat, i: usize| {
        let next = relative(i);
        if next.dot(prev) < 0.0 { -next } else { next }
    };
    for i in mid + 1..k {
        out[i] = follow(out[i - 1], i);
    }
    for i in (0..mid).rev() {
        out[i] = follow(out[i + 1], i);
    }
    out
}

/// The carrier of `clips` (`named`, or detected) and its static parent's world transform
/// (from the first frame).
fn find_carrier(skeleton: &Skeleton, clips: &[GraphClip], named: Option<usize>) -> Carrier {
    let motions: Vec<&Motion> = clips.iter().map(|c| &c.motion).collect();
    let joint = named
        .filter(|&j| j < skeleton.num_joints())
        .unwrap_or_else(|| crate::body::motion::carrier_joint(&motions));
    let (Some(parent), Some(first)) = (
        skeleton.joints.get(joint).and_then(|j| j.parent),
        clips.first(),
    ) else {
        return Carrier::ROOT;
    };
    let jn = skeleton.num_joints();
    if first.num_frames() == 0 {
        return Carrier::ROOT;
    }
    let (pos, rot) = crate::body::fk::forward_kinematics_frame(
        skeleton,
        &first.rotations[..jn],
        &first.translations[..jn],
    );
    Carrier {
        joint,
        parent_rotation: rot[parent],
        parent_translation: pos[parent],
    }
}

impl MotionGraph {
    /// Rebuild the derived indexes after the fields were set (used by the file loader).
    pub(crate) fn from_parts(
        skeleton: Skeleton,
        frame_time: f64,
        clips: Vec<GraphClip>,
        nodes: Vec<Node>,
        edges: Vec<Edge>,
        transitions: Vec<Transition>,
        info: BuildInfo,
    ) -> MotionGraph {
        let (head, effectors) = head_and_effectors(&skeleton);
        let legs = crate::analysis::contacts::legs(&skeleton);
        let carrier = find_carrier(&skeleton, &clips, info.carrier);
        let parents = skeleton.joints.iter().map(|j| j.parent).collect();
        let mut out_start = vec![0u32; nodes.len() + 1];
        for e in &edges {
            out_start[e.from as usize + 1] += 1;
        }
        for n in 0..nodes.len() {
            out_start[n + 1] += out_start[n];
        }
        MotionGraph {
            skeleton,
            frame_time,
            clips,
            nodes,
            edges,
            transitions,
            info,
            out_start,
            parents,
            head,
            effectors,
            legs,
            carrier,
            walk_reach: std::sync::OnceLock::new(),
            candidates: None,
        }
    }

    /// An upper bound on how far (meters, on the floor) any walk starting at a node can
    /// carry the root within `seconds`: by dynamic programming over the edges, each
    /// edge's farthest excursion from its start, or its net displacement and the best of
    /// what follows. Tabulated by frame up to [`WALK_REACH_SECONDS`] on first use (after
    /// the annotations, which it reads); beyond that, walks add up (a walk of `a + b`
    /// seconds goes no farther than one of `a` and one of `b`).
    #[must_use]
    pub fn walk_reach(&self, seconds: f64) -> f64 {
        let table = self.walk_reach.get_or_init(|| self.tabulate_reach());
        let last = table.len() - 1;
        let frames = (seconds.max(0.0) / self.frame_time).ceil();
        if frames <= last as f64 {
            return f64::from(table[frames as usize]);
        }
        let whole = (frames / last as f64).ceil();
        whole * f64::from(table[last])
    }

    fn tabulate_reach(&self) -> Vec<f32> {
        let frames = ((WALK_REACH_SECONDS / self.frame_time).ceil() as usize).max(1);
        let floor = |p: [f32; 3]| f64::from(p[0]).hypot(f64::from(p[1]));
        let edges: Vec<(usize, usize, f64, f64)> = self
            .edges
            .iter()
            .map(|e| {
                let t = &e.annotations.trajectory;
                let far = t.iter().map(|&p| floor(p)).fold(0.0, f64::max);
                let net = t.last().map_or(0.0, |&p| floor(p));
                (e.frames.max(1) as usize, e.to as usize, far, net)
            })
            .collect();
        let n = self.nodes.len();
        // reach[f * n + node]: the farthest a walk from `node` gets within f frames.
        let mut reach = vec![0.0_f32; (frames + 1) * n];
        let mut table = vec![0.0_f32; frames + 1];
        for f in 1..=frames {
            for (node, out) in self.out_start.windows(2).enumerate() {
                let mut best = 0.0_f64;
                for &(len, to, far, net) in &edges[out[0] as usize..out[1] as usize] {
                    let v = if len > f {
                        far
                    } else {
                        far.max(net + f64::from(reach[(f - len) * n + to]))
                    };
                    best = best.max(v);
                }
                reach[f * n + node] = best as f32;
            }
            table[f] = reach[f * n..(f + 1) * n]
                .iter()
                .copied()
                .fold(0.0, f32::max);
        }
        table
    }

    /// The joint placed on the stage (see [`Carrier`]).
    #[must_use]
    pub fn carrier(&self) -> &Carrier {
        &self.carrier
    }

    /// How far the body's front ([`crate::analysis::qualities::Body::heading`]) turns from the
    /// carrier's +Z (the heading the simulation tracks), radians: the circular mean over up
    /// to 64 frames of the first clip (a skeleton's front is fixed to its pelvis, whatever
    /// the clip). 0 without twin joints to read a front from.
    #[must_use]
    pub fn front_offset(&self) -> f64 {
        let Some(clip) = self.clips.first() else {
            return 0.0;
        };
        let m = &clip.motion;
        let jn = m.skeleton.num_joints();
        let frames = m.num_frames();
        if jn == 0 || frames == 0 {
            return 0.0;
        }
        let body = crate::analysis::qualities::Body::of_skeleton(&m.skeleton, self.carrier.joint);
        // FK of the sampled frames only: this runs at every simulation's start.
        let picked: Vec<f64> = (0..frames)
            .step_by(frames.div_ceil(64))
            .flat_map(|f| m.frame(f).iter().copied())
            .collect();
        let Ok(sample) = crate::body::motion::Motion::new(m.skeleton.clone(), m.frame_time, picked)
        else {
            return 0.0;
        };
        let fk = crate::body::fk::forward_kinematics(&sample, true);
        let (mut s, mut c) = (0.0, 0.0);
        for f in 0..sample.num_frames() {
            let pose = &fk.positions[f * jn..(f + 1) * jn];
            let Some(front) = body.heading(pose) else {
                return 0.0;
            };
            let fwd = fk.rotations[f * jn + self.carrier.joint] * Vec3::Z;
            let root = f64::from(fwd.x).atan2(f64::from(fwd.z));
            let d = front - root;
            s += d.sin();
            c += d.cos();
        }
        s.atan2(c)
    }

    /// The qualities of movement of edge `e`: the mean over the frames it plays, read in the
    /// clip it ends in (its blend, the destination's frames it leads into).
    ///
    /// # Panics
    /// If `e` is not an edge of the graph.
    #[must_use]
    pub fn edge_qualities(&self, e: usize) -> Qualities {
        let edge = &self.edges[e];
        let q = self.clips[edge.clip as usize].qualities();
        let end = (edge.tail.end as usize).min(q.len());
        let start = end.saturating_sub(edge.frames as usize);
        Qualities::mean(&q[start..end])
    }

    /// The legs foot locking holds (bit `i` of every contact mask is leg `i`).
    #[must_use]
    pub fn legs(&self) -> &[crate::analysis::contacts::Leg] {
        &self.legs
    }

    /// Whether frame `p` of edge `e` is a blend frame, and which feet are planted in it: in a
    /// blend, those planted in both source frames; elsewhere, those planted in the clip.
    ///
    /// # Panics
    /// If `e` or `p` is out of range.
    #[must_use]
    pub fn frame_contacts(&self, e: usize, p: usize) -> (bool, u8) {
        let edge = &self.edges[e];
        let k = self.info.window;
        match edge.transition {
            Some(t) if p < k => {
                let t = &self.transitions[t as usize];
                let a = self.clips[t.from_clip as usize].contacts[t.from_frame as usize + p];
                let b = self.clips[t.to_clip as usize].contacts[t.to_frame as usize + 1 - k + p];
                (true, a & b)
            }
            _ => {
                let blend = if edge.transition.is_some() { k } else { 0 };
                let f = edge.tail.start as usize + (p - blend);
                (false, self.clips[edge.clip as usize].contacts[f])
            }
        }
    }

    /// Indices of the edges leaving `node` (edges are sorted by start node).
    #[must_use]
    pub fn out_edges(&self, node: u32) -> Range<u32> {
        let n = node as usize;
        self.out_start[n]..self.out_start[n + 1]
    }

    /// Total frames of the database.
    #[must_use]
    pub fn database_frames(&self) -> usize {
        self.clips.iter().map(GraphClip::num_frames).sum()
    }
}
