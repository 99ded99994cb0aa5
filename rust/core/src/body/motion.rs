//! A motion: a skeleton, a frame time and the channel values of every frame.
//!
//! Channel values are the source of truth (degrees and file units, `f64`), so a file loads and
//! saves back exactly; rotations, translations and positions are derived from them.

use std::collections::HashMap;

use glam::{DQuat, DVec3, Quat};
use rayon::prelude::*;

use crate::body::rotation::{
    channels_from_dquat, dquat_from_channels, half_angle_sin_cos, quat_from_half_sin_cos,
};
use crate::body::skeleton::{Axis, Channel, Skeleton};
use crate::error::CoreError;

/// A joint's rotation channels: axis and channel index, in channel order.
type RotationChannels = Vec<(Axis, usize)>;

/// Each joint's channels, hoisted out of frame loops: turns one frame of local rotations and
/// translations into that skeleton's channel values (what `from_local` and the streaming BVH
/// writer share).
#[derive(Debug)]
pub(crate) struct ChannelLayout {
    joints: Vec<JointChannels>,
}

/// One joint's rotation channels, their axes, and its position channels.
#[derive(Debug)]
struct JointChannels {
    rotation: RotationChannels,
    axes: Vec<Axis>,
    position: Vec<(Axis, usize)>,
}

impl ChannelLayout {
    pub(crate) fn new(skeleton: &Skeleton) -> Self {
        let joints = skeleton
            .joints
            .iter()
            .map(|jt| {
                let rotation: RotationChannels = jt.rotation_channels().collect();
                JointChannels {
                    axes: rotation.iter().map(|r| r.0).collect(),
                    rotation,
                    position: jt.position_channels().collect(),
                }
            })
            .collect();
        ChannelLayout { joints }
    }

    /// One frame: `out` receives the channel values; Euler angles are unwrapped against
    /// `prev` (the previous frame's values) so curves stay continuous; translations fill the
    /// position channels (other components keep OFFSET).
    pub(crate) fn frame(
        &self,
        rotations: &[DQuat],
        translations: &[DVec3],
        prev: &[f64],
        out: &mut [f64],
    ) {
        let (mut reference, mut ang) = ([0.0; 3], [0.0; 3]);
        for (j, jc) in self.joints.iter().enumerate() {
            let (rc, axes) = (&jc.rotation, &jc.axes);
            for &(axis, ci) in &jc.position {
                out[ci] = translations[j][axis.index()];
            }
            for (r, &(_, ci)) in reference.iter_mut().zip(rc) {
                *r = prev[ci];
            }
            channels_from_dquat(axes, rotations[j], &reference[..rc.len()], &mut ang);
            for (n, &(_, ci)) in rc.iter().enumerate() {
                out[ci] = ang[n];
            }
        }
    }
}

/// Frames per rayon task: big enough to amortise scheduling, small enough to balance 2+ cores.
pub(crate) const FRAMES_PER_TASK: usize = 64;

/// Seconds per frame a motion may have, inclusive: 2000 fps (beyond any capture system) to
/// 1 fps. Checked before anything is allocated from a frame time (parsing, resampling, a
/// graph file, a recorder), so a hostile `Frame Time: 1e-9` is an error, not terabytes.
pub const FRAME_TIME_RANGE: (f64, f64) = (1.0 / 2000.0, 1.0);

/// Channel values that vary less than this (degrees or file units) over every take are
/// constant: a dummy joint exported with all-zero or fixed channels.
pub const STATIC_CHANNEL: f64 = 1e-6;

/// The joint that carries the body's translation and facing in `motions` (one skeleton):
/// the root, unless it never moves (no channels, or every channel constant over every take)
/// and has one child joint with position channels; then that child, and so on down. Studio
/// exports often put such a dummy joint at the origin above the hips.
#[must_use]
pub fn carrier_joint(motions: &[&Motion]) -> usize {
    let Some(first) = motions.first() else {
        return 0;
    };
    let joints = &first.skeleton.joints;
    let still = |j: usize| joint_is_still(motions, j);
    let mut j = 0;
    loop {
        let mut children = (0..joints.len()).filter(|&c| joints[c].parent == Some(j));
        let (Some(child), None) = (children.next(), children.next()) else {
            return j;
        };
        if joints[child].position_channels().next().is_none() || !still(j) {
            return j;
        }
        j = child;
    }
}

/// Whether joint `j` never moves in `motions`: no channels, or each constant over every take.
fn joint_is_still(motions: &[&Motion], j: usize) -> bool {
    joint_moves_less(motions, j, STATIC_CHANNEL, STATIC_CHANNEL)
}

/// How far a joint above a named carrier may move (a dummy root that is not quite still): its
/// rotation channels, degrees.
pub const NAMED_STILL_DEGREES: f64 = 0.5;
/// ... and its position channels, meters (graph clips are in meters).
pub const NAMED_STILL_METERS: f64 = 0.005;

/// Whether every channel of joint `j` varies less than `degrees` (rotations) or `units`
/// (positions) over every take.
fn joint_moves_less(motions: &[&Motion], j: usize, degrees: f64, units: f64) -> bool {
    let Some(first) = motions.first() else {
        return true;
    };
    let joint = &first.skeleton.joints[j];
    joint.channels.is_empty()
        || joint.channels.iter().enumerate().all(|(k, kind)| {
            let limit = match kind {
                crate::body::skeleton::Channel::Rotation(_) => degrees,
                crate::body::skeleton::Channel::Position(_) => units,
            };
            let ch = joint.first_channel + k;
            let mut range = (f64::INFINITY, f64::NEG_INFINITY);
            for m in motions {
                let c = m.num_channels();
                for v in m.channels.iter().skip(ch).step_by(c.max(1)) {
                    range = (range.0.min(*v), range.1.max(*v));
                }
            }
            range.1 - range.0 <= limit
        })
}

/// `Ok` when joint `j` of `motions` (meters) can carry the body: it exists and every joint
/// above it stays within [`NAMED_STILL_DEGREES`] and [`NAMED_STILL_METERS`]; else what is
/// wrong.
///
/// # Errors
/// A message naming the joint, or the moving joint above it.
pub fn check_carrier(motions: &[&Motion], j: usize) -> Result<(), String> {
    let Some(first) = motions.first() else {
        return Ok(());
    };
    let joints = &first.skeleton.joints;
    if j >= joints.len() {
        return Err(format!(
            "joint {j} cannot carry the body: the skeleton has {} joints",
            joints.len()
        ));
    }
    let mut up = joints[j].parent;
    while let Some(p) = up {
        if !joint_moves_less(motions, p, NAMED_STILL_DEGREES, NAMED_STILL_METERS) {
            return Err(format!(
                "'{}' cannot carry the body: '{}' above it moves",
                joints[j].name, joints[p].name
            ));
        }
        up = joints[p].parent;
    }
    Ok(())
}

/// `Ok` for a frame time inside [`FRAME_TIME_RANGE`], else what is wrong with it.
///
/// # Errors
/// A message naming the value and the range.
pub fn check_frame_time(frame_time: f64) -> Result<(), String> {
    let (lo, hi) = FRAME_TIME_RANGE;
    if frame_time.is_finite() && (lo..=hi).contains(&frame_time) {
        Ok(())
    } else {
        Err(format!(
            "a frame time of {frame_time} s ({} fps) is outside {lo} to {hi} s (2000 to 1 fps)",
            1.0 / frame_time
        ))
    }
}

/// A clip of motion-capture data.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The skeleton, with each joint's channel layout.
    pub skeleton: Skeleton,
    /// Seconds between frames, exactly as the file says (never rounded to an integer fps).
    pub frame_time: f64,
    channels: crate::store::Shared<f64>,
}

impl Motion {
    /// A motion from its parts.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if the value count is not a multiple of the channel
    /// count, a value is not finite, or `frame_time` is outside [`FRAME_TIME_RANGE`].
    pub fn new(skeleton: Skeleton, frame_time: f64, channels: Vec<f64>) -> Result<Self, CoreError> {
        Motion::from_shared(skeleton, frame_time, channels.into())
    }

    /// [`Motion::new`] for values that may be a view of a mapped graph file (checked the
    /// same way, without copying them).
    ///
    /// # Errors
    /// See [`Motion::new`].
    pub fn from_shared(
        skeleton: Skeleton,
        frame_time: f64,
        channels: crate::store::Shared<f64>,
    ) -> Result<Self, CoreError> {
        let c = skeleton.num_channels();
        check_frame_time(frame_time).map_err(CoreError::InvalidArgument)?;
        if (c == 0 && !channels.is_empty()) || (c > 0 && channels.len() % c != 0) {
            return Err(CoreError::InvalidArgument(format!(
                "{} channel values is not a whole number of frames of {c} channels",
                channels.len()
            )));
        }
        if let Some(k) = crate::store::first_where(&channels, |v| !v.is_finite()) {
            return Err(CoreError::InvalidArgument(format!(
                "channel value {k} is not finite ({})",
                channels[k]
            )));
        }
        Ok(Motion {
            skeleton,
            frame_time,
            channels,
        })
    }

    /// A motion with `frames` copies of the rest pose (OFFSETs, all rotations zero).
    #[must_use]
    pub fn rest(skeleton: Skeleton, frame_time: f64, frames: usize) -> Self {
        let mut frame = vec![0.0; skeleton.num_channels()];
        for j in &skeleton.joints {
            for (axis, ci) in j.position_channels() {
                frame[ci] = j.offset[axis.index()];
            }
        }
        Motion {
            skeleton,
            frame_time,
            channels: frame.repeat(frames).into(),
        }
    }

    /// Number of frames.
    #[must_use]
    pub fn num_frames(&self) -> usize {
        let c = self.skeleton.num_channels();
        self.channels.len().checked_div(c).unwrap_or(0)
    }

    /// Channels per frame.
    #[must_use]
    pub fn num_channels(&self) -> usize {
        self.skeleton.num_channels()
    }

    /// All channel values, frame-major `(frames, channels)`.
    #[must_use]
    pub fn channels(&self) -> &[f64] {
        &self.channels
    }

    /// The channel values of one frame.
    #[must_use]
    pub fn frame(&self, f: usize) -> &[f64] {
        let c = self.num_channels();
        &self.channels[f * c..(f + 1) * c]
    }

    /// Duration in seconds from the first to the last frame.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.num_frames().saturating_sub(1) as f64 * self.frame_time
    }

    /// Local joint rotations, `(frames, joints)` in `f32`.
    #[must_use]
    pub fn local_rotations(&self) -> Vec<Quat> {
        let j = self.skeleton.num_joints();
        let mut out = vec![Quat::IDENTITY; self.num_frames() * j];
        let plans: Vec<(Vec<_>, Vec<usize>)> = self
            .skeleton
            .joints
            .iter()
            .map(|jt| {
                let rc: Vec<_> = jt.rotation_channels().collect();
                (
                    rc.iter().map(|r| r.0).collect(),
                    rc.iter().map(|r| r.1).collect(),
                )
            })
            .collect();
        if j == 0 {
            return out;
        }
        let nc = self.num_channels();
        out.par_chunks_mut(j * FRAMES_PER_TASK)
            .enumerate()
            .for_each(|(task, chunk)| {
                let (mut sin, mut cos) = (vec![0.0f64; nc], vec![0.0f64; nc]);
                for (k, frame_out) in chunk.chunks_mut(j).enumerate() {
                    half_angle_sin_cos(self.frame(task * FRAMES_PER_TASK + k), &mut sin, &mut cos);
                    for (q, (axes, idx)) in frame_out.iter_mut().zip(&plans) {
                        *q = quat_from_half_sin_cos(axes, idx, &sin, &cos);
                    }
                }
            });
        out
    }

    /// Local joint translations (OFFSET with position channels replacing components),
    /// `(frames, joints)`, in `f64`.
    #[must_use]
    pub fn local_translations(&self) -> Vec<DVec3> {
        let jn = self.skeleton.num_joints();
        let mut out = Vec::with_capacity(self.num_frames() * jn);
        for f in 0..self.num_frames() {
            let ch = self.frame(f);
            for jt in &self.skeleton.joints {
                let mut t = jt.offset;
                for (axis, ci) in jt.position_channels() {
                    t[axis.index()] = ch[ci];
                }
                out.push(t);
            }
        }
        out
    }

    /// Local rotations in `f64`, `(frames, joints)`.
    #[must_use]
    pub fn local_drotations(&self) -> Vec<DQuat> {
        let mut out = Vec::with_capacity(self.num_frames() * self.skeleton.num_joints());
        let mut deg = [0.0; 3];
        for f in 0..self.num_frames() {
            let ch = self.frame(f);
            for jt in &self.skeleton.joints {
                let mut axes = [Axis::X; 3];
                let mut n = 0;
                for (a, ci) in jt.rotation_channels() {
                    axes[n] = a;
                    deg[n] = ch[ci];
                    n += 1;
                }
                out.push(dquat_from_channels(&axes[..n], &deg[..n]));
            }
        }
        out
    }

    /// The same motion with lengths multiplied by `factor` (OFFSETs and position channels).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if `factor` is not positive and finite.
    pub fn scaled(&self, factor: f64) -> Result<Motion, CoreError> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(CoreError::InvalidArgument(format!(
                "scale factor must be positive and finite, got {factor}"
            )));
        }
        let mut m = self.clone();
        m.skeleton.scale(factor);
        let c = m.num_channels();
        let pos: Vec<usize> = m
            .skeleton
            .joints
            .iter()
            .flat_map(|j| j.position_channels().map(|(_, ci)| ci).collect::<Vec<_>>())
            .collect();
        if c > 0 {
            for frame in m.channels.make_mut().chunks_mut(c) {
                for &ci in &pos {
                    frame[ci] *= factor;
                }
            }
        }
        Ok(m)
    }

    /// Frames `start..end` as a new motion.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if the range is empty or out of bounds.
    pub fn slice(&self, start: usize, end: usize) -> Result<Motion, CoreError> {
        if start >= end || end > self.num_frames() {
            return Err(CoreError::InvalidArgument(format!(
                "frame range {start}..{end} is empty or outside 0..{}",
                self.num_frames()
            )));
        }
        let c = self.num_channels();
        Ok(Motion {
            skeleton: self.skeleton.clone(),
            frame_time: self.frame_time,
            channels: self.channels[start * c..end * c].to_vec().into(),
        })
    }

    /// A motion from local rotations and translations `(frames, joints)`, written into this
    /// skeleton's channel layout. Euler angles are unwrapped frame to frame so curves stay
    /// continuous; translations fill the position channels (other components keep OFFSET).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on mismatched lengths or a bad frame time.
    pub fn from_local(
        skeleton: Skeleton,
        frame_time: f64,
        rotations: &[DQuat],
        translations: &[DVec3],
    ) -> Result<Motion, CoreError> {
        let jn = skeleton.num_joints();
        if rotations.len() != translations.len() || (jn > 0 && rotations.len() % jn != 0) {
            return Err(CoreError::InvalidArgument(format!(
                "{} rotations and {} translations do not make whole frames of {jn} joints",
                rotations.len(),
                translations.len()
            )));
        }
        let frames = rotations.len().checked_div(jn).unwrap_or(0);
        let c = skeleton.num_channels();
        let mut channels = vec![0.0; frames * c];
        let mut prev = vec![0.0; c];
        let layout = ChannelLayout::new(&skeleton);
        for f in 0..frames {
            let out = &mut channels[f * c..(f + 1) * c];
            let k = f * jn..(f + 1) * jn;
            layout.frame(&rotations[k.clone()], &translations[k], &prev, out);
            prev.copy_from_slice(out);
        }
        Motion::new(skeleton, frame_time, channels)
    }

    /// The motion resampled to `frame_time`: rotations slerped (3-axis joints) or their
    /// angles interpolated (1- and 2-axis joints, which stay in their family), positions
    /// interpolated linearly. The duration is kept up to one new frame.
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] if `frame_time` is outside [`FRAME_TIME_RANGE`].
    pub fn resampled(&self, frame_time: f64) -> Result<Motion, CoreError> {
        check_frame_time(frame_time).map_err(CoreError::InvalidArgument)?;
        let n = self.num_frames();
        if n <= 1 || (frame_time - self.frame_time).abs() <= 1e-12 * self.frame_time {
            let mut m = self.clone();
            m.frame_time = frame_time;
            return Ok(m);
        }
        let new_n = (self.duration() / frame_time + 1e-9).floor() as usize + 1;
        let c = self.num_channels();
        let joints = &self.skeleton.joints;
        let mut channels = vec![0.0; new_n * c];
        let mut ang = [0.0; 3];
        // Joints with three rotation axes are slerped; the others keep interpolated angles.
        let three_axis: Vec<[(Axis, usize); 3]> = joints
            .iter()
            .filter_map(|jt| {
                <[(Axis, usize); 3]>::try_from(jt.rotation_channels().collect::<Vec<_>>()).ok()
            })
            .collect();
        for g in 0..new_n {
            let u = (g as f64 * frame_time / self.frame_time).min((n - 1) as f64);
            let i0 = (u.floor() as usize).min(n - 2);
            let a = u - i0 as f64;
            let (f0, f1) = (self.frame(i0), self.frame(i0 + 1));
            let out = &mut channels[g * c..(g + 1) * c];
            for k in 0..c {
                out[k] = f0[k] + a * (f1[k] - f0[k]);
            }
            for rc in &three_axis {
                let axes = [rc[0].0, rc[1].0, rc[2].0];
                let d0 = [f0[rc[0].1], f0[rc[1].1], f0[rc[2].1]];
                let d1 = [f1[rc[0].1], f1[rc[1].1], f1[rc[2].1]];
                let q0 = dquat_from_channels(&axes, &d0);
                let mut q1 = dquat_from_channels(&axes, &d1);
                if q0.dot(q1) < 0.0 {
                    q1 = -q1;
                }
                let q = q0.slerp(q1, a);
                let reference = [out[rc[0].1], out[rc[1].1], out[rc[2].1]];
                channels_from_dquat(&axes, q, &reference, &mut ang);
                for (m, (_, ci)) in rc.iter().enumerate() {
                    out[*ci] = ang[m];
                }
            }
        }
        Motion::new(self.skeleton.clone(), frame_time, channels)
    }

    /// This motion on `reference`'s skeleton: joints reordered and renamed to the reference,
    /// rotations rewritten in the reference's channel orders, this clip's own bone lengths kept.
    ///
    /// # Errors
    /// [`CoreError::SkeletonMismatch`] if the hierarchies differ (see [`Skeleton::match_to`]),
    /// or a joint moves with position channels that the reference joint does not have.
    pub fn conformed(
        &self,
        reference: &Skeleton,
        rename: &HashMap<String, String>,
    ) -> Result<Motion, CoreError> {
        let map = self.skeleton.match_to(reference, rename)?;
        let mut skeleton = reference.clone();
        for (rj, &i) in skeleton.joints.iter_mut().zip(&map) {
            rj.offset = self.skeleton.joints[i].offset;
        }
        // End Sites follow their parents; keep this clip's own.
        let mut inverse = vec![0; map.len()];
        for (r, &i) in map.iter().enumerate() {
            inverse[i] = r;
        }
        skeleton.end_sites = self
            .skeleton
            .end_sites
            .iter()
            .map(|e| crate::EndSite {
                parent: inverse[e.parent],
                offset: e.offset,
            })
            .collect();
        skeleton.end_sites.sort_by_key(|e| e.parent);
        let jn = map.len();
        let (rot, trans) = (self.local_drotations(), self.local_translations());
        let frames = self.num_frames();
        for (r, &i) in map.iter().enumerate() {
            let src = &self.skeleton.joints[i];
            let has_pos = reference.joints[r]
                .channels
                .iter()
                .any(|c| matches!(c, Channel::Position(_)));
            let moves = src.position_channels().any(|(axis, ci)| {
                (0..frames).any(|f| (self.frame(f)[ci] - src.offset[axis.index()]).abs() > 1e-9)
            });
            if moves && !has_pos {
                return Err(CoreError::SkeletonMismatch(format!(
                    "joint '{}' has moving position channels but the reference skeleton's \
                     joint has none",
                    reference.joints[r].name
                )));
            }
        }
        let mut new_rot = Vec::with_capacity(frames * jn);
        let mut new_trans = Vec::with_capacity(frames * jn);
        let src_jn = self.skeleton.num_joints();
        for f in 0..frames {
            for &i in &map {
                new_rot.push(rot[f * src_jn + i]);
                new_trans.push(trans[f * src_jn + i]);
            }
        }
        Motion::from_local(skeleton, self.frame_time, &new_rot, &new_trans)
    }
}
