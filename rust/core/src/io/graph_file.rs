//! The graph file: a versioned, checksummed, self-contained motion graph.
//!
//! Layout (little-endian): `b"DUETGRPH"`, format version `u32`, reserved `u32`, payload length
//! `u64`, CRC-32 of the payload `u32`, then the payload (postcard). The payload carries the
//! skeleton (as a BVH header), every clip's channel values, nodes, edges with their
//! annotations, transitions and build information, so a graph plays without its database.
//!
//! Loading checks everything before building anything: a truncated, corrupt or foreign file,
//! or one from another format version, is an error and never a half-loaded graph. A file that
//! passes the checksum is still checked for sense (every node has an exit, every index and
//! size in range without truncation, every value finite, a frame time in
//! [`crate::motion::FRAME_TIME_RANGE`]), since a graph that plays must never panic the engine.

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::distance::Candidates;
use crate::error::CoreError;
use crate::graph::{
    Annotations, BuildInfo, Edge, Floor, GraphClip, MotionGraph, Node, Pruned, Threshold,
    Transition, TransitionMethod,
};
use crate::motion::Motion;

/// The file's magic bytes.
pub const MAGIC: &[u8; 8] = b"DUETGRPH";
/// The format version this build writes. Version 2 appends [`ExtrasV2`] to the version 1
/// payload, version 3 [`ExtrasV3`] after it, version 4 [`ExtrasV4`], version 5 [`ExtrasV5`];
/// older files still load (with no meter, with blended transitions, with no styles, without
/// the candidates an extension needs).
pub const VERSION: u32 = 5;
/// The oldest format version this build reads.
pub const OLDEST_VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 4 + 8 + 4;

#[derive(Serialize, Deserialize)]
struct FileV1 {
    skeleton_bvh: String,
    frame_time: f64,
    clips: Vec<ClipV1>,
    nodes: Vec<(u32, u32)>,
    edges: Vec<EdgeV1>,
    transitions: Vec<TransitionV1>,
    info: InfoV1,
}

/// What version 2 added, after the version 1 payload.
#[derive(Serialize, Deserialize)]
struct ExtrasV2 {
    measure_beats: Option<u32>,
}

/// What version 3 added, after [`ExtrasV2`].
#[derive(Serialize, Deserialize)]
struct ExtrasV3 {
    /// `TransitionMethod::NAMES` index.
    transition: u8,
    /// The carrier joint the database named.
    carrier: Option<u32>,
}

/// What version 4 added, after [`ExtrasV3`].
#[derive(Serialize, Deserialize)]
struct ExtrasV4 {
    /// Each clip's style tag, in clip order.
    styles: Vec<Option<String>>,
}

/// What version 5 added, after [`ExtrasV4`]: the all-pairs search's findings
/// ([`Candidates::to_bytes`]), for [`MotionGraph::extend`].
#[derive(Serialize, Deserialize)]
struct ExtrasV5 {
    #[serde(with = "serde_bytes")]
    candidates: Option<Vec<u8>>,
    /// The analysis stride the search ran at.
    analysis: u32,
}

#[derive(Serialize, Deserialize)]
struct ClipV1 {
    name: String,
    frames: u64,
    #[serde(with = "serde_bytes")]
    channels: Vec<u8>,
}

#[derive(Serialize, Deserialize)]
struct EdgeV1 {
    from: u32,
    to: u32,
    transition: Option<u32>,
    clip: u32,
    tail: (u32, u32),
    align: (f64, f64, f64),
    frames: u32,
    duration: f64,
    displacement: [f64; 3],
    speed: (f64, f64),
    accel: (f64, f64),
    head_end: [f32; 4],
    #[serde(with = "serde_bytes")]
    trajectory: Vec<u8>,
    energy: f64,
    extension: f64,
}

#[derive(Serialize, Deserialize)]
struct TransitionV1 {
    from: (u32, u32),
    to: (u32, u32),
    distance: f64,
    align: (f64, f64, f64),
}

#[derive(Serialize, Deserialize)]
struct InfoV1 {
    window: u64,
    band: u64,
    weights: Vec<f64>,
    /// 0 absolute, 1 quantile.
    rule_kind: u8,
    rule_value: f64,
    threshold: f64,
    measure_frames: Option<u64>,
    pairs: u64,
    candidates: u64,
    transitions_before: u64,
    pruned: (u64, u64, u64, u64),
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(f32::to_le_bytes).collect()
}

fn floor_tuple(f: Floor) -> (f64, f64, f64) {
    (f.theta, f.x0, f.z0)
}

fn tuple_floor(t: (f64, f64, f64)) -> Floor {
    Floor {
        theta: t.0,
        x0: t.1,
        z0: t.2,
    }
}

/// The graph as the bytes of a graph file.
#[must_use]
#[allow(
    clippy::too_many_lines,
    reason = "one field per line of the file's layout, in order"
)]
pub fn to_bytes(g: &MotionGraph) -> Vec<u8> {
    let skeleton = Motion::rest(g.skeleton.clone(), g.frame_time, 0);
    let file = FileV1 {
        skeleton_bvh: crate::bvh::write(&skeleton),
        frame_time: g.frame_time,
        clips: g
            .clips
            .iter()
            .map(|c| ClipV1 {
                name: c.name.clone(),
                frames: c.num_frames() as u64,
                channels: f64_bytes(c.motion.channels()),
            })
            .collect(),
        nodes: g.nodes.iter().map(|n| (n.clip, n.frame)).collect(),
        edges: g
            .edges
            .iter()
            .map(|e| {
                let a = &e.annotations;
                EdgeV1 {
                    from: e.from,
                    to: e.to,
                    transition: e.transition,
                    clip: e.clip,
                    tail: (e.tail.start, e.tail.end),
                    align: floor_tuple(e.align),
                    frames: e.frames,
                    duration: a.duration,
                    displacement: a.displacement,
                    speed: (a.speed_mean, a.speed_max),
                    accel: (a.accel_mean, a.accel_max),
                    head_end: a.head_end,
                    trajectory: f32_bytes(a.trajectory.iter().flatten().copied()),
                    energy: a.energy,
                    extension: a.extension,
                }
            })
            .collect(),
        transitions: g
            .transitions
            .iter()
            .map(|t| TransitionV1 {
                from: (t.from_clip, t.from_frame),
                to: (t.to_clip, t.to_frame),
                distance: t.distance,
                align: floor_tuple(t.align),
            })
            .collect(),
        info: {
            let i = &g.info;
            let (rule_kind, rule_value) = match i.threshold_rule {
                Threshold::Absolute(v) => (0, v),
                Threshold::Quantile(q) => (1, q),
                Threshold::Coverage(c) => (2, c),
            };
            InfoV1 {
                window: i.window as u64,
                band: i.band as u64,
                weights: i.weights.clone(),
                rule_kind,
                rule_value,
                threshold: i.threshold,
                measure_frames: i.measure_frames.map(|m| m as u64),
                pairs: i.pairs,
                candidates: i.candidates as u64,
                transitions_before: i.transitions_before as u64,
                pruned: (
                    i.pruned.nodes as u64,
                    i.pruned.edges as u64,
                    i.pruned.transitions as u64,
                    i.pruned.frames as u64,
                ),
            }
        },
    };
    let mut payload = postcard::to_allocvec(&file).unwrap_or_default();
    let extras = ExtrasV2 {
        measure_beats: g.info.measure_beats,
    };
    payload.extend(postcard::to_allocvec(&extras).unwrap_or_default());
    let v3 = ExtrasV3 {
        transition: u8::from(g.info.transition == TransitionMethod::Inertialize),
        carrier: g.info.carrier.map(|j| j as u32),
    };
    payload.extend(postcard::to_allocvec(&v3).unwrap_or_default());
    let v4 = ExtrasV4 {
        styles: g.clips.iter().map(|c| c.style.clone()).collect(),
    };
    payload.extend(postcard::to_allocvec(&v4).unwrap_or_default());
    let v5 = ExtrasV5 {
        candidates: g.candidates.as_deref().map(Candidates::to_bytes),
        analysis: g.info.analysis as u32,
    };
    payload.extend(postcard::to_allocvec(&v5).unwrap_or_default());
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Save a graph file atomically (temporary file, then rename).
///
/// # Errors
/// [`CoreError::Io`] if it cannot be written.
pub fn save(g: &MotionGraph, path: &Path) -> Result<(), CoreError> {
    crate::write_atomic(path, &to_bytes(g))
}

/// Load a graph file.
///
/// # Errors
/// [`CoreError::Io`] if it cannot be read, [`CoreError::GraphFile`] if it is not a graph
/// file, was written by another format version, is truncated or corrupt.
pub fn load(path: &Path) -> Result<MotionGraph, CoreError> {
    let bytes = std::fs::read(path).map_err(|e| CoreError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    from_bytes(&bytes, &path.display().to_string())
}

/// A graph from the bytes of a graph file; `name` is used in error messages.
///
/// # Errors
/// See [`load`].
#[allow(
    clippy::too_many_lines,
    reason = "the file's layout checked in order, one version's extras after another"
)]
pub fn from_bytes(bytes: &[u8], name: &str) -> Result<MotionGraph, CoreError> {
    let bad = |message: String| CoreError::GraphFile {
        path: name.to_string(),
        message,
    };
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(bad("not a Duet graph file (no DUETGRPH signature)".into()));
    }
    if bytes.len() < HEADER {
        return Err(bad(format!(
            "truncated: {} bytes, shorter than the {HEADER}-byte header",
            bytes.len()
        )));
    }
    let word =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let version = word(8);
    if !(OLDEST_VERSION..=VERSION).contains(&version) {
        return Err(bad(format!(
            "written in graph format version {version}; this Duet reads versions \
             {OLDEST_VERSION} to {VERSION} (rebuild the graph with `duet build`)"
        )));
    }
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&bytes[16..24]);
    let len = u64::from_le_bytes(len8);
    let have = (bytes.len() - HEADER) as u64;
    if have < len {
        return Err(bad(format!(
            "truncated: the header announces {len} bytes of graph, the file holds {have}"
        )));
    }
    if have > len {
        return Err(bad(format!(
            "{} unexpected bytes after the graph",
            have - len
        )));
    }
    let payload = &bytes[HEADER..];
    if crc32fast::hash(payload) != word(24) {
        return Err(bad(
            "corrupt: the checksum does not match the contents".into()
        ));
    }
    let corrupt = |e: postcard::Error| bad(format!("corrupt contents: {e}"));
    let (file, rest): (FileV1, &[u8]) = postcard::take_from_bytes(payload).map_err(corrupt)?;
    let (extras, rest) = if version >= 2 {
        postcard::take_from_bytes::<ExtrasV2>(rest).map_err(corrupt)?
    } else {
        (
            ExtrasV2 {
                measure_beats: None,
            },
            rest,
        )
    };
    let (v3, rest) = if version >= 3 {
        postcard::take_from_bytes::<ExtrasV3>(rest).map_err(corrupt)?
    } else {
        (
            ExtrasV3 {
                transition: 0,
                carrier: None,
            },
            rest,
        )
    };
    let (v4, rest) = if version >= 4 {
        postcard::take_from_bytes::<ExtrasV4>(rest).map_err(corrupt)?
    } else {
        (
            ExtrasV4 {
                styles: vec![None; file.clips.len()],
            },
            rest,
        )
    };
    let (v5, rest) = if version >= 5 {
        postcard::take_from_bytes::<ExtrasV5>(rest).map_err(corrupt)?
    } else {
        (
            ExtrasV5 {
                candidates: None,
                analysis: 1,
            },
            rest,
        )
    };
    if !rest.is_empty() {
        return Err(bad(format!(
            "corrupt contents: {} bytes left after the graph",
            rest.len()
        )));
    }
    if v4.styles.len() != file.clips.len() {
        return Err(bad(format!(
            "corrupt contents: {} style tags for {} clips",
            v4.styles.len(),
            file.clips.len()
        )));
    }
    let mut graph = build(file, &extras, &v3, v4).map_err(bad)?;
    if v5.analysis == 0 || v5.analysis as usize > graph.info.window {
        return Err(bad(format!(
            "corrupt contents: an analysis stride of {} frames",
            v5.analysis
        )));
    }
    graph.info.analysis = v5.analysis as usize;
    if let Some(c) = v5.candidates {
        let frames = graph.clips.iter().map(GraphClip::num_frames).sum();
        let found = Candidates::from_bytes(&c, frames)
            .map_err(|e| bad(format!("corrupt contents: {e}")))?;
        graph.candidates = Some(std::sync::Arc::new(found));
    }
    Ok(graph)
}

/// `Err` naming the first value of `values` that is not finite.
fn finite(what: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(format!(
            "{what} holds {} (value {k}), not a finite number",
            values[k]
        )),
    }
}

fn finite_floor(what: &str, f: (f64, f64, f64)) -> Result<(), String> {
    finite(what, &[f.0, f.1, f.2])
}

#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn build(f: FileV1, extras: &ExtrasV2, v3: &ExtrasV3, v4: ExtrasV4) -> Result<MotionGraph, String> {
    let transition = match v3.transition {
        0 => TransitionMethod::Blend,
        1 => TransitionMethod::Inertialize,
        other => return Err(format!("unknown transition method {other}")),
    };
    crate::motion::check_frame_time(f.frame_time)?;
    let skeleton_motion = crate::bvh::parse(f.skeleton_bvh.as_bytes(), "skeleton")
        .map_err(|e| format!("bad skeleton: {e}"))?;
    let skeleton = skeleton_motion.skeleton;
    let nc = skeleton.num_channels();
    if f.clips.len() > u32::MAX as usize || f.nodes.len() > u32::MAX as usize {
        return Err("more clips or nodes than a graph can index".into());
    }
    let mut names = Vec::with_capacity(f.clips.len());
    let mut motions = Vec::with_capacity(f.clips.len());
    for (ci, c) in f.clips.into_iter().enumerate() {
        // Sizes in u64 and checked: a huge frame count must not wrap into a plausible one.
        let want = c
            .frames
            .checked_mul(nc as u64)
            .and_then(|v| v.checked_mul(8))
            .filter(|&v| v <= u64::from(u32::MAX) * 8);
        if want != Some(c.channels.len() as u64) {
            return Err(format!(
                "clip {ci} ({}) holds {} bytes of channels for {} frames of {nc} channels",
                c.name,
                c.channels.len(),
                c.frames
            ));
        }
        let values: Vec<f64> = c
            .channels
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect();
        let motion = Motion::new(skeleton.clone(), f.frame_time, values)
            .map_err(|e| format!("clip {ci} ({}): {e}", c.name))?;
        names.push(c.name);
        motions.push(motion);
    }
    let frames: Vec<u32> = motions.iter().map(|m| m.num_frames() as u32).collect();
    let nodes: Vec<Node> = f
        .nodes
        .iter()
        .map(|&(clip, frame)| Node { clip, frame })
        .collect();
    for (i, n) in nodes.iter().enumerate() {
        if n.clip as usize >= frames.len() || n.frame > frames[n.clip as usize] {
            return Err(format!("node {i} points outside the clips"));
        }
    }
    let k = u32::try_from(f.info.window)
        .ok()
        .filter(|&k| k >= 1 && frames.iter().any(|&n| k <= n))
        .ok_or_else(|| {
            format!(
                "a blend window of {} frames does not fit the clips",
                f.info.window
            )
        })?;
    if f.info.band > f.info.window {
        return Err(format!(
            "a band of {} frames is wider than the window of {k}",
            f.info.band
        ));
    }
    let transitions: Vec<Transition> = f
        .transitions
        .iter()
        .map(|t| Transition {
            from_clip: t.from.0,
            from_frame: t.from.1,
            to_clip: t.to.0,
            to_frame: t.to.1,
            distance: t.distance,
            align: tuple_floor(t.align),
        })
        .collect();
    for (i, t) in transitions.iter().enumerate() {
        let ok = (t.from_clip as usize) < frames.len()
            && (t.to_clip as usize) < frames.len()
            && u64::from(t.from_frame) + u64::from(k) <= u64::from(frames[t.from_clip as usize])
            && t.to_frame < frames[t.to_clip as usize]
            && u64::from(t.to_frame) + 1 >= u64::from(k);
        if !ok {
            return Err(format!("transition {i} points outside the clips"));
        }
        finite(&format!("transition {i}'s distance"), &[t.distance])?;
        finite_floor(&format!("transition {i}'s alignment"), floor_tuple(t.align))?;
    }
    let mut edges = Vec::with_capacity(f.edges.len());
    let mut prev_from = 0;
    let mut exits = vec![false; nodes.len()];
    for (i, e) in f.edges.into_iter().enumerate() {
        let blend = if e.transition.is_some() {
            u64::from(k)
        } else {
            0
        };
        let ok = (e.from as usize) < nodes.len()
            && (e.to as usize) < nodes.len()
            && e.from >= prev_from
            && (e.clip as usize) < frames.len()
            && e.tail.0 <= e.tail.1
            && e.tail.1 <= frames[e.clip as usize]
            && e.transition
                .is_none_or(|t| (t as usize) < transitions.len())
            && u64::from(e.frames) == u64::from(e.tail.1 - e.tail.0) + blend
            && e.frames > 0
            && e.trajectory.len() as u64 == (u64::from(e.frames) + 1) * 12;
        if !ok {
            return Err(format!("edge {i} is inconsistent with the nodes and clips"));
        }
        finite_floor(&format!("edge {i}'s alignment"), e.align)?;
        let mut values = vec![e.duration, e.speed.0, e.speed.1, e.accel.0, e.accel.1];
        values.extend(e.displacement);
        values.extend([e.energy, e.extension]);
        values.extend(e.head_end.iter().map(|&v| f64::from(v)));
        values.extend(
            e.trajectory
                .chunks_exact(4)
                .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))),
        );
        finite(&format!("edge {i}'s annotations"), &values)?;
        exits[e.from as usize] = true;
        prev_from = e.from;
        let trajectory = e
            .trajectory
            .chunks_exact(12)
            .map(|b| {
                let v = |o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
                [v(0), v(4), v(8)]
            })
            .collect();
        edges.push(Edge {
            from: e.from,
            to: e.to,
            transition: e.transition,
            clip: e.clip,
            tail: e.tail.0..e.tail.1,
            align: tuple_floor(e.align),
            frames: e.frames,
            annotations: Annotations {
                duration: e.duration,
                displacement: e.displacement,
                speed_mean: e.speed.0,
                speed_max: e.speed.1,
                accel_mean: e.accel.0,
                accel_max: e.accel.1,
                head_end: e.head_end,
                trajectory,
                energy: e.energy,
                extension: e.extension,
            },
        });
    }
    if let Some(n) = exits.iter().position(|&x| !x) {
        // A walk that reaches it could not go on: the engine must never meet one.
        return Err(format!("node {n} has no outgoing edge"));
    }
    if edges.is_empty() {
        return Err("the graph has no edges".into());
    }
    let i = f.info;
    finite("the joint weights", &i.weights)?;
    finite("the threshold", &[i.threshold, i.rule_value])?;
    if i.measure_frames == Some(0) || i.measure_frames.is_some_and(|m| m > u64::from(u32::MAX)) {
        return Err(format!("a measure of {:?} frames", i.measure_frames));
    }
    if extras.measure_beats == Some(0) {
        return Err("a measure of zero beats".into());
    }
    if v3
        .carrier
        .is_some_and(|j| j as usize >= skeleton.num_joints())
    {
        return Err("the named carrier joint is not in the skeleton".into());
    }
    if i.weights.len() != skeleton.num_joints() {
        return Err("the weights do not match the skeleton".into());
    }
    let info = BuildInfo {
        window: i.window as usize,
        band: i.band as usize,
        weights: i.weights,
        threshold_rule: match i.rule_kind {
            0 => Threshold::Absolute(i.rule_value),
            1 => Threshold::Quantile(i.rule_value),
            2 => Threshold::Coverage(i.rule_value),
            other => return Err(format!("unknown threshold rule {other}")),
        },
        threshold: i.threshold,
        transition,
        carrier: v3.carrier.map(|j| j as usize),
        measure_frames: i.measure_frames.map(|m| m as usize),
        measure_beats: extras.measure_beats.filter(|_| i.measure_frames.is_some()),
        pairs: i.pairs,
        candidates: i.candidates as usize,
        transitions_before: i.transitions_before as usize,
        analysis: 1,
        pruned: Pruned {
            nodes: i.pruned.0 as usize,
            edges: i.pruned.1 as usize,
            transitions: i.pruned.2 as usize,
            frames: i.pruned.3 as usize,
        },
    };
    // Each clip derives its rotations, contacts and glitches (FK of every frame): in parallel,
    // clip by clip, since most of a big graph's load time is here.
    let graph_clips = names
        .into_par_iter()
        .zip(motions)
        .zip(v4.styles)
        .map(|((n, m), s)| GraphClip::new(n, m).with_style(s))
        .collect();
    Ok(MotionGraph::from_parts(
        skeleton,
        f.frame_time,
        graph_clips,
        nodes,
        edges,
        transitions,
        info,
    ))
}

#[cfg(test)]
mod tests {
    //! Files that pass the checksum but not sense, each made by editing a real graph's
    //! decoded payload and sealing it again with a fresh checksum.
    use super::*;

    /// The hand-made graph's file with `edit` applied to its payload, resealed.
    fn tampered(edit: impl FnOnce(&mut FileV1, &mut ExtrasV2)) -> Vec<u8> {
        let g = crate::sim::tests::graph(Some((50, 4)));
        let bytes = to_bytes(&g);
        let (mut file, rest): (FileV1, &[u8]) =
            postcard::take_from_bytes(&bytes[HEADER..]).unwrap();
        let (mut extras, rest): (ExtrasV2, &[u8]) = postcard::take_from_bytes(rest).unwrap();
        edit(&mut file, &mut extras);
        let mut payload = postcard::to_allocvec(&file).unwrap();
        payload.extend(postcard::to_allocvec(&extras).unwrap());
        payload.extend_from_slice(rest);
        let mut out = bytes[..16].to_vec();
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        out
    }

    fn refused(bytes: &[u8]) -> String {
        match from_bytes(bytes, "hostile.duetgraph") {
            Err(CoreError::GraphFile { path, message }) => {
                assert_eq!(path, "hostile.duetgraph");
                message
            }
            Err(e) => panic!("another error: {e}"),
            Ok(_) => panic!("a graph that makes no sense loaded"),
        }
    }

    #[test]
    fn the_untouched_file_loads() {
        let g = from_bytes(&tampered(|_, _| {}), "ok").unwrap();
        assert_eq!(g.edges.len(), 16);
        assert_eq!(g.info.measure_beats, Some(4));
    }

    #[test]
    fn styles_round_trip_and_a_version_3_file_loads_without_them() {
        let mut g = crate::sim::tests::graph(Some((50, 4)));
        let styles = [Some("salsa".to_string()), None];
        let only = std::sync::Arc::get_mut(&mut g).expect("a fresh graph");
        for (c, s) in only.clips.iter_mut().zip(styles.iter().cycle()) {
            c.style.clone_from(s);
        }
        let bytes = to_bytes(&g);
        let back = from_bytes(&bytes, "v4").unwrap();
        let read: Vec<_> = back.clips.iter().map(|c| c.style.clone()).collect();
        let want: Vec<_> = g.clips.iter().map(|c| c.style.clone()).collect();
        assert_eq!(read, want);
        assert!(read.iter().any(Option::is_some) && read.iter().any(Option::is_none));
        // The same graph as version 3 wrote it: no style extras, version 3 in the header.
        let tail = postcard::to_allocvec(&ExtrasV4 { styles: want })
            .unwrap()
            .len()
            + postcard::to_allocvec(&ExtrasV5 {
                candidates: None,
                analysis: 1,
            })
            .unwrap()
            .len();
        let payload = &bytes[HEADER..bytes.len() - tail];
        let mut old = MAGIC.to_vec();
        old.extend_from_slice(&3u32.to_le_bytes());
        old.extend_from_slice(&0u32.to_le_bytes());
        old.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        old.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        old.extend_from_slice(payload);
        let v3 = from_bytes(&old, "v3").unwrap();
        assert!(v3.clips.iter().all(|c| c.style.is_none()));
        assert_eq!(v3.edges.len(), g.edges.len());
    }

    /// The bytes of `g` with its version 5 extras replaced by `v5` (the graph has none).
    fn with_candidates(g: &MotionGraph, v5: &ExtrasV5) -> Vec<u8> {
        let bytes = to_bytes(g);
        let none = postcard::to_allocvec(&ExtrasV5 {
            candidates: None,
            analysis: 1,
        })
        .unwrap();
        let mut payload = bytes[HEADER..bytes.len() - none.len()].to_vec();
        payload.extend(postcard::to_allocvec(v5).unwrap());
        let mut out = bytes[..16].to_vec();
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        out
    }

    #[test]
    fn candidates_round_trip_and_bad_ones_are_refused() {
        use crate::distance::{Histogram, Minimum};
        let g = crate::sim::tests::graph(Some((50, 4)));
        let mut counts = Histogram::default().counts().to_vec();
        counts[100] = 5;
        counts[2000] = 2;
        let make = |minima: Vec<(u32, u32, f32)>| Candidates {
            minima: minima
                .into_iter()
                .map(|(from, to, distance)| Minimum { from, to, distance })
                .collect(),
            histogram: Histogram::from_counts(counts.clone()).unwrap(),
            pairs: 1234,
        };
        let store = |c: &Candidates| ExtrasV5 {
            candidates: Some(c.to_bytes()),
            analysis: 1,
        };
        let good = make(vec![(3, 40, 0.25), (7, 90, 1.5)]);
        let back = from_bytes(&with_candidates(&g, &store(&good)), "v5").unwrap();
        let c = back.candidates.as_deref().expect("candidates");
        assert_eq!(c.minima, good.minima);
        assert_eq!((c.pairs, c.histogram.samples), (1234, 7));
        assert_eq!(c.histogram.counts(), &counts[..]);
        // And the bytes it writes read back the same.
        let again = from_bytes(&to_bytes(&back), "again").unwrap();
        assert_eq!(again.candidates.as_deref().unwrap().minima, c.minima);
        let frames: u32 = g.clips.iter().map(|c| c.num_frames() as u32).sum();
        for (bad, want) in [
            (
                make(vec![(frames, 1, 0.5)]),
                "candidate 0 points outside the clips",
            ),
            (
                make(vec![(1, 2, f32::NAN)]),
                "candidate 0's distance is NaN",
            ),
        ] {
            let msg = refused(&with_candidates(&g, &store(&bad)));
            assert!(msg.contains(want), "{msg}");
        }
        let mut cut = good.to_bytes();
        cut.pop();
        let msg = refused(&with_candidates(
            &g,
            &ExtrasV5 {
                candidates: Some(cut),
                analysis: 1,
            },
        ));
        assert!(msg.contains("not whole records"), "{msg}");
    }

    #[test]
    fn a_node_without_an_exit_is_refused() {
        let msg = refused(&tampered(|f, _| f.edges.retain(|e| e.from != 2)));
        assert_eq!(msg, "node 2 has no outgoing edge");
    }

    #[test]
    fn a_window_beyond_u32_is_refused_not_truncated() {
        // 2^32 + 2 truncates to 2, the real window: the old check passed it.
        let msg = refused(&tampered(|f, _| f.info.window = (1 << 32) + 2));
        assert!(msg.contains("blend window of 4294967298 frames"), "{msg}");
        let msg = refused(&tampered(|f, _| f.info.window = 0));
        assert!(msg.contains("blend window of 0 frames"), "{msg}");
    }

    #[test]
    fn frame_times_outside_the_range_are_refused() {
        for ft in [1e-10, 1e300, 0.0, -0.01, f64::NAN, f64::INFINITY] {
            let msg = refused(&tampered(|f, _| f.frame_time = ft));
            assert!(msg.contains("is outside"), "{ft}: {msg}");
        }
    }

    #[test]
    fn non_finite_values_are_refused_wherever_they_are() {
        type Edit = Box<dyn Fn(&mut FileV1)>;
        let nan = f64::NAN;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "edge 3's alignment",
                Box::new(move |f| f.edges[3].align.1 = nan),
            ),
            (
                "transition 5's alignment",
                Box::new(move |f| f.transitions[5].align.0 = f64::INFINITY),
            ),
            (
                "transition 1's distance",
                Box::new(move |f| f.transitions[1].distance = nan),
            ),
            (
                "edge 0's annotations",
                Box::new(move |f| f.edges[0].energy = nan),
            ),
            (
                "edge 7's annotations",
                Box::new(|f| f.edges[7].trajectory[0..4].copy_from_slice(&f32::NAN.to_le_bytes())),
            ),
            (
                "the joint weights",
                Box::new(move |f| f.info.weights[0] = nan),
            ),
            (
                "channel value",
                Box::new(move |f| f.clips[1].channels[8..16].copy_from_slice(&nan.to_le_bytes())),
            ),
            (
                "bad skeleton",
                Box::new(|f| {
                    f.skeleton_bvh = f.skeleton_bvh.replacen("OFFSET 0 0 0", "OFFSET nan 0 0", 1);
                }),
            ),
        ];
        for (what, edit) in cases {
            let msg = refused(&tampered(|f, _| edit(f)));
            assert!(msg.contains(what), "{what}: {msg}");
        }
    }

    #[test]
    fn sizes_that_overflow_are_refused() {
        // A frame count whose byte size wraps a usize multiplication to the real one.
        let msg = refused(&tampered(|f, _| f.clips[0].frames = (1 << 61) + 101));
        assert!(msg.contains("bytes of channels"), "{msg}");
        let msg = refused(&tampered(|f, _| f.edges[2].frames = u32::MAX));
        assert!(msg.contains("edge 2 is inconsistent"), "{msg}");
        let msg = refused(&tampered(|f, _| f.transitions[0].from.1 = u32::MAX - 1));
        assert!(msg.contains("transition 0 points outside"), "{msg}");
        let msg = refused(&tampered(|f, _| f.info.measure_frames = Some(0)));
        assert!(msg.contains("a measure of"), "{msg}");
    }
}
