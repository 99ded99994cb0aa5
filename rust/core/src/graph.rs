//! The motion graph (Kovar, Gleicher and Pighin 2002): clips split at transition points into
//! edges, blended transition edges between them, pruned to the largest strongly connected
//! component so that every walk can go on forever.
//!
//! Coordinates: every edge plays in its **own coordinates**, those of the clip it starts in.
//! `Edge::align` maps the coordinates of the clip it ends in into them, so a walker that
//! holds the stage transform `S` of the current edge moves to `S ∘ align` at its end.
//! Headings are yaws of the root's local +Z axis, `atan2(f.x, f.z)`.

use std::collections::BTreeSet;
use std::ops::Range;

use glam::{DVec3, Quat, Vec3};
use petgraph::graph::{DiGraph, NodeIndex};
use rayon::prelude::*;

use crate::distance::{Alignment, Progress, frame_distance, transition_candidates};
use crate::error::CoreError;
use crate::fk::{forward_kinematics, forward_kinematics_local};
use crate::motion::Motion;
use crate::skeleton::Skeleton;

/// A rigid motion of the floor: rotation `theta` about +Y, then translation `(x0, z0)`;
/// `T(x, y, z) = (x cosθ + z sinθ + x0, y, −x sinθ + z cosθ + z0)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Floor {
    /// Rotation about +Y, radians.
    pub theta: f64,
    /// Translation along x.
    pub x0: f64,
    /// Translation along z.
    pub z0: f64,
}

impl Floor {
    /// The identity.
    pub const IDENTITY: Floor = Floor {
        theta: 0.0,
        x0: 0.0,
        z0: 0.0,
    };

    /// Apply to a point.
    #[must_use]
    pub fn apply(&self, p: DVec3) -> DVec3 {
        let (s, c) = self.theta.sin_cos();
        DVec3::new(
            p.x * c + p.z * s + self.x0,
            p.y,
            -p.x * s + p.z * c + self.z0,
        )
    }

    /// The rotation as a quaternion.
    #[must_use]
    pub fn rotation(&self) -> Quat {
        Quat::from_rotation_y(self.theta as f32)
    }

    /// `self ∘ other`: apply `other` first.
    #[must_use]
    pub fn then_after(&self, other: &Floor) -> Floor {
        let t = self.apply(DVec3::new(other.x0, 0.0, other.z0));
        Floor {
            theta: wrap_angle(self.theta + other.theta),
            x0: t.x,
            z0: t.z,
        }
    }
}

impl From<Alignment> for Floor {
    fn from(a: Alignment) -> Self {
        Floor {
            theta: a.theta,
            x0: a.x0,
            z0: a.z0,
        }
    }
}

/// An angle wrapped to `(-π, π]`.
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// Stages of a build, as reported through [`Progress::stage`].
pub struct Stage;

impl Stage {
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
}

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
}

/// A clip of the graph's database.
#[derive(Debug, Clone)]
pub struct GraphClip {
    /// Its name in the database.
    pub name: String,
    /// Its motion (meters, the graph's frame time and skeleton).
    pub motion: Motion,
    rotations: Vec<Quat>,
    translations: Vec<Vec3>,
}

impl GraphClip {
    /// A clip, with its local rotations and translations cached for playback.
    #[must_use]
    pub fn new(name: String, motion: Motion) -> Self {
        let rotations = motion.local_rotations();
        let translations = motion
            .local_translations()
            .iter()
            .map(glam::DVec3::as_vec3)
            .collect();
        GraphClip {
            name,
            motion,
            rotations,
            translations,
        }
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
    pub trajectory: Vec<[f32; 3]>,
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
}

/// A local pose: per joint rotation and translation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LocalPose {
    /// Local rotations.
    pub rotations: Vec<Quat>,
    /// Local translations (OFFSET or position channels).
    pub translations: Vec<Vec3>,
}

impl LocalPose {
    /// Apply a floor motion to the root (joint 0).
    pub fn transform(&mut self, f: &Floor) {
        if let (Some(q), Some(t)) = (self.rotations.first_mut(), self.translations.first_mut()) {
            *q = (f.rotation() * *q).normalize();
            *t = f.apply(t.as_dvec3()).as_vec3();
        }
    }
}

/// The ease-in/ease-out weight of the source clip at blend frame `p` of `k`:
/// `α(p) = 2u³ − 3u² + 1`, `u = (p + 1)/k` (1 at the start, exactly 0 at `p = k − 1`).
#[must_use]
pub fn blend_weight(p: usize, k: usize) -> f64 {
    let u = (p + 1) as f64 / k as f64;
    2.0 * u * u * u - 3.0 * u * u + 1.0
}

fn head_and_effectors(sk: &Skeleton) -> (usize, Vec<usize>) {
    use crate::joints::{is_effector, is_head};
    let names: Vec<&str> = sk.joints.iter().map(|j| j.name.as_str()).collect();
    let head = names.iter().position(|n| is_head(n)).unwrap_or_else(|| {
        // No joint named head: the highest joint of the rest pose.
        let (rest, _) = crate::fk::rest_positions(sk);
        rest.iter()
            .enumerate()
            .max_by(|a, b| a.1.y.total_cmp(&b.1.y))
            .map_or(0, |(i, _)| i)
    });
    let mut eff: Vec<usize> = names
        .iter()
        .enumerate()
        .filter(|(_, n)| is_effector(n))
        .map(|(i, _)| i)
        .collect();
    if eff.is_empty() {
        // Fall back to the leaves of the hierarchy.
        eff = (0..sk.num_joints())
            .filter(|&j| !sk.joints.iter().any(|c| c.parent == Some(j)))
            .collect();
    }
    (head, eff)
}

impl MotionGraph {
    /// Build a graph from clips that share one skeleton and frame time (meters).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on inconsistent clips or parameters,
    /// [`CoreError::Cancelled`] if `progress` is cancelled.
    pub fn build(
        clips: Vec<GraphClip>,
        params: &GraphParams,
        progress: &Progress,
    ) -> Result<MotionGraph, CoreError> {
        let first = clips
            .first()
            .ok_or_else(|| CoreError::InvalidArgument("no clips to build a graph from".into()))?;
        let skeleton = first.motion.skeleton.clone();
        let frame_time = first.motion.frame_time;
        for c in &clips {
            if c.motion.skeleton != skeleton {
                return Err(CoreError::InvalidArgument(format!(
                    "clip {:?} does not have the first clip's skeleton",
                    c.name
                )));
            }
            if (c.motion.frame_time - frame_time).abs() > 1e-9 * frame_time {
                return Err(CoreError::InvalidArgument(format!(
                    "clip {:?} has frame time {} s, the first clip {} s",
                    c.name, c.motion.frame_time, frame_time
                )));
            }
        }
        let k = params.window;
        if k < 2 {
            return Err(CoreError::InvalidArgument(format!(
                "the window must be at least 2 frames, got {k}"
            )));
        }
        if params.weights.len() != skeleton.num_joints() {
            return Err(CoreError::InvalidArgument(format!(
                "{} weights for {} joints",
                params.weights.len(),
                skeleton.num_joints()
            )));
        }
        match params.threshold {
            Threshold::Absolute(v) if !(v.is_finite() && v >= 0.0) => {
                return Err(CoreError::InvalidArgument(format!(
                    "an absolute threshold must be a finite distance >= 0, got {v}"
                )));
            }
            Threshold::Quantile(q) if !(q > 0.0 && q <= 1.0) => {
                return Err(CoreError::InvalidArgument(format!(
                    "a relative threshold must be a fraction in (0, 1], got {q}"
                )));
            }
            _ => {}
        }
        let poses: Vec<Vec<Vec3>> = clips
            .iter()
            .map(|c| forward_kinematics(&c.motion, false).positions)
            .collect();
        let views: Vec<&[Vec3]> = poses.iter().map(Vec::as_slice).collect();
        let p = skeleton.num_joints();
        progress.begin(Stage::DISTANCES, 0);
        let found = match &params.measure {
            None => free_transitions(&clips, &views, p, params, progress)?,
            Some(m) => measure_transitions(&clips, &views, p, params, m)?,
        };
        progress.check()?;
        progress.begin(Stage::TRANSITIONS, 1);
        let mut graph = assemble(skeleton, frame_time, clips, params, &found)?;
        progress.begin(Stage::ANNOTATIONS, graph.edges.len() as u64);
        graph.annotate(progress)?;
        Ok(graph)
    }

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
        }
    }

    /// Indices of the edges leaving `node` (edges are sorted by start node).
    #[must_use]
    pub fn out_edges(&self, node: u32) -> Range<u32> {
        let n = node as usize;
        self.out_start[n]..self.out_start[n + 1]
    }

    /// The local pose of frame `p` of edge `e`, in the edge's coordinates.
    ///
    /// # Panics
    /// If `e` or `p` is out of range.
    #[must_use]
    pub fn edge_pose(&self, e: usize, p: usize) -> LocalPose {
        let edge = &self.edges[e];
        let k = self.info.window;
        let jn = self.skeleton.num_joints();
        let clip_frame = |clip: u32, f: usize| {
            let c = &self.clips[clip as usize];
            LocalPose {
                rotations: c.rotations[f * jn..(f + 1) * jn].to_vec(),
                translations: c.translations[f * jn..(f + 1) * jn].to_vec(),
            }
        };
        let blend_len = if edge.transition.is_some() { k } else { 0 };
        if p < blend_len {
            let t = &self.transitions[edge.transition.unwrap_or(0) as usize];
            let a = clip_frame(t.from_clip, t.from_frame as usize + p);
            let mut b = clip_frame(t.to_clip, t.to_frame as usize + 1 - k + p);
            b.transform(&t.align);
            let w = (1.0 - blend_weight(p, k)) as f32;
            LocalPose {
                rotations: a
                    .rotations
                    .iter()
                    .zip(&b.rotations)
                    .map(|(qa, qb)| qa.slerp(*qb, w).normalize())
                    .collect(),
                translations: a
                    .translations
                    .iter()
                    .zip(&b.translations)
                    .map(|(ta, tb)| ta.lerp(*tb, w))
                    .collect(),
            }
        } else {
            let f = edge.tail.start as usize + (p - blend_len);
            let mut pose = clip_frame(edge.clip, f);
            pose.transform(&edge.align);
            pose
        }
    }

    /// Every frame of edge `e` and then the first frame of what follows it (the end node's
    /// frame), as `(frames + 1) * joints` local rotations and translations.
    fn edge_frames_with_end(&self, e: usize) -> (Vec<Quat>, Vec<Vec3>) {
        let edge = &self.edges[e];
        let n = edge.frames as usize;
        let mut rots = Vec::with_capacity((n + 1) * self.parents.len());
        let mut trans = Vec::with_capacity((n + 1) * self.parents.len());
        for p in 0..n {
            let pose = self.edge_pose(e, p);
            rots.extend_from_slice(&pose.rotations);
            trans.extend_from_slice(&pose.translations);
        }
        let node = self.nodes[edge.to as usize];
        let c = &self.clips[node.clip as usize];
        let jn = self.parents.len();
        let f = (node.frame as usize).min(c.num_frames().saturating_sub(1));
        let mut end = LocalPose {
            rotations: c.rotations[f * jn..(f + 1) * jn].to_vec(),
            translations: c.translations[f * jn..(f + 1) * jn].to_vec(),
        };
        end.transform(&edge.align);
        rots.extend_from_slice(&end.rotations);
        trans.extend_from_slice(&end.translations);
        (rots, trans)
    }

    pub(crate) fn annotate(&mut self, progress: &Progress) -> Result<(), CoreError> {
        let anns: Vec<Annotations> = (0..self.edges.len())
            .into_par_iter()
            .map(|e| {
                let a = self.annotations_of(e);
                progress.advance(1).map(|()| a)
            })
            .collect::<Result<_, _>>()?;
        for (e, a) in self.edges.iter_mut().zip(anns) {
            e.annotations = a;
        }
        Ok(())
    }

    fn annotations_of(&self, e: usize) -> Annotations {
        let jn = self.parents.len();
        let n = self.edges[e].frames as usize;
        let (rots, trans) = self.edge_frames_with_end(e);
        let (pos, grot) = forward_kinematics_local(&self.parents, &rots, &trans);
        let dt = self.frame_time;
        let root = |f: usize| pos[f * jn].as_dvec3();
        let heading = |f: usize| {
            let fwd = grot[f * jn] * Vec3::Z;
            f64::from(fwd.x).atan2(f64::from(fwd.z))
        };
        let (o, h0) = (root(0), heading(0));
        let (s, c) = (-h0).sin_cos();
        let local = |p: DVec3| {
            let d = p - o;
            (d.x * c + d.z * s, -d.x * s + d.z * c)
        };
        let trajectory: Vec<[f32; 3]> = (0..=n)
            .map(|f| {
                let (x, z) = local(root(f));
                [x as f32, z as f32, wrap_angle(heading(f) - h0) as f32]
            })
            .collect();
        let end = trajectory[n];
        let speeds: Vec<f64> = (0..n)
            .map(|f| (root(f + 1) - root(f)).length() / dt)
            .collect();
        let accels: Vec<f64> = (1..n)
            .map(|f| (root(f + 1) - 2.0 * root(f) + root(f - 1)).length() / (dt * dt))
            .collect();
        let mean = |v: &[f64]| {
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        let mut joint_speed = 0.0;
        for f in 0..n {
            for j in 0..jn {
                joint_speed += f64::from((pos[(f + 1) * jn + j] - pos[f * jn + j]).length()) / dt;
            }
        }
        let mut ext = 0.0;
        for f in 0..n {
            for &j in &self.effectors {
                ext += f64::from((pos[f * jn + j] - pos[f * jn]).length());
            }
        }
        let head = Quat::from_rotation_y(-h0 as f32) * grot[(n - 1) * jn + self.head];
        Annotations {
            duration: n as f64 * dt,
            displacement: [f64::from(end[0]), f64::from(end[1]), f64::from(end[2])],
            speed_mean: mean(&speeds),
            speed_max: max(&speeds),
            accel_mean: mean(&accels),
            accel_max: max(&accels),
            head_end: head.normalize().to_array(),
            trajectory,
            energy: joint_speed / (n * jn) as f64,
            extension: ext / (n * self.effectors.len().max(1)) as f64,
        }
    }

    /// The motion of a walk: `edges` played one after the other (each must start where the
    /// previous ends), with the first edge's coordinates placed on the stage by `start`.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on an unknown edge or a walk that is not connected.
    pub fn synthesize(&self, edges: &[u32], start: Floor) -> Result<Motion, CoreError> {
        let mut stage = start;
        let mut rots = Vec::new();
        let mut trans = Vec::new();
        for (n, &e) in edges.iter().enumerate() {
            let edge = self.edges.get(e as usize).ok_or_else(|| {
                CoreError::InvalidArgument(format!(
                    "edge {e} (step {n} of the walk) does not exist; the graph has {} edges",
                    self.edges.len()
                ))
            })?;
            if n > 0 && self.edges[edges[n - 1] as usize].to != edge.from {
                return Err(CoreError::InvalidArgument(format!(
                    "step {n} of the walk: edge {e} does not start where edge {} ends",
                    edges[n - 1]
                )));
            }
            for p in 0..edge.frames as usize {
                let mut pose = self.edge_pose(e as usize, p);
                pose.transform(&stage);
                rots.extend(pose.rotations.iter().copied().map(Quat::as_dquat));
                trans.extend(pose.translations.iter().map(Vec3::as_dvec3));
            }
            stage = stage.then_after(&edge.align);
        }
        Motion::from_local(self.skeleton.clone(), self.frame_time, &rots, &trans)
    }

    /// Total frames of the database.
    #[must_use]
    pub fn database_frames(&self) -> usize {
        self.clips.iter().map(GraphClip::num_frames).sum()
    }
}

/// Transitions found, before the graph is assembled.
struct Found {
    transitions: Vec<Transition>,
    threshold: f64,
    pairs: u64,
    candidates: usize,
}

fn clip_offsets(views: &[&[Vec3]], p: usize) -> Vec<usize> {
    let mut off = vec![0];
    for v in views {
        off.push(off.last().copied().unwrap_or(0) + v.len() / p);
    }
    off
}

fn free_transitions(
    clips: &[GraphClip],
    views: &[&[Vec3]],
    p: usize,
    params: &GraphParams,
    progress: &Progress,
) -> Result<Found, CoreError> {
    let k = params.window;
    let cand = transition_candidates(views, p, &params.weights, k, params.band, progress)?;
    let threshold = match params.threshold {
        Threshold::Absolute(v) => v,
        Threshold::Quantile(q) => cand.histogram.quantile(q).unwrap_or(0.0),
    };
    let off = clip_offsets(views, p);
    let locate = |g: u32| {
        let g = g as usize;
        let c = off.partition_point(|&o| o <= g) - 1;
        (c, g - off[c])
    };
    let kept: Vec<_> = cand
        .minima
        .iter()
        .filter(|m| f64::from(m.distance) <= threshold)
        .map(|m| (locate(m.from), locate(m.to)))
        // Land on a frame that exists: the destination clip must go on after the window.
        .filter(|&(_, (cb, j))| j + 1 < clips[cb].num_frames())
        .collect();
    let transitions = kept
        .par_iter()
        .map(|&((ca, i), (cb, j))| {
            let al = frame_distance(views[ca], i, views[cb], j, p, &params.weights, k)?;
            Ok(Transition {
                from_clip: ca as u32,
                from_frame: i as u32,
                to_clip: cb as u32,
                to_frame: j as u32,
                distance: al.distance,
                align: al.into(),
            })
        })
        .collect::<Result<Vec<_>, CoreError>>()?;
    Ok(Found {
        transitions,
        threshold,
        pairs: cand.pairs,
        candidates: cand.minima.len(),
    })
}

fn measure_transitions(
    clips: &[GraphClip],
    views: &[&[Vec3]],
    p: usize,
    params: &GraphParams,
    m: &MeasureSpec,
) -> Result<Found, CoreError> {
    let (k, n) = (params.window, m.frames);
    if m.first_downbeat.len() != clips.len() {
        return Err(CoreError::InvalidArgument(format!(
            "{} first downbeats for {} clips",
            m.first_downbeat.len(),
            clips.len()
        )));
    }
    if n < k {
        return Err(CoreError::InvalidArgument(format!(
            "a measure of {n} frames is shorter than the {k}-frame blend window"
        )));
    }
    if m.beats == Some(0) {
        return Err(CoreError::InvalidArgument(
            "a measure needs at least one beat".into(),
        ));
    }
    // Every (clip, boundary) a transition may leave (its window fits) or enter (a whole
    // measure fits after the boundary).
    let mut leave = Vec::new();
    let mut enter = Vec::new();
    for (c, clip) in clips.iter().enumerate() {
        let f = clip.num_frames();
        let mut b = m.first_downbeat[c];
        while b + k <= f {
            leave.push((c, b));
            if b + n <= f {
                enter.push((c, b));
            }
            b += n;
        }
    }
    let pairs: Vec<((usize, usize), (usize, usize))> = leave
        .iter()
        .flat_map(|&a| enter.iter().map(move |&b| (a, b)))
        .filter(|&(a, b)| a != b)
        .collect();
    let scored = pairs
        .par_iter()
        .map(|&((ca, ba), (cb, bb))| {
            frame_distance(views[ca], ba, views[cb], bb + k - 1, p, &params.weights, k)
                .map(|al| (ca, ba, cb, bb, al))
        })
        .collect::<Result<Vec<_>, CoreError>>()?;
    let threshold = match params.threshold {
        Threshold::Absolute(v) => v,
        Threshold::Quantile(q) => {
            let mut d: Vec<f64> = scored.iter().map(|s| s.4.distance).collect();
            d.sort_by(f64::total_cmp);
            if d.is_empty() {
                0.0
            } else {
                d[((q * d.len() as f64).ceil() as usize).clamp(1, d.len()) - 1]
            }
        }
    };
    let transitions = scored
        .iter()
        .filter(|s| s.4.distance <= threshold)
        .map(|&(ca, ba, cb, bb, al)| Transition {
            from_clip: ca as u32,
            from_frame: ba as u32,
            to_clip: cb as u32,
            to_frame: (bb + k - 1) as u32,
            distance: al.distance,
            align: al.into(),
        })
        .collect();
    Ok(Found {
        transitions,
        threshold,
        pairs: scored.len() as u64,
        candidates: scored.len(),
    })
}

/// Nodes, clip edges and transition edges, pruned to the largest strongly connected component.
#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn assemble(
    skeleton: Skeleton,
    frame_time: f64,
    clips: Vec<GraphClip>,
    params: &GraphParams,
    found: &Found,
) -> Result<MotionGraph, CoreError> {
    let k = params.window as u32;
    let measure = params.measure.as_ref();
    // Split points of every clip.
    let mut points: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); clips.len()];
    match measure {
        Some(m) => {
            for (c, clip) in clips.iter().enumerate() {
                let mut b = m.first_downbeat[c];
                while b <= clip.num_frames() {
                    points[c].insert(b as u32);
                    b += m.frames;
                }
            }
        }
        None => {
            for t in &found.transitions {
                points[t.from_clip as usize].insert(t.from_frame);
                points[t.to_clip as usize].insert(t.to_frame + 1);
            }
        }
    }
    let nodes: Vec<Node> = points
        .iter()
        .enumerate()
        .flat_map(|(c, s)| {
            s.iter().map(move |&f| Node {
                clip: c as u32,
                frame: f,
            })
        })
        .collect();
    let node_of = |clip: u32, frame: u32| {
        nodes
            .binary_search(&Node { clip, frame })
            .map(|i| i as u32)
            .ok()
    };
    let mut edges = Vec::new();
    // Clip edges between consecutive split points (in measure mode, exactly one measure).
    for (c, s) in points.iter().enumerate() {
        let v: Vec<u32> = s.iter().copied().collect();
        for w in v.windows(2) {
            if let Some(m) = measure {
                if (w[1] - w[0]) as usize != m.frames {
                    continue;
                }
            }
            edges.push(Edge {
                from: node_of(c as u32, w[0]).unwrap_or(0),
                to: node_of(c as u32, w[1]).unwrap_or(0),
                transition: None,
                clip: c as u32,
                tail: w[0]..w[1],
                align: Floor::IDENTITY,
                frames: w[1] - w[0],
                annotations: Annotations::default(),
            });
        }
    }
    for (ti, t) in found.transitions.iter().enumerate() {
        let (from, to, tail) = match measure {
            // Blend, then the rest of the destination's measure: the edge is one measure long.
            Some(m) => {
                let b = t.to_frame + 1 - k;
                (
                    t.from_frame,
                    b + m.frames as u32,
                    t.to_frame + 1..b + m.frames as u32,
                )
            }
            None => (t.from_frame, t.to_frame + 1, t.to_frame + 1..t.to_frame + 1),
        };
        let (Some(from), Some(to)) = (node_of(t.from_clip, from), node_of(t.to_clip, to)) else {
            return Err(CoreError::InvalidArgument(format!(
                "internal: transition {ti} does not join two split points"
            )));
        };
        edges.push(Edge {
            from,
            to,
            transition: Some(ti as u32),
            clip: t.to_clip,
            frames: k + (tail.end - tail.start),
            tail,
            align: t.align,
            annotations: Annotations::default(),
        });
    }
    // Largest strongly connected component, by the frames its edges play.
    let mut g: DiGraph<(), u32> = DiGraph::with_capacity(nodes.len(), edges.len());
    for _ in &nodes {
        g.add_node(());
    }
    for e in &edges {
        g.add_edge(
            NodeIndex::new(e.from as usize),
            NodeIndex::new(e.to as usize),
            e.frames,
        );
    }
    let sccs = petgraph::algo::tarjan_scc(&g);
    let mut comp = vec![usize::MAX; nodes.len()];
    for (ci, scc) in sccs.iter().enumerate() {
        for n in scc {
            comp[n.index()] = ci;
        }
    }
    let mut weight = vec![0u64; sccs.len()];
    for e in &edges {
        let (a, b) = (comp[e.from as usize], comp[e.to as usize]);
        if a == b {
            weight[a] += u64::from(e.frames);
        }
    }
    let best = (0..sccs.len()).max_by_key(|&c| (weight[c], std::cmp::Reverse(c)));
    let keep_node: Vec<bool> = match best {
        Some(b) if weight[b] > 0 => comp.iter().map(|&c| c == b).collect(),
        _ => vec![false; nodes.len()],
    };
    let mut renumber = vec![u32::MAX; nodes.len()];
    let mut kept_nodes = Vec::new();
    for (i, n) in nodes.iter().enumerate() {
        if keep_node[i] {
            renumber[i] = kept_nodes.len() as u32;
            kept_nodes.push(*n);
        }
    }
    let mut kept_trans = Vec::new();
    let mut trans_renumber = vec![u32::MAX; found.transitions.len()];
    let mut kept_edges: Vec<Edge> = Vec::new();
    for e in &edges {
        if keep_node[e.from as usize] && keep_node[e.to as usize] {
            let mut e = e.clone();
            e.from = renumber[e.from as usize];
            e.to = renumber[e.to as usize];
            if let Some(t) = e.transition {
                trans_renumber[t as usize] = kept_trans.len() as u32;
                kept_trans.push(found.transitions[t as usize]);
                e.transition = Some(trans_renumber[t as usize]);
            }
            kept_edges.push(e);
        }
    }
    kept_edges.sort_by_key(|e| (e.from, e.transition.is_some(), e.to, e.transition));
    if kept_edges.is_empty() {
        return Err(CoreError::InvalidArgument(format!(
            "no cycle survives: {} transitions under the threshold {:.6} leave no strongly \
             connected part; raise the threshold or add clips",
            found.transitions.len(),
            found.threshold
        )));
    }
    // A database frame is played if a kept edge plays it: in a clip piece, a transition's
    // tail, or either side of a blend.
    let mut played: Vec<Vec<bool>> = clips.iter().map(|c| vec![false; c.num_frames()]).collect();
    for e in &kept_edges {
        played[e.clip as usize][e.tail.start as usize..e.tail.end as usize].fill(true);
        if let Some(t) = e.transition {
            let t = &kept_trans[t as usize];
            let (a, b) = (t.from_frame as usize, (t.to_frame + 1 - k) as usize);
            played[t.from_clip as usize][a..a + k as usize].fill(true);
            played[t.to_clip as usize][b..b + k as usize].fill(true);
        }
    }
    let unplayed: usize = played.iter().flatten().filter(|p| !**p).count();
    let info = BuildInfo {
        window: params.window,
        band: params.band,
        weights: params.weights.clone(),
        threshold_rule: params.threshold,
        threshold: found.threshold,
        measure_frames: measure.map(|m| m.frames),
        measure_beats: measure.and_then(|m| m.beats),
        pairs: found.pairs,
        candidates: found.candidates,
        transitions_before: found.transitions.len(),
        pruned: Pruned {
            nodes: nodes.len() - kept_nodes.len(),
            edges: edges.len() - kept_edges.len(),
            transitions: found.transitions.len() - kept_trans.len(),
            frames: unplayed,
        },
    };
    Ok(MotionGraph::from_parts(
        skeleton, frame_time, clips, kept_nodes, kept_edges, kept_trans, info,
    ))
}
