//! Edge annotations: what the modes read of every edge (displacement, speeds, trajectory,
//! energy, extension), computed once at build time.

use glam::{DVec3, Quat, Vec3, Vec3A};
use rayon::prelude::*;

use super::play::EdgeFrames;
use super::{Annotations, MotionGraph};
use crate::body::fk::fk_local_into;
use crate::body::floor::wrap_angle;
use crate::body::skeleton::Skeleton;
use crate::distance::Progress;
use crate::error::CoreError;

pub(super) fn head_and_effectors(sk: &Skeleton) -> (usize, Vec<usize>) {
    use crate::body::joints::{is_effector, is_head};
    let names: Vec<&str> = sk.joints.iter().map(|j| j.name.as_str()).collect();
    let head = names.iter().position(|n| is_head(n)).unwrap_or_else(|| {
        // No joint named head: the highest joint of the rest pose.
        let (rest, _) = crate::body::fk::rest_positions(sk);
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

/// One thread's buffers for annotating edge after edge.
#[derive(Default)]
struct Scratch {
    frames: EdgeFrames,
    pos: Vec<Vec3>,
    rot: Vec<Quat>,
    fk: Vec<Vec3A>,
}

/// What an edge's annotations are a function of: its clip, frames and transition (the clips
/// and the skeleton being the same).
type EdgeKey = (u32, u32, u32, u32, Option<(u32, u32, u32, u32, [u64; 3])>);

impl MotionGraph {
    fn edge_key(&self, e: &super::Edge) -> EdgeKey {
        let t = e.transition.map(|t| {
            let t = &self.transitions[t as usize];
            let a = t.align;
            let bits = [a.theta.to_bits(), a.x0.to_bits(), a.z0.to_bits()];
            (t.from_clip, t.from_frame, t.to_clip, t.to_frame, bits)
        });
        (e.clip, e.tail.start, e.tail.end, e.frames, t)
    }

    /// Annotate every edge; with `reuse`, a graph of the same skeleton, clips (as a prefix)
    /// and transition method, an edge it has is copied rather than computed again.
    pub(crate) fn annotate(
        &mut self,
        progress: &Progress,
        reuse: Option<&MotionGraph>,
    ) -> Result<(), CoreError> {
        let known: std::collections::HashMap<EdgeKey, &Annotations> = reuse
            .map(|g| {
                g.edges
                    .iter()
                    .map(|e| (g.edge_key(e), &e.annotations))
                    .collect()
            })
            .unwrap_or_default();
        let anns: Vec<Annotations> = (0..self.edges.len())
            .into_par_iter()
            .map_init(Scratch::default, |scratch, e| {
                let a = match known.get(&self.edge_key(&self.edges[e])) {
                    Some(a) => (*a).clone(),
                    None => self.annotations_of(e, scratch),
                };
                progress.advance(1).map(|()| a)
            })
            .collect::<Result<_, _>>()?;
        for (e, a) in self.edges.iter_mut().zip(anns) {
            e.annotations = a;
        }
        Ok(())
    }

    fn annotations_of(&self, e: usize, scratch: &mut Scratch) -> Annotations {
        let jn = self.parents.len();
        let n = self.edges[e].frames as usize;
        self.edge_frames_into(e, &mut scratch.frames);
        let len = scratch.frames.rotations.len();
        scratch.pos.resize(len, Vec3::ZERO);
        scratch.rot.resize(len, Quat::IDENTITY);
        fk_local_into(
            &self.parents,
            &scratch.frames.rotations,
            &scratch.frames.translations,
            &mut scratch.pos,
            &mut scratch.rot,
            &mut scratch.fk,
        );
        let (pos, grot) = (&scratch.pos, &scratch.rot);
        let dt = self.frame_time;
        // The dancer's root is the joint that carries the translation and facing.
        let carrier = self.carrier().joint;
        let root = |f: usize| pos[f * jn + carrier].as_dvec3();
        let heading = |f: usize| {
            let fwd = grot[f * jn + carrier] * Vec3::Z;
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
                ext += f64::from((pos[f * jn + j] - pos[f * jn + carrier]).length());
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
            trajectory: trajectory.into(),
            energy: joint_speed / (n * jn) as f64,
            extension: ext / (n * self.effectors.len().max(1)) as f64,
        }
    }
}
