//! Forward kinematics, batched over frames (rayon) in `f32` with glam.
//!
//! `q_w[j] = q_w[p] * q_j`, `p_w[j] = p_w[p] + q_w[p] * t_j`, End Site `p = p_w[p] + q_w[p] * o`.

use glam::{Quat, Vec3, Vec3A};
use rayon::prelude::*;

use crate::motion::{FRAMES_PER_TASK, Motion};
use crate::rotation::{half_angle_sin_cos, quat_from_half_sin_cos};
use crate::skeleton::{Axis, Skeleton};

/// Global joint positions and rotations of every frame.
#[derive(Debug, Clone, Default)]
pub struct Pose {
    /// `(frames, joints)` world positions.
    pub positions: Vec<Vec3>,
    /// `(frames, joints)` world rotations.
    pub rotations: Vec<Quat>,
    /// `(frames, end_sites)` world positions of the End Sites.
    pub end_sites: Vec<Vec3>,
}

/// Per-joint data hoisted out of the frame loop.
struct JointPlan {
    parent: Option<usize>,
    offset: Vec3A,
    positions: Vec<(usize, usize)>,
    axes: Vec<Axis>,
    rotation_channels: Vec<usize>,
}

#[allow(clippy::cast_possible_truncation)]
fn plans(skeleton: &Skeleton) -> Vec<JointPlan> {
    skeleton
        .joints
        .iter()
        .map(|j| {
            let rc: Vec<_> = j.rotation_channels().collect();
            JointPlan {
                parent: j.parent,
                offset: Vec3A::from(j.offset.as_vec3()),
                positions: j
                    .position_channels()
                    .map(|(a, ci)| (a.index(), ci))
                    .collect(),
                axes: rc.iter().map(|r| r.0).collect(),
                rotation_channels: rc.iter().map(|r| r.1).collect(),
            }
        })
        .collect()
}

/// FK straight from channel values: Euler to quaternion and composition fused in one pass.
///
/// Set `want_rotations` to also return world rotations (otherwise `rotations` is empty).
#[must_use]
#[allow(clippy::cast_possible_truncation)]
pub fn forward_kinematics(motion: &Motion, want_rotations: bool) -> Pose {
    let sk = &motion.skeleton;
    let (jn, en, frames) = (sk.num_joints(), sk.end_sites.len(), motion.num_frames());
    let plan = plans(sk);
    let ends: Vec<(usize, Vec3A)> = sk
        .end_sites
        .iter()
        .map(|e| (e.parent, Vec3A::from(e.offset.as_vec3())))
        .collect();
    let mut positions = vec![Vec3::ZERO; frames * jn];
    let mut end_sites = vec![Vec3::ZERO; frames * en];
    let mut rotations = if want_rotations {
        vec![Quat::IDENTITY; frames * jn]
    } else {
        Vec::new()
    };
    if jn == 0 || frames == 0 {
        return Pose {
            positions,
            rotations,
            end_sites,
        };
    }
    let tasks = frames.div_ceil(FRAMES_PER_TASK);
    let pos_chunks = positions.chunks_mut(jn * FRAMES_PER_TASK);
    let end_chunks: Vec<&mut [Vec3]> = if en == 0 {
        (0..tasks).map(|_| <&mut [Vec3]>::default()).collect()
    } else {
        end_sites.chunks_mut(en * FRAMES_PER_TASK).collect()
    };
    let rot_chunks: Vec<&mut [Quat]> = if want_rotations {
        rotations.chunks_mut(jn * FRAMES_PER_TASK).collect()
    } else {
        (0..tasks).map(|_| <&mut [Quat]>::default()).collect()
    };
    pos_chunks
        .zip(end_chunks)
        .zip(rot_chunks)
        .enumerate()
        .par_bridge()
        .for_each(|(task, ((pos, ends_out), rot_out))| {
            let mut gq = vec![Quat::IDENTITY; jn];
            let mut gp = vec![Vec3A::ZERO; jn];
            let nc = motion.num_channels();
            let (mut sin, mut cos) = (vec![0.0f64; nc], vec![0.0f64; nc]);
            for k in 0..pos.len() / jn {
                let ch = motion.frame(task * FRAMES_PER_TASK + k);
                half_angle_sin_cos(ch, &mut sin, &mut cos);
                for (j, p) in plan.iter().enumerate() {
                    let mut t = p.offset;
                    for &(axis, ci) in &p.positions {
                        t[axis] = ch[ci] as f32;
                    }
                    let q = quat_from_half_sin_cos(&p.axes, &p.rotation_channels, &sin, &cos);
                    if let Some(par) = p.parent {
                        gp[j] = gp[par] + gq[par] * t;
                        gq[j] = gq[par] * q;
                    } else {
                        gp[j] = t;
                        gq[j] = q;
                    }
                }
                for (dst, src) in pos[k * jn..(k + 1) * jn].iter_mut().zip(&gp) {
                    *dst = Vec3::from(*src);
                }
                if !rot_out.is_empty() {
                    rot_out[k * jn..(k + 1) * jn].copy_from_slice(&gq);
                }
                if en > 0 {
                    for (dst, &(par, off)) in ends_out[k * en..(k + 1) * en].iter_mut().zip(&ends) {
                        *dst = Vec3::from(gp[par] + gq[par] * off);
                    }
                }
            }
        });
    Pose {
        positions,
        rotations,
        end_sites,
    }
}

/// FK from local rotations and translations `(frames, joints)` (already converted).
///
/// `parents[j]` must be smaller than `j` (parent-before-child order). Returns world
/// positions and rotations `(frames, joints)`.
#[must_use]
pub fn forward_kinematics_local(
    parents: &[Option<usize>],
    rotations: &[Quat],
    translations: &[Vec3],
) -> (Vec<Vec3>, Vec<Quat>) {
    let jn = parents.len();
    let mut pos = vec![Vec3::ZERO; rotations.len()];
    let mut rot = vec![Quat::IDENTITY; rotations.len()];
    if jn == 0 {
        return (pos, rot);
    }
    pos.par_chunks_mut(jn * FRAMES_PER_TASK)
        .zip(rot.par_chunks_mut(jn * FRAMES_PER_TASK))
        .enumerate()
        .for_each(|(task, (pos, rot))| {
            let base = task * FRAMES_PER_TASK * jn;
            let mut gp = vec![Vec3A::ZERO; jn];
            for k in 0..pos.len() / jn {
                let off = base + k * jn;
                let (lr, lt) = (&rotations[off..off + jn], &translations[off..off + jn]);
                let gq = &mut rot[k * jn..(k + 1) * jn];
                for j in 0..jn {
                    let t = Vec3A::from(lt[j]);
                    if let Some(p) = parents[j] {
                        gp[j] = gp[p] + gq[p] * t;
                        gq[j] = gq[p] * lr[j];
                    } else {
                        gp[j] = t;
                        gq[j] = lr[j];
                    }
                }
                for (dst, src) in pos[k * jn..(k + 1) * jn].iter_mut().zip(&gp) {
                    *dst = Vec3::from(*src);
                }
            }
        });
    (pos, rot)
}

/// Rest pose: OFFSETs only, no channel applied. Joint positions then End Site positions.
#[must_use]
pub fn rest_positions(skeleton: &Skeleton) -> (Vec<glam::DVec3>, Vec<glam::DVec3>) {
    let mut p = Vec::with_capacity(skeleton.num_joints());
    for j in &skeleton.joints {
        let base = j.parent.map_or(glam::DVec3::ZERO, |q| p[q]);
        p.push(base + j.offset);
    }
    let e = skeleton
        .end_sites
        .iter()
        .map(|e| p[e.parent] + e.offset)
        .collect();
    (p, e)
}
