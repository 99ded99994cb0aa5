//! Playing a graph: the pose of any frame of an edge, and the motion of a walk.

use glam::{Quat, Vec3};

use super::{
    Floor, LocalPose, MotionGraph, TransitionMethod, blend_hemisphere_refs, blend_hemispheres,
    blend_rotation, blend_weight, inertial_offset,
};
use crate::body::motion::Motion;
use crate::error::CoreError;
use crate::graph::locker::{FootLock, FootLocker};

/// Buffers an edge's frames are written into (see [`MotionGraph::edge_frames_into`]).
#[derive(Debug, Default)]
pub(super) struct EdgeFrames {
    /// `(frames + 1) * joints` local rotations.
    pub rotations: Vec<Quat>,
    /// `(frames + 1) * joints` local translations.
    pub translations: Vec<Vec3>,
    /// A blend's hemispheres, joint-major.
    refs: Vec<Quat>,
    /// The destination's frame moved by the alignment.
    moved_r: Vec<Quat>,
    moved_t: Vec<Vec3>,
}

impl MotionGraph {
    /// The local pose of frame `p` of edge `e`, in the edge's coordinates.
    ///
    /// # Panics
    /// If `e` or `p` is out of range.
    #[must_use]
    pub fn edge_pose(&self, e: usize, p: usize) -> LocalPose {
        let edge = &self.edges[e];
        let k = self.info.window;
        let blend_len = if edge.transition.is_some() { k } else { 0 };
        if p < blend_len && self.info.transition == TransitionMethod::Inertialize {
            self.inertialized(edge.transition.unwrap_or(0) as usize, p)
        } else if p < blend_len {
            let t = edge.transition.unwrap_or(0) as usize;
            self.blended(t, p, |j| blend_hemispheres(p, k, self.blend_pair(t, j)))
        } else {
            let f = edge.tail.start as usize + (p - blend_len);
            let mut pose = self.clip_pose(edge.clip, f);
            self.carrier().transform(&mut pose, &edge.align);
            pose
        }
    }

    /// Frame `f` of clip `clip`, as stored (the clip's coordinates).
    fn clip_pose(&self, clip: u32, f: usize) -> LocalPose {
        let c = &self.clips[clip as usize];
        let jn = self.skeleton.num_joints();
        LocalPose {
            rotations: c.rotations[f * jn..(f + 1) * jn].to_vec(),
            translations: c.translations[f * jn..(f + 1) * jn].to_vec(),
        }
    }

    /// Frame `i` of transition `t`'s blend window for joint `j`: the source's rotation and
    /// the destination's (the carrier's turned by the alignment), what
    /// [`blend_hemispheres`] follows.
    fn blend_pair(&self, t: usize, j: usize) -> impl Fn(usize) -> (Quat, Quat) + '_ {
        let t = &self.transitions[t];
        let k = self.info.window;
        let jn = self.skeleton.num_joints();
        let carrier = self.carrier();
        let (ca, cb) = (
            &self.clips[t.from_clip as usize],
            &self.clips[t.to_clip as usize],
        );
        let (fa, fb) = (t.from_frame as usize, t.to_frame as usize + 1 - k);
        let turn = carrier.turn(&t.align);
        move |i| {
            let qb = cb.rotations[(fb + i) * jn + j];
            let qb = if j == carrier.joint { turn * qb } else { qb };
            (ca.rotations[(fa + i) * jn + j], qb)
        }
    }

    /// Frame `p` of transition `t` blended, `reference(j)` giving joint `j`'s hemisphere
    /// ([`blend_hemispheres`]).
    fn blended(&self, t: usize, p: usize, reference: impl Fn(usize) -> Quat) -> LocalPose {
        let t = &self.transitions[t];
        let k = self.info.window;
        let a = self.clip_pose(t.from_clip, t.from_frame as usize + p);
        let mut b = self.clip_pose(t.to_clip, t.to_frame as usize + 1 - k + p);
        self.carrier().transform(&mut b, &t.align);
        // Every joint turns the same way round for the whole blend (see blend_rotation).
        let w = (1.0 - blend_weight(p, k)) as f32;
        LocalPose {
            rotations: a
                .rotations
                .iter()
                .zip(&b.rotations)
                .enumerate()
                .map(|(j, (qa, qb))| blend_rotation(*qa, *qb, reference(j), w))
                .collect(),
            translations: a
                .translations
                .iter()
                .zip(&b.translations)
                .map(|(ta, tb)| ta.lerp(*tb, w))
                .collect(),
        }
    }

    /// Frame `p` of transition `t` inertialized: the destination's frame plus the offset from
    /// the source at the transition (its first two frames give pose and velocity), decaying.
    fn inertialized(&self, t: usize, p: usize) -> LocalPose {
        let t = &self.transitions[t];
        let k = self.info.window;
        let jn = self.skeleton.num_joints();
        let carrier = self.carrier();
        let frame = |clip: u32, f: usize, align: bool| {
            let mut pose = self.clip_pose(clip, f);
            if align {
                carrier.transform(&mut pose, &t.align);
            }
            pose
        };
        let (fa, fb) = (t.from_frame as usize, t.to_frame as usize + 1 - k);
        let (a0, a1) = (
            frame(t.from_clip, fa, false),
            frame(t.from_clip, fa + 1, false),
        );
        let (b0, b1) = (frame(t.to_clip, fb, true), frame(t.to_clip, fb + 1, true));
        let mut out = frame(t.to_clip, fb + p, true);
        let log = |q: Quat| {
            let q = if q.w < 0.0 { -q } else { q };
            q.normalize().to_scaled_axis()
        };
        for j in 0..jn {
            let r0 = log(a0.rotations[j] * b0.rotations[j].conjugate());
            let va = log(a1.rotations[j] * a0.rotations[j].conjugate());
            let vb = log(b1.rotations[j] * b0.rotations[j].conjugate());
            let r = inertial_offset(r0, va - vb, p, k);
            out.rotations[j] = (Quat::from_scaled_axis(r) * out.rotations[j]).normalize();
            let x0 = a0.translations[j] - b0.translations[j];
            let v0 = (a1.translations[j] - a0.translations[j])
                - (b1.translations[j] - b0.translations[j]);
            out.translations[j] += inertial_offset(x0, v0, p, k);
        }
        out
    }

    /// Every frame of edge `e` and then the first frame of what follows it (the end node's
    /// frame), as `(frames + 1) * joints` local rotations and translations, into reused
    /// buffers: the same values as [`MotionGraph::edge_pose`] frame by frame, without a
    /// pose allocated for each (every build annotates hundreds of thousands of frames).
    pub(super) fn edge_frames_into(&self, e: usize, out: &mut EdgeFrames) {
        let edge = &self.edges[e];
        let n = edge.frames as usize;
        let k = self.info.window;
        let jn = self.parents.len();
        let carrier = self.carrier();
        out.rotations.clear();
        out.translations.clear();
        let push_clip = |out: &mut EdgeFrames, clip: u32, f: usize| {
            let c = &self.clips[clip as usize];
            let at = out.rotations.len();
            out.rotations
                .extend_from_slice(&c.rotations[f * jn..(f + 1) * jn]);
            out.translations
                .extend_from_slice(&c.translations[f * jn..(f + 1) * jn]);
            carrier.transform_frame(
                &mut out.rotations[at..],
                &mut out.translations[at..],
                &edge.align,
            );
        };
        let blend = edge
            .transition
            .filter(|_| self.info.transition == TransitionMethod::Blend);
        let blend_len = if edge.transition.is_some() { k } else { 0 };
        for p in 0..n.min(blend_len) {
            if let Some(t) = blend {
                if p == 0 {
                    // A blend's hemispheres for all its frames in one pass per joint: frame
                    // by frame, each costs a walk from the window's middle.
                    out.refs.clear();
                    for j in 0..jn {
                        out.refs
                            .extend(blend_hemisphere_refs(k, self.blend_pair(t as usize, j)));
                    }
                }
                self.blend_into(t as usize, p, out);
            } else {
                let pose = self.edge_pose(e, p);
                out.rotations.extend_from_slice(&pose.rotations);
                out.translations.extend_from_slice(&pose.translations);
            }
        }
        for p in blend_len..n {
            push_clip(out, edge.clip, edge.tail.start as usize + (p - blend_len));
        }
        let node = self.nodes[edge.to as usize];
        let c = &self.clips[node.clip as usize];
        push_clip(
            out,
            node.clip,
            (node.frame as usize).min(c.num_frames().saturating_sub(1)),
        );
    }

    /// Frame `p` of transition `t`'s blend appended to `out`, as [`MotionGraph::blended`]
    /// computes it, with `out.refs[j * k + p]` joint `j`'s hemisphere.
    fn blend_into(&self, t: usize, p: usize, out: &mut EdgeFrames) {
        let tr = &self.transitions[t];
        let k = self.info.window;
        let jn = self.parents.len();
        let (ca, cb) = (
            &self.clips[tr.from_clip as usize],
            &self.clips[tr.to_clip as usize],
        );
        let (fa, fb) = (tr.from_frame as usize + p, tr.to_frame as usize + 1 - k + p);
        let (ra, ta) = (
            &ca.rotations[fa * jn..(fa + 1) * jn],
            &ca.translations[fa * jn..(fa + 1) * jn],
        );
        out.moved_r.clear();
        out.moved_r
            .extend_from_slice(&cb.rotations[fb * jn..(fb + 1) * jn]);
        out.moved_t.clear();
        out.moved_t
            .extend_from_slice(&cb.translations[fb * jn..(fb + 1) * jn]);
        self.carrier()
            .transform_frame(&mut out.moved_r, &mut out.moved_t, &tr.align);
        let w = (1.0 - blend_weight(p, k)) as f32;
        for j in 0..jn {
            out.rotations.push(blend_rotation(
                ra[j],
                out.moved_r[j],
                out.refs[j * k + p],
                w,
            ));
            out.translations.push(ta[j].lerp(out.moved_t[j], w));
        }
    }

    /// The motion of a walk: `edges` played one after the other (each must start where the
    /// previous ends), with the first edge's coordinates placed on the stage by `start`, and
    /// feet held by a [`FootLocker`] in mode `feet` (as the engine plays it).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] on an unknown edge or a walk that is not connected.
    pub fn synthesize(
        &self,
        edges: &[u32],
        start: Floor,
        feet: FootLock,
    ) -> Result<Motion, CoreError> {
        let mut locker = FootLocker::new(feet, self);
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
                self.carrier().transform(&mut pose, &stage);
                if feet != FootLock::Off {
                    let _ = locker.apply(self, e as usize, p, &mut pose);
                }
                rots.extend(pose.rotations.iter().copied().map(Quat::as_dquat));
                trans.extend(pose.translations.iter().map(Vec3::as_dvec3));
            }
            stage = stage.then_after(&edge.align);
        }
        Motion::from_local(self.skeleton.clone(), self.frame_time, &rots, &trans)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_edge_played_whole_is_its_frames_played_one_by_one() {
        let g = crate::sim::tests::graph(None);
        let jn = g.parents.len();
        let mut blended = 0;
        for e in 0..g.edges.len() {
            let mut frames = super::EdgeFrames::default();
            g.edge_frames_into(e, &mut frames);
            let (rots, trans) = (&frames.rotations, &frames.translations);
            for p in 0..g.edges[e].frames as usize {
                let one = g.edge_pose(e, p);
                // Bit for bit: the whole-edge path only computes the same steps once.
                assert_eq!(
                    &rots[p * jn..(p + 1) * jn],
                    &one.rotations[..],
                    "edge {e} frame {p}"
                );
                assert_eq!(&trans[p * jn..(p + 1) * jn], &one.translations[..]);
            }
            blended += usize::from(g.edges[e].transition.is_some());
        }
        assert!(blended >= 4, "the graph blends {blended} edges");
    }
}
