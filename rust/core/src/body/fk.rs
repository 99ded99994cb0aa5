//! Forward kinematics, batched over frames (rayon) in `f32` with glam.
//!
//! `q_w[j] = q_w[p] * q_j`, `p_w[j] = p_w[p] + q_w[p] * t_j`, End Site `p = p_w[p] + q_w[p] * o`.

use glam::{Quat, Vec3, Vec3A};
use rayon::prelude::*;

use crate::body::motion::{FRAMES_PER_TASK, Motion};
use crate::body::rotation::{half_angle_sin_cos, quat_from_half_sin_cos};
use crate::body::skeleton::{Axis, Skeleton};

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

/// Per-joint data hoisted out of the frame loop (fixed-size, so the loop stays branch-light).
struct JointPlan {
    parent: Option<usize>,
    offset: Vec3A,
    positions: [(usize, usize); 3],
    num_positions: usize,
    axes: [Axis; 3],
    rotation_channels: [usize; 3],
    num_rotations: usize,
}

fn plans(skeleton: &Skeleton) -> Vec<JointPlan> {
    skeleton
        .joints
        .iter()
        .map(|j| {
            let mut p = JointPlan {
                parent: j.parent,
                offset: Vec3A::from(j.offset.as_vec3()),
                positions: [(0, 0); 3],
                num_positions: 0,
                axes: [Axis::X; 3],
                rotation_channels: [0; 3],
                num_rotations: 0,
            };
            // The parser rejects duplicate channels, so there are at most 3 of each kind.
            for (a, ci) in j.position_channels().take(3) {
                p.positions[p.num_positions] = (a.index(), ci);
                p.num_positions += 1;
            }
            for (a, ci) in j.rotation_channels().take(3) {
                p.axes[p.num_rotations] = a;
                p.rotation_channels[p.num_rotations] = ci;
                p.num_rotations += 1;
            }
            p
        })
        .collect()
}

/// FK straight from channel values: Euler to quaternion and composition fused in one pass.
///
/// Set `want_rotations` to also return world rotations (otherwise `rotations` is empty).
#[must_use]
pub fn forward_kinematics(motion: &Motion, want_rotations: bool) -> Pose {
    let sk = &motion.skeleton;
    let (jn, en, frames) = (sk.num_joints(), sk.end_sites.len(), motion.num_frames());
    let plan = plans(sk);
    let ends: Vec<(usize, Vec3A)> = sk
        .end_sites
        .iter()
        .map(|e| (e.parent, Vec3A::from(e.offset.as_vec3())))
        .collect();
    if jn == 0 || frames == 0 {
        return Pose::default();
    }
    // Joints, then End Sites, then (optionally) rotations, per frame, in one buffer per task:
    // one indexed parallel loop, split into the three outputs afterwards.
    let stride = jn + en;
    let mut points = vec![Vec3::ZERO; frames * stride];
    let mut rotations = vec![Quat::IDENTITY; if want_rotations { frames * jn } else { 0 }];
    let rot_stride = if want_rotations { jn } else { 0 };
    let work = |task: usize, pts: &mut [Vec3], rots: &mut [Quat]| {
        let nc = motion.num_channels();
        let (mut sin, mut cos) = (vec![0.0f64; nc], vec![0.0f64; nc]);
        let mut gq = vec![Quat::IDENTITY; jn];
        let mut gp = vec![Vec3A::ZERO; jn];
        for k in 0..pts.len() / stride {
            let ch = motion.frame(task * FRAMES_PER_TASK + k);
            half_angle_sin_cos(ch, &mut sin, &mut cos);
            for (j, p) in plan.iter().enumerate() {
                let mut t = p.offset;
                for &(axis, ci) in &p.positions[..p.num_positions] {
                    t[axis] = ch[ci] as f32;
                }
                let q = quat_from_half_sin_cos(
                    &p.axes[..p.num_rotations],
                    &p.rotation_channels[..p.num_rotations],
                    &sin,
                    &cos,
                );
                if let Some(par) = p.parent {
                    gp[j] = gp[par] + gq[par] * t;
                    gq[j] = gq[par] * q;
                } else {
                    gp[j] = t;
                    gq[j] = q;
                }
            }
            let out = &mut pts[k * stride..(k + 1) * stride];
            for (dst, src) in out[..jn].iter_mut().zip(&gp) {
                *dst = Vec3::from(*src);
            }
            for (dst, &(par, off)) in out[jn..].iter_mut().zip(&ends) {
                *dst = Vec3::from(gp[par] + gq[par] * off);
            }
            if rot_stride > 0 {
                rots[k * jn..(k + 1) * jn].copy_from_slice(&gq);
            }
        }
    };
    if want_rotations {
        points
            .par_chunks_mut(stride * FRAMES_PER_TASK)
            .zip(rotations.par_chunks_mut(jn * FRAMES_PER_TASK))
            .enumerate()
            .for_each(|(task, (pts, rots))| work(task, pts, rots));
    } else {
        points
            .par_chunks_mut(stride * FRAMES_PER_TASK)
            .enumerate()
            .for_each(|(task, pts)| work(task, pts, &mut []));
    }
    let (positions, end_sites) = if en == 0 {
        (points, Vec::new())
    } else {
        let mut pos = Vec::with_capacity(frames * jn);
        let mut end = Vec::with_capacity(frames * en);
        for f in points.chunks_exact(stride) {
            pos.extend_from_slice(&f[..jn]);
            end.extend_from_slice(&f[jn..]);
        }
        (pos, end)
    };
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
            let end = base + pos.len();
            let mut gp = Vec::new();
            fk_local_into(
                parents,
                &rotations[base..end],
                &translations[base..end],
                pos,
                rot,
                &mut gp,
            );
        });
    (pos, rot)
}

/// [`forward_kinematics_local`] on the calling thread, into `pos` and `rot` (as long as
/// `rotations`), with `scratch` for one frame's positions: for a caller that already runs
/// in parallel and reuses its buffers (the same arithmetic, so the same bits).
pub fn fk_local_into(
    parents: &[Option<usize>],
    rotations: &[Quat],
    translations: &[Vec3],
    pos: &mut [Vec3],
    rot: &mut [Quat],
    scratch: &mut Vec<Vec3A>,
) {
    let jn = parents.len();
    if jn == 0 {
        return;
    }
    scratch.resize(jn, Vec3A::ZERO);
    let gp = &mut scratch[..];
    for k in 0..pos.len().min(rot.len()) / jn {
        let off = k * jn;
        let (lr, lt) = (&rotations[off..off + jn], &translations[off..off + jn]);
        let gq = &mut rot[off..off + jn];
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
        for (dst, src) in pos[off..off + jn].iter_mut().zip(gp.iter()) {
            *dst = Vec3::from(*src);
        }
    }
}

/// FK of one frame from local rotations and translations, without any threading (the
/// engine's per-tick pose).
#[must_use]
pub fn forward_kinematics_frame(
    skeleton: &Skeleton,
    rotations: &[Quat],
    translations: &[Vec3],
) -> (Vec<Vec3>, Vec<Quat>) {
    let jn = skeleton
        .num_joints()
        .min(rotations.len())
        .min(translations.len());
    let mut pos = vec![Vec3::ZERO; jn];
    let mut rot = vec![Quat::IDENTITY; jn];
    for (j, joint) in skeleton.joints.iter().take(jn).enumerate() {
        if let Some(p) = joint.parent {
            pos[j] = pos[p] + rot[p] * translations[j];
            rot[j] = rot[p] * rotations[j];
        } else {
            pos[j] = translations[j];
            rot[j] = rotations[j];
        }
    }
    (pos, rot)
}

/// The inverse of FK for one frame: local rotations `conj(R_parent) R_j` and translations
/// `conj(R_parent) (p_j - p_parent)` from global positions and rotations (a root keeps its
/// global ones). `parents[j]` comes before `j`. Computed in f64, so a round trip through
/// [`forward_kinematics_frame`] is exact to f32 rounding.
#[must_use]
pub fn global_to_local(
    parents: &[Option<usize>],
    positions: &[Vec3],
    rotations: &[Quat],
) -> (Vec<Quat>, Vec<Vec3>) {
    let n = parents.len().min(positions.len()).min(rotations.len());
    let mut rot = Vec::with_capacity(n);
    let mut pos = Vec::with_capacity(n);
    for j in 0..n {
        let (r, p) = (rotations[j].as_dquat(), positions[j].as_dvec3());
        match parents[j] {
            Some(q) if q < j => {
                let inv = rotations[q].as_dquat().conjugate();
                rot.push((inv * r).as_quat());
                pos.push((inv * (p - positions[q].as_dvec3())).as_vec3());
            }
            _ => {
                rot.push(rotations[j]);
                pos.push(positions[j]);
            }
        }
    }
    (rot, pos)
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
