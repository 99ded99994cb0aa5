//! The graph file: a versioned, checksummed, self-contained motion graph.
//!
//! Layout (little-endian): `b"DUETGRPH"`, format version `u32`, reserved `u32`, payload length
//! `u64`, CRC-32 of the payload `u32`, then the payload (postcard). The payload carries the
//! skeleton (as a BVH header), every clip's channel values, nodes, edges with their
//! annotations, transitions and build information, so a graph plays without its database.
//!
//! Loading checks everything before building anything: a truncated, corrupt or foreign file,
//! or one from another format version, is an error and never a half-loaded graph.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::graph::{
    Annotations, BuildInfo, Edge, Floor, GraphClip, MotionGraph, Node, Pruned, Threshold,
    Transition,
};
use crate::motion::Motion;

/// The file's magic bytes.
pub const MAGIC: &[u8; 8] = b"DUETGRPH";
/// The format version this build writes. Version 2 appends [`ExtrasV2`] to the version 1
/// payload; version 1 files still load (with no meter).
pub const VERSION: u32 = 2;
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
    if !rest.is_empty() {
        return Err(bad(format!(
            "corrupt contents: {} bytes left after the graph",
            rest.len()
        )));
    }
    build(file, &extras).map_err(bad)
}

#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn build(f: FileV1, extras: &ExtrasV2) -> Result<MotionGraph, String> {
    let skeleton_motion = crate::bvh::parse(f.skeleton_bvh.as_bytes(), "skeleton")
        .map_err(|e| format!("bad skeleton: {e}"))?;
    let skeleton = skeleton_motion.skeleton;
    let nc = skeleton.num_channels();
    let mut names = Vec::with_capacity(f.clips.len());
    let mut motions = Vec::with_capacity(f.clips.len());
    for (ci, c) in f.clips.into_iter().enumerate() {
        let want = c.frames as usize * nc * 8;
        if c.channels.len() != want {
            return Err(format!(
                "clip {ci} ({}) holds {} bytes of channels, expected {want}",
                c.name,
                c.channels.len()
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
    let k = f.info.window as u32;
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
            && t.from_frame + k <= frames[t.from_clip as usize]
            && t.to_frame < frames[t.to_clip as usize]
            && t.to_frame + 1 >= k;
        if !ok {
            return Err(format!("transition {i} points outside the clips"));
        }
    }
    let mut edges = Vec::with_capacity(f.edges.len());
    let mut prev_from = 0;
    for (i, e) in f.edges.into_iter().enumerate() {
        let ok = (e.from as usize) < nodes.len()
            && (e.to as usize) < nodes.len()
            && e.from >= prev_from
            && (e.clip as usize) < frames.len()
            && e.tail.0 <= e.tail.1
            && e.tail.1 <= frames[e.clip as usize]
            && e.transition
                .is_none_or(|t| (t as usize) < transitions.len())
            && e.frames == e.tail.1 - e.tail.0 + if e.transition.is_some() { k } else { 0 }
            && e.frames > 0
            && e.trajectory.len() == (e.frames as usize + 1) * 12;
        if !ok {
            return Err(format!("edge {i} is inconsistent with the nodes and clips"));
        }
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
    let i = f.info;
    if extras.measure_beats == Some(0) {
        return Err("a measure of zero beats".into());
    }
    if i.weights.len() != skeleton.num_joints() {
        return Err("the weights do not match the skeleton".into());
    }
    let info = BuildInfo {
        window: i.window as usize,
        band: i.band as usize,
        weights: i.weights,
        threshold_rule: if i.rule_kind == 0 {
            Threshold::Absolute(i.rule_value)
        } else {
            Threshold::Quantile(i.rule_value)
        },
        threshold: i.threshold,
        measure_frames: i.measure_frames.map(|m| m as usize),
        measure_beats: extras.measure_beats.filter(|_| i.measure_frames.is_some()),
        pairs: i.pairs,
        candidates: i.candidates as usize,
        transitions_before: i.transitions_before as usize,
        pruned: Pruned {
            nodes: i.pruned.0 as usize,
            edges: i.pruned.1 as usize,
            transitions: i.pruned.2 as usize,
            frames: i.pruned.3 as usize,
        },
    };
    let graph_clips = names
        .into_iter()
        .zip(motions)
        .map(|(n, m)| GraphClip::new(n, m))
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
