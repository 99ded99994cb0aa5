//! The graph file: a versioned, checksummed, self-contained motion graph.
//!
//! Layout (little-endian): `b"DUETGRPH"`, format version `u32`, reserved `u32`, payload length
//! `u64`, CRC-32 of the payload `u32`, then the payload. The payload carries the skeleton (as
//! a BVH header), every clip's channel values and what is derived from them, nodes, edges with
//! their annotations, transitions, the search's candidates and build information, so a graph
//! plays (and grows) without its database.
//!
//! Since version 6 the payload is a small postcard header (`MetaV6`, with its length
//! before it) followed by the large arrays as raw little-endian sections, each 64-byte
//! aligned (`Section`). [`load`] maps the file and the graph views the sections in place
//! ([`crate::store`]): nothing is parsed value by value or copied, and the FK a clip needs
//! (contacts, glitches, local rotations) is stored, not redone. Versions 1 to 5 were one
//! postcard payload (still read).
//!
//! Loading checks everything before building anything: a truncated, corrupt or foreign file,
//! or one from another format version, is an error and never a half-loaded graph. A file that
//! passes the checksum is still checked for sense (every node has an exit, every index and
//! size in range without truncation, every value finite, a frame time in
//! [`crate::body::motion::FRAME_TIME_RANGE`]), since a graph that plays must never panic the engine.

use std::io::{Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::body::floor::Floor;
use crate::body::motion::Motion;
use crate::body::skeleton::Skeleton;
use crate::distance::{Candidates, Histogram, Minimum, check_minima};
use crate::error::CoreError;
use crate::graph::{
    Annotations, BuildInfo, Edge, GraphClip, MotionGraph, Node, Pruned, StoredClip, Threshold,
    Transition, TransitionMethod,
};
use crate::store::{Buffer, Shared, first_where};

// Sections are written and viewed as the machine holds them: little-endian, as the layout
// says, on every target Duet builds for.
#[cfg(target_endian = "big")]
compile_error!(
    "the graph file's sections are little-endian: a big-endian target would misread them"
);

/// The file's magic bytes.
pub const MAGIC: &[u8; 8] = b"DUETGRPH";
/// The format version this build writes. Version 2 appends [`ExtrasV2`] to the version 1
/// payload, version 3 [`ExtrasV3`] after it, version 4 [`ExtrasV4`], version 5 [`ExtrasV5`];
/// older files still load (with no meter, with blended transitions, with no styles, without
/// the candidates an extension needs). Version 6 is the sectioned layout.
pub const VERSION: u32 = 6;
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

/// What version 6's payload starts with: everything but the large arrays, which follow as
/// [`Section`]s.
#[derive(Serialize, Deserialize)]
struct MetaV6 {
    skeleton_bvh: String,
    frame_time: f64,
    clips: Vec<ClipMetaV6>,
    info: InfoV1,
    measure_beats: Option<u32>,
    /// `TransitionMethod::NAMES` index.
    transition: u8,
    carrier: Option<u32>,
    analysis: u32,
    nodes: u64,
    edges: u64,
    transitions: u64,
    candidates: Option<CandidatesMetaV6>,
    /// Each [`Section`]'s byte offset from the first section's start and byte length.
    sections: Vec<(u64, u64)>,
}

#[derive(Serialize, Deserialize)]
struct ClipMetaV6 {
    name: String,
    frames: u64,
    style: Option<String>,
    glitches: Vec<(u64, u64)>,
}

#[derive(Serialize, Deserialize)]
struct CandidatesMetaV6 {
    pairs: u64,
    minima: u64,
    histogram: Vec<u64>,
}

/// Version 6's sections, in file order.
#[derive(Clone, Copy, Debug)]
enum Section {
    /// Every clip's channels, `f64`, clip after clip.
    Channels,
    /// Local rotations, `(frames, joints)` quaternions `f32 xyzw`.
    Rotations,
    /// Local translations, `(frames, joints)` `f32 xyz`.
    Translations,
    /// Foot contact bits, one byte per frame.
    Contacts,
    /// `(clip, frame)` per node, `u32`.
    Nodes,
    /// [`EdgeRecord`] per edge.
    Edges,
    /// Every edge's trajectory, `f32 (x, z, heading)`, edge after edge.
    Trajectories,
    /// [`TransitionRecord`] per transition.
    Transitions,
    /// The candidates' minima ([`crate::distance::Minimum`]).
    Minima,
}

const SECTIONS: [Section; 9] = [
    Section::Channels,
    Section::Rotations,
    Section::Translations,
    Section::Contacts,
    Section::Nodes,
    Section::Edges,
    Section::Trajectories,
    Section::Transitions,
    Section::Minima,
];
/// Sections start at multiples of this (from the file's start, so a loaded file's are
/// aligned for any element type, SIMD quaternions included).
const SECTION_ALIGN: u64 = 64;
/// No edge index is this: an edge record's "no transition".
const NO_TRANSITION: u32 = u32::MAX;

/// An edge as version 6 stores it (its trajectory is in [`Section::Trajectories`]).
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct EdgeRecord {
    /// from, to, transition (or [`NO_TRANSITION`]), clip, tail start, tail end, frames, 0.
    ids: [u32; 8],
    align: [f64; 3],
    /// duration, displacement (3), speed mean and max, acceleration mean and max, energy,
    /// extension.
    values: [f64; 10],
    head_end: [f32; 4],
}

#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct TransitionRecord {
    /// from clip, from frame, to clip, to frame.
    ids: [u32; 4],
    distance: f64,
    align: [f64; 3],
}

#[cfg(test)]
fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[cfg(test)]
fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(f32::to_le_bytes).collect()
}

fn floor_tuple(f: Floor) -> (f64, f64, f64) {
    (f.theta, f.x0, f.z0)
}

fn floor_array(f: Floor) -> [f64; 3] {
    [f.theta, f.x0, f.z0]
}

fn tuple_floor(t: (f64, f64, f64)) -> Floor {
    Floor {
        theta: t.0,
        x0: t.1,
        z0: t.2,
    }
}

fn info_v1(i: &BuildInfo) -> InfoV1 {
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
}

/// An edge's scalar annotations in [`EdgeRecord::values`]' order.
fn annotation_values(a: &Annotations) -> [f64; 10] {
    let d = a.displacement;
    [
        a.duration,
        d[0],
        d[1],
        d[2],
        a.speed_mean,
        a.speed_max,
        a.accel_mean,
        a.accel_max,
        a.energy,
        a.extension,
    ]
}

fn edge_record(e: &Edge) -> EdgeRecord {
    EdgeRecord {
        ids: [
            e.from,
            e.to,
            e.transition.unwrap_or(NO_TRANSITION),
            e.clip,
            e.tail.start,
            e.tail.end,
            e.frames,
            0,
        ],
        align: floor_array(e.align),
        values: annotation_values(&e.annotations),
        head_end: e.annotations.head_end,
    }
}

/// A writer that keeps the CRC-32 and length of what passes through it.
struct Sealing<W> {
    inner: W,
    crc: crc32fast::Hasher,
    written: u64,
}

impl<W: Write> Sealing<W> {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.crc.update(bytes);
        self.written += bytes.len() as u64;
        self.inner.write_all(bytes)
    }

    /// Zeros up to payload offset `to`.
    fn pad_to(&mut self, to: u64) -> std::io::Result<()> {
        let n = usize::try_from(to - self.written).unwrap_or(0);
        self.put(&vec![0u8; n])
    }
}

/// Each section's byte length for `g`, in [`SECTIONS`] order.
fn section_lengths(g: &MotionGraph) -> [u64; 9] {
    let frames: u64 = g.clips.iter().map(|c| c.num_frames() as u64).sum();
    let nc = g.skeleton.num_channels() as u64;
    let nj = g.skeleton.num_joints() as u64;
    let points: u64 = g
        .edges
        .iter()
        .map(|e| e.annotations.trajectory.len() as u64)
        .sum();
    let minima = g.candidates.as_deref().map_or(0, |c| c.minima.len()) as u64;
    SECTIONS.map(|s| match s {
        Section::Channels => frames * nc * 8,
        Section::Rotations => frames * nj * 16,
        Section::Translations => frames * nj * 12,
        Section::Contacts => frames,
        Section::Nodes => g.nodes.len() as u64 * 8,
        Section::Edges => g.edges.len() as u64 * size_of::<EdgeRecord>() as u64,
        Section::Trajectories => points * 12,
        Section::Transitions => g.transitions.len() as u64 * size_of::<TransitionRecord>() as u64,
        Section::Minima => minima * 12,
    })
}

/// The graph's skeleton as a BVH header (no frames).
fn skeleton_bvh(g: &MotionGraph) -> String {
    crate::bvh::write(&Motion::rest(g.skeleton.clone(), g.frame_time, 0))
}

fn meta_v6(g: &MotionGraph) -> MetaV6 {
    let mut sections = Vec::with_capacity(SECTIONS.len());
    let mut at = 0u64;
    for len in section_lengths(g) {
        sections.push((at, len));
        at = (at + len).next_multiple_of(SECTION_ALIGN);
    }
    MetaV6 {
        skeleton_bvh: skeleton_bvh(g),
        frame_time: g.frame_time,
        clips: g
            .clips
            .iter()
            .map(|c| ClipMetaV6 {
                name: c.name.clone(),
                frames: c.num_frames() as u64,
                style: c.style.clone(),
                glitches: c
                    .glitches()
                    .iter()
                    .map(|r| (r.start as u64, r.end as u64))
                    .collect(),
            })
            .collect(),
        info: info_v1(&g.info),
        measure_beats: g.info.measure_beats,
        transition: u8::from(g.info.transition == TransitionMethod::Inertialize),
        carrier: g.info.carrier.map(|j| j as u32),
        analysis: g.info.analysis as u32,
        nodes: g.nodes.len() as u64,
        edges: g.edges.len() as u64,
        transitions: g.transitions.len() as u64,
        candidates: g.candidates.as_deref().map(|c| CandidatesMetaV6 {
            pairs: c.pairs,
            minima: c.minima.len() as u64,
            histogram: c.histogram.counts().to_vec(),
        }),
        sections,
    }
}

/// Write `g` as a graph file to `out`, streaming: the large arrays go out as they are, and
/// the header's length and checksum are written last (so `out` seeks).
///
/// # Errors
/// The I/O error.
pub fn write<W: Write + Seek>(g: &MotionGraph, out: W) -> std::io::Result<()> {
    let meta = meta_v6(g);
    let offsets: Vec<u64> = meta.sections.iter().map(|s| s.0).collect();
    let meta = postcard::to_allocvec(&meta).map_err(std::io::Error::other)?;
    let start = out_position(HEADER, meta.len());
    let mut w = Sealing {
        inner: out,
        crc: crc32fast::Hasher::new(),
        written: 0,
    };
    w.inner.write_all(&[0u8; HEADER])?;
    w.put(&(meta.len() as u64).to_le_bytes())?;
    w.put(&meta)?;
    for (section, offset) in SECTIONS.into_iter().zip(offsets) {
        w.pad_to(start + offset)?;
        write_section(g, section, &mut w)?;
    }
    let Sealing {
        mut inner,
        crc,
        written,
    } = w;
    inner.seek(SeekFrom::Start(0))?;
    inner.write_all(MAGIC)?;
    inner.write_all(&VERSION.to_le_bytes())?;
    inner.write_all(&0u32.to_le_bytes())?;
    inner.write_all(&written.to_le_bytes())?;
    inner.write_all(&crc.finalize().to_le_bytes())?;
    inner.seek(SeekFrom::End(0))?;
    inner.flush()
}

/// The payload offset of the first section, for a meta of `meta` bytes after the header.
fn out_position(header: usize, meta: usize) -> u64 {
    let after_meta = (header + 8 + meta) as u64;
    after_meta.next_multiple_of(SECTION_ALIGN) - header as u64
}

fn write_section<W: Write>(
    g: &MotionGraph,
    section: Section,
    w: &mut Sealing<W>,
) -> std::io::Result<()> {
    const BATCH: usize = 4096;
    match section {
        Section::Channels => {
            for c in &g.clips {
                w.put(bytemuck::cast_slice(c.motion.channels()))?;
            }
        }
        Section::Rotations => {
            for c in &g.clips {
                w.put(bytemuck::cast_slice(c.local_pose_arrays().0))?;
            }
        }
        Section::Translations => {
            for c in &g.clips {
                w.put(bytemuck::cast_slice(c.local_pose_arrays().1))?;
            }
        }
        Section::Contacts => {
            for c in &g.clips {
                w.put(c.contacts())?;
            }
        }
        Section::Nodes => {
            let nodes: Vec<[u32; 2]> = g.nodes.iter().map(|n| [n.clip, n.frame]).collect();
            w.put(bytemuck::cast_slice(&nodes))?;
        }
        Section::Edges => {
            for batch in g.edges.chunks(BATCH) {
                let records: Vec<EdgeRecord> = batch.iter().map(edge_record).collect();
                w.put(bytemuck::cast_slice(&records))?;
            }
        }
        Section::Trajectories => {
            for e in &g.edges {
                w.put(bytemuck::cast_slice(&e.annotations.trajectory))?;
            }
        }
        Section::Transitions => {
            let records: Vec<TransitionRecord> = g
                .transitions
                .iter()
                .map(|t| TransitionRecord {
                    ids: [t.from_clip, t.from_frame, t.to_clip, t.to_frame],
                    distance: t.distance,
                    align: floor_array(t.align),
                })
                .collect();
            w.put(bytemuck::cast_slice(&records))?;
        }
        Section::Minima => {
            if let Some(c) = g.candidates.as_deref() {
                w.put(bytemuck::cast_slice(&c.minima))?;
            }
        }
    }
    Ok(())
}

/// The graph as the bytes of a graph file.
#[must_use]
pub fn to_bytes(g: &MotionGraph) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    // Writing to memory fails only if memory does.
    write(g, &mut out).unwrap_or_default();
    out.into_inner()
}

/// The graph's identity: the CRC-32 of its file's payload (what its graph file's header
/// holds), so a graph built again from the same takes and settings, or loaded from its file,
/// has the same one. A show log stamps it, and a replay checks it.
#[must_use]
pub fn identity(g: &MotionGraph) -> u32 {
    let bytes = to_bytes(g);
    bytes
        .get(HEADER - 4..HEADER)
        .and_then(|b| b.try_into().ok())
        .map_or(0, u32::from_le_bytes)
}

/// Save a graph file atomically (temporary file, then rename), streamed to the disk.
///
/// # Errors
/// [`CoreError::Io`] if it cannot be written.
pub fn save(g: &MotionGraph, path: &Path) -> Result<(), CoreError> {
    crate::io::write_atomic_with(path, |f| {
        let mut buffered = std::io::BufWriter::with_capacity(1 << 20, f);
        write(g, &mut buffered)?;
        buffered
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error)?;
        Ok(())
    })
}

/// Load a graph file: read whole into memory it owns (so the file may be changed or
/// deleted while the graph lives), its large arrays viewed there in place (see
/// [`crate::store`]). Anything but a regular file is refused without being opened.
///
/// # Errors
/// [`CoreError::Io`] if it cannot be read, [`CoreError::GraphFile`] if it is not a graph
/// file, was written by another format version, is truncated or corrupt.
pub fn load(path: &Path) -> Result<MotionGraph, CoreError> {
    let buffer = Buffer::read(path).map_err(|e| CoreError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    from_buffer(&Arc::new(buffer), &path.display().to_string())
}

/// A graph from the bytes of a graph file; `name` is used in error messages.
///
/// # Errors
/// See [`load`].
pub fn from_bytes(bytes: &[u8], name: &str) -> Result<MotionGraph, CoreError> {
    from_buffer(&Arc::new(Buffer::copy_of(bytes)), name)
}

/// CRC-32 of `bytes`, in pieces on every core, combined.
fn checksum(bytes: &[u8]) -> u32 {
    const PIECE: usize = 8 << 20;
    let pieces: Vec<crc32fast::Hasher> = bytes
        .par_chunks(PIECE)
        .map(|p| {
            let mut h = crc32fast::Hasher::new();
            h.update(p);
            h
        })
        .collect();
    let mut all = crc32fast::Hasher::new();
    for p in &pieces {
        all.combine(p);
    }
    all.finalize()
}

#[allow(
    clippy::too_many_lines,
    reason = "the file's layout checked in order, one version's extras after another"
)]
fn from_buffer(buffer: &Arc<Buffer>, name: &str) -> Result<MotionGraph, CoreError> {
    let bad = |message: String| CoreError::GraphFile {
        path: name.to_string(),
        message,
    };
    let bytes = buffer.bytes();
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
    if checksum(payload) != word(24) {
        return Err(bad(
            "corrupt: the checksum does not match the contents".into()
        ));
    }
    let decoded = if version >= 6 {
        decode_v6(buffer).map_err(bad)?
    } else {
        decode_v1(payload, version).map_err(bad)?
    };
    assemble(decoded).map_err(bad)
}

/// What either layout decodes to, before [`assemble`] checks it for sense.
struct Decoded {
    skeleton: Skeleton,
    frame_time: f64,
    clips: Vec<DecodedClip>,
    nodes: Vec<Node>,
    edges: Vec<Edge>,
    transitions: Vec<Transition>,
    info: InfoV1,
    measure_beats: Option<u32>,
    transition: u8,
    carrier: Option<u32>,
    analysis: u32,
    candidates: Option<Candidates>,
}

struct DecodedClip {
    name: String,
    motion: Motion,
    style: Option<String>,
    /// What version 6 stores; older files derive it.
    derived: Option<StoredClip>,
}

fn parse_skeleton(bvh: &str, frame_time: f64) -> Result<Skeleton, String> {
    crate::body::motion::check_frame_time(frame_time)?;
    let motion =
        crate::bvh::parse(bvh.as_bytes(), "skeleton").map_err(|e| format!("bad skeleton: {e}"))?;
    Ok(motion.skeleton)
}

/// Versions 1 to 5: one postcard payload, version after version's extras.
#[allow(
    clippy::too_many_lines,
    reason = "the layout decoded in order, one version's extras after another"
)]
fn decode_v1(payload: &[u8], version: u32) -> Result<Decoded, String> {
    let corrupt = |e: postcard::Error| format!("corrupt contents: {e}");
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
        return Err(format!(
            "corrupt contents: {} bytes left after the graph",
            rest.len()
        ));
    }
    if v4.styles.len() != file.clips.len() {
        return Err(format!(
            "corrupt contents: {} style tags for {} clips",
            v4.styles.len(),
            file.clips.len()
        ));
    }
    let skeleton = parse_skeleton(&file.skeleton_bvh, file.frame_time)?;
    let nc = skeleton.num_channels();
    let mut clips = Vec::with_capacity(file.clips.len());
    for ((ci, c), style) in file.clips.into_iter().enumerate().zip(v4.styles) {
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
        let motion = Motion::new(skeleton.clone(), file.frame_time, values)
            .map_err(|e| format!("clip {ci} ({}): {e}", c.name))?;
        clips.push(DecodedClip {
            name: c.name,
            motion,
            style,
            derived: None,
        });
    }
    let frames: usize = clips.iter().map(|c| c.motion.num_frames()).sum();
    let candidates = v5
        .candidates
        .map(|c| Candidates::from_bytes(&c, frames).map_err(|e| format!("corrupt contents: {e}")))
        .transpose()?;
    let mut edges = Vec::with_capacity(file.edges.len());
    for (i, e) in file.edges.into_iter().enumerate() {
        if e.trajectory.len() as u64 != (u64::from(e.frames) + 1) * 12 {
            return Err(format!("edge {i} is inconsistent with the nodes and clips"));
        }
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
    Ok(Decoded {
        skeleton,
        frame_time: file.frame_time,
        clips,
        nodes: file
            .nodes
            .iter()
            .map(|&(clip, frame)| Node { clip, frame })
            .collect(),
        edges,
        transitions: file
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
            .collect(),
        info: file.info,
        measure_beats: extras.measure_beats,
        transition: v3.transition,
        carrier: v3.carrier,
        analysis: v5.analysis,
        candidates,
    })
}

/// `n` values of `T` from the `from`th of the section at byte `start` (checked whole).
fn sub<T: bytemuck::Pod>(
    buffer: &Arc<Buffer>,
    (start, _): (usize, usize),
    from: usize,
    n: usize,
) -> Result<Shared<T>, String> {
    Shared::view(buffer, start + from * size_of::<T>(), n)
        .ok_or_else(|| "corrupt contents: a section does not fit".to_string())
}

/// Version 6: the meta, then the sections, viewed in place.
#[allow(
    clippy::too_many_lines,
    reason = "one section after another, in file order"
)]
fn decode_v6(buffer: &Arc<Buffer>) -> Result<Decoded, String> {
    let corrupt = |e: postcard::Error| format!("corrupt contents: {e}");
    let bytes = buffer.bytes();
    let short = || "corrupt contents: the header overruns the file".to_string();
    let meta_len = bytes
        .get(HEADER..HEADER + 8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()))
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(short)?;
    let meta_end = (HEADER + 8).checked_add(meta_len).ok_or_else(short)?;
    let meta: MetaV6 = postcard::from_bytes(bytes.get(HEADER + 8..meta_end).ok_or_else(short)?)
        .map_err(corrupt)?;
    let base = HEADER as u64 + out_position(HEADER, meta_len);
    if meta.sections.len() != SECTIONS.len() {
        return Err(format!(
            "corrupt contents: {} sections, not {}",
            meta.sections.len(),
            SECTIONS.len()
        ));
    }
    let skeleton = parse_skeleton(&meta.skeleton_bvh, meta.frame_time)?;
    let (nc, nj) = (skeleton.num_channels(), skeleton.num_joints());
    // Counts in u64 and checked, so a hostile count cannot wrap into a plausible size.
    let frames = meta
        .clips
        .iter()
        .try_fold(0u64, |sum, c| sum.checked_add(c.frames))
        .filter(|&f| u32::try_from(f).is_ok())
        .ok_or("corrupt contents: more frames than a graph can index")?;
    let minima = meta.candidates.as_ref().map_or(0, |c| c.minima);
    let counts = SECTIONS.map(|s| match s {
        Section::Channels => frames.checked_mul(nc as u64),
        Section::Rotations | Section::Translations => frames.checked_mul(nj as u64),
        Section::Contacts => Some(frames),
        Section::Nodes => Some(meta.nodes),
        Section::Edges => Some(meta.edges),
        Section::Trajectories => None,
        Section::Transitions => Some(meta.transitions),
        Section::Minima => Some(minima),
    });
    let view = |s: Section, size: usize, count: Option<u64>| -> Result<(usize, usize), String> {
        let (offset, len) = meta.sections[s as usize];
        let whole = count.map_or(len % size as u64 == 0, |n| {
            n.checked_mul(size as u64) == Some(len)
        });
        let start = base.checked_add(offset).filter(|_| whole);
        let fits = start
            .and_then(|s| s.checked_add(len))
            .is_some_and(|end| end <= bytes.len() as u64);
        match (start, fits) {
            (Some(start), true) if start % SECTION_ALIGN == 0 => {
                Ok((start as usize, (len / size as u64) as usize))
            }
            _ => Err(format!(
                "corrupt contents: the {s:?} section does not fit the file or its contents"
            )),
        }
    };
    let at = |s: Section, size: usize| view(s, size, counts[s as usize]);
    let channels = at(Section::Channels, 8)?;
    let rotations = at(Section::Rotations, 16)?;
    let translations = at(Section::Translations, 12)?;
    let contacts = at(Section::Contacts, 1)?;
    let all_f32: Shared<f32> = sub(buffer, (rotations.0, 0), 0, rotations.1 * 4)?;
    if let Some(k) = first_where(&all_f32, |v| !v.is_finite()) {
        return Err(format!(
            "corrupt contents: rotation value {k} is not finite"
        ));
    }
    let all_f32: Shared<f32> = sub(buffer, (translations.0, 0), 0, translations.1 * 3)?;
    if let Some(k) = first_where(&all_f32, |v| !v.is_finite()) {
        return Err(format!(
            "corrupt contents: translation value {k} is not finite"
        ));
    }
    let legs = crate::analysis::contacts::legs(&skeleton)
        .len()
        .min(crate::analysis::contacts::MAX_LEGS);
    let all_contacts: Shared<u8> = sub(buffer, contacts, 0, contacts.1)?;
    if let Some(f) = first_where(&all_contacts, |&c| u32::from(c) >> legs != 0) {
        return Err(format!(
            "corrupt contents: frame {f}'s contacts name a leg the skeleton lacks"
        ));
    }
    let mut clips = Vec::with_capacity(meta.clips.len());
    let mut first = 0usize;
    for (ci, c) in meta.clips.into_iter().enumerate() {
        let n = c.frames as usize;
        let values = sub(buffer, channels, first * nc, n * nc)?;
        let motion = Motion::from_shared(skeleton.clone(), meta.frame_time, values)
            .map_err(|e| format!("clip {ci} ({}): {e}", c.name))?;
        let glitches = c
            .glitches
            .iter()
            .map(|&(a, b)| a as usize..b as usize)
            .collect();
        let derived = StoredClip {
            rotations: sub(buffer, rotations, first * nj, n * nj)?,
            translations: sub(buffer, translations, first * nj, n * nj)?,
            contacts: sub(buffer, contacts, first, n)?,
            glitches,
        };
        clips.push(DecodedClip {
            name: c.name,
            motion,
            style: c.style,
            derived: Some(derived),
        });
        first += n;
    }
    let nodes = at(Section::Nodes, 8)?;
    let nodes: Shared<[u32; 2]> = sub(buffer, nodes, 0, nodes.1)?;
    let records = at(Section::Edges, size_of::<EdgeRecord>())?;
    let records: Shared<EdgeRecord> = sub(buffer, records, 0, records.1)?;
    let points = at(Section::Trajectories, 12)?;
    // Where each edge's trajectory starts (checked to fit), then the edges on every core.
    let mut starts = Vec::with_capacity(records.len());
    let mut next = 0usize;
    for (i, r) in records.iter().enumerate() {
        let n = r.ids[6] as usize + 1;
        if next + n > points.1 {
            return Err(format!("edge {i} is inconsistent with the nodes and clips"));
        }
        starts.push(next);
        next += n;
    }
    if next != points.1 {
        return Err(format!(
            "corrupt contents: {} trajectory points for edges that play {next}",
            points.1
        ));
    }
    let edges = records
        .par_iter()
        .zip(starts)
        .map(|(r, start)| {
            let [from, to, transition, clip, tail_start, tail_end, frames, _] = r.ids;
            let v = r.values;
            Ok(Edge {
                from,
                to,
                transition: (transition != NO_TRANSITION).then_some(transition),
                clip,
                tail: tail_start..tail_end,
                align: tuple_floor((r.align[0], r.align[1], r.align[2])),
                frames,
                annotations: Annotations {
                    duration: v[0],
                    displacement: [v[1], v[2], v[3]],
                    speed_mean: v[4],
                    speed_max: v[5],
                    accel_mean: v[6],
                    accel_max: v[7],
                    head_end: r.head_end,
                    trajectory: sub(buffer, points, start, frames as usize + 1)?,
                    energy: v[8],
                    extension: v[9],
                },
            })
        })
        .collect::<Result<Vec<Edge>, String>>()?;
    let transitions = at(Section::Transitions, size_of::<TransitionRecord>())?;
    let transitions: Shared<TransitionRecord> = sub(buffer, transitions, 0, transitions.1)?;
    let candidates = match meta.candidates {
        None => None,
        Some(c) => {
            let span = at(Section::Minima, 12)?;
            let minima: Shared<Minimum> = sub(buffer, span, 0, span.1)?;
            check_minima(&minima, frames as usize).map_err(|e| format!("corrupt contents: {e}"))?;
            let histogram = Histogram::from_counts(c.histogram)
                .ok_or("corrupt contents: the distance histogram is not whole or overflows")?;
            Some(Candidates {
                minima,
                histogram,
                pairs: c.pairs,
            })
        }
    };
    Ok(Decoded {
        skeleton,
        frame_time: meta.frame_time,
        clips,
        nodes: nodes
            .iter()
            .map(|&[clip, frame]| Node { clip, frame })
            .collect(),
        edges,
        transitions: transitions
            .iter()
            .map(|t| Transition {
                from_clip: t.ids[0],
                from_frame: t.ids[1],
                to_clip: t.ids[2],
                to_frame: t.ids[3],
                distance: t.distance,
                align: tuple_floor((t.align[0], t.align[1], t.align[2])),
            })
            .collect(),
        info: meta.info,
        measure_beats: meta.measure_beats,
        transition: meta.transition,
        carrier: meta.carrier,
        analysis: meta.analysis,
        candidates,
    })
}

/// `Err` naming the first value of `values` that is not finite.
fn finite(what: impl std::fmt::Display, values: &[f64]) -> Result<(), String> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(format!(
            "{what} holds {} (value {k}), not a finite number",
            values[k]
        )),
    }
}

fn finite_floor(what: impl std::fmt::Display, f: (f64, f64, f64)) -> Result<(), String> {
    finite(what, &[f.0, f.1, f.2])
}

/// Whether every one of an edge's annotations is finite.
fn annotations_finite(a: &Annotations) -> bool {
    annotation_values(a).iter().all(|v| v.is_finite())
        && a.head_end.iter().all(|v| v.is_finite())
        && a.trajectory.iter().flatten().all(|v| v.is_finite())
}

/// The decoded graph, checked for sense (every index in range, every value finite, every
/// node with an exit) and put together.
#[allow(clippy::too_many_lines, reason = "one pass that reads best whole")]
fn assemble(d: Decoded) -> Result<MotionGraph, String> {
    let transition = match d.transition {
        0 => TransitionMethod::Blend,
        1 => TransitionMethod::Inertialize,
        other => return Err(format!("unknown transition method {other}")),
    };
    let skeleton = d.skeleton;
    if d.clips.len() > u32::MAX as usize || d.nodes.len() > u32::MAX as usize {
        return Err("more clips or nodes than a graph can index".into());
    }
    let frames: Vec<u32> = d
        .clips
        .iter()
        .map(|c| c.motion.num_frames() as u32)
        .collect();
    for (i, n) in d.nodes.iter().enumerate() {
        if n.clip as usize >= frames.len() || n.frame > frames[n.clip as usize] {
            return Err(format!("node {i} points outside the clips"));
        }
    }
    let k = u32::try_from(d.info.window)
        .ok()
        .filter(|&k| k >= 1 && frames.iter().any(|&n| k <= n))
        .ok_or_else(|| {
            format!(
                "a blend window of {} frames does not fit the clips",
                d.info.window
            )
        })?;
    if d.info.band > d.info.window {
        return Err(format!(
            "a band of {} frames is wider than the window of {k}",
            d.info.band
        ));
    }
    for (i, t) in d.transitions.iter().enumerate() {
        let ok = (t.from_clip as usize) < frames.len()
            && (t.to_clip as usize) < frames.len()
            && u64::from(t.from_frame) + u64::from(k) <= u64::from(frames[t.from_clip as usize])
            && t.to_frame < frames[t.to_clip as usize]
            && u64::from(t.to_frame) + 1 >= u64::from(k);
        if !ok {
            return Err(format!("transition {i} points outside the clips"));
        }
        finite(format_args!("transition {i}'s distance"), &[t.distance])?;
        finite_floor(
            format_args!("transition {i}'s alignment"),
            floor_tuple(t.align),
        )?;
    }
    let mut prev_from = 0;
    let mut exits = vec![false; d.nodes.len()];
    for (i, e) in d.edges.iter().enumerate() {
        let blend = if e.transition.is_some() {
            u64::from(k)
        } else {
            0
        };
        let ok = (e.from as usize) < d.nodes.len()
            && (e.to as usize) < d.nodes.len()
            && e.from >= prev_from
            && (e.clip as usize) < frames.len()
            && e.tail.start <= e.tail.end
            && e.tail.end <= frames[e.clip as usize]
            && e.transition
                .is_none_or(|t| (t as usize) < d.transitions.len())
            && u64::from(e.frames) == u64::from(e.tail.end - e.tail.start) + blend
            && e.frames > 0
            && e.annotations.trajectory.len() as u64 == u64::from(e.frames) + 1;
        if !ok {
            return Err(format!("edge {i} is inconsistent with the nodes and clips"));
        }
        exits[e.from as usize] = true;
        prev_from = e.from;
    }
    // Every value finite, checked on every core; the message says which.
    if let Some(i) = first_where(&d.edges, |e| {
        !(annotations_finite(&e.annotations) && floor_array(e.align).iter().all(|v| v.is_finite()))
    }) {
        let e = &d.edges[i];
        finite_floor(format_args!("edge {i}'s alignment"), floor_tuple(e.align))?;
        return Err(format!(
            "edge {i}'s annotations hold a value that is not a finite number"
        ));
    }
    if let Some(n) = exits.iter().position(|&x| !x) {
        // A walk that reaches it could not go on: the engine must never meet one.
        return Err(format!("node {n} has no outgoing edge"));
    }
    if d.edges.is_empty() {
        return Err("the graph has no edges".into());
    }
    let i = d.info;
    finite("the joint weights", &i.weights)?;
    finite("the threshold", &[i.threshold, i.rule_value])?;
    if i.measure_frames == Some(0) || i.measure_frames.is_some_and(|m| m > u64::from(u32::MAX)) {
        return Err(format!("a measure of {:?} frames", i.measure_frames));
    }
    if d.measure_beats == Some(0) {
        return Err("a measure of zero beats".into());
    }
    if d.carrier
        .is_some_and(|j| j as usize >= skeleton.num_joints())
    {
        return Err("the named carrier joint is not in the skeleton".into());
    }
    if i.weights.len() != skeleton.num_joints() {
        return Err("the weights do not match the skeleton".into());
    }
    if d.analysis == 0 || u64::from(d.analysis) > i.window {
        return Err(format!(
            "corrupt contents: an analysis stride of {} frames",
            d.analysis
        ));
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
        carrier: d.carrier.map(|j| j as usize),
        measure_frames: i.measure_frames.map(|m| m as usize),
        measure_beats: d.measure_beats.filter(|_| i.measure_frames.is_some()),
        pairs: i.pairs,
        candidates: i.candidates as usize,
        transitions_before: i.transitions_before as usize,
        analysis: d.analysis as usize,
        pruned: Pruned {
            nodes: i.pruned.0 as usize,
            edges: i.pruned.1 as usize,
            transitions: i.pruned.2 as usize,
            frames: i.pruned.3 as usize,
        },
    };
    // An older file's clips derive their rotations, contacts and glitches (FK of every
    // frame): in parallel, clip by clip, since that is most of such a file's load time.
    let graph_clips = d
        .clips
        .into_par_iter()
        .map(|c| {
            let clip = match c.derived {
                Some(stored) => GraphClip::from_stored(c.name, c.motion, stored)?,
                None => GraphClip::new(c.name, c.motion),
            };
            Ok(clip.with_style(c.style))
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut graph = MotionGraph::from_parts(
        skeleton,
        d.frame_time,
        graph_clips,
        d.nodes,
        d.edges,
        d.transitions,
        info,
    );
    graph.candidates = d.candidates.map(Arc::new);
    Ok(graph)
}

/// The graph as version 5 wrote it (one postcard payload), for the tests of the older
/// layouts' reader.
#[cfg(test)]
fn to_bytes_v5(g: &MotionGraph) -> Vec<u8> {
    let file = FileV1 {
        skeleton_bvh: skeleton_bvh(g),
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
        info: info_v1(&g.info),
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
    out.extend_from_slice(&5u32.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

#[cfg(test)]
mod tests {
    //! Files that pass the checksum but not sense, each made by editing a real graph's
    //! decoded payload and sealing it again with a fresh checksum: version 5's layout for
    //! the checks both layouts share (and for the older reader), version 6's for its
    //! sections.
    use super::*;

    /// The hand-made graph's file with `edit` applied to its payload, resealed.
    fn tampered(edit: impl FnOnce(&mut FileV1, &mut ExtrasV2)) -> Vec<u8> {
        let g = crate::sim::tests::graph(Some((50, 4)));
        let bytes = to_bytes_v5(&g);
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
        let back = from_bytes(&to_bytes(&g), "v6").unwrap();
        let read: Vec<_> = back.clips.iter().map(|c| c.style.clone()).collect();
        let want: Vec<_> = g.clips.iter().map(|c| c.style.clone()).collect();
        assert_eq!(read, want);
        let bytes = to_bytes_v5(&g);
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
        let bytes = to_bytes_v5(g);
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

    /// Version 6's bytes of `g` with `edit` applied to its meta and its sections' bytes
    /// (from the first section's start), resealed.
    fn tampered_v6(g: &MotionGraph, edit: impl FnOnce(&mut MetaV6, &mut Vec<u8>)) -> Vec<u8> {
        let bytes = to_bytes(g);
        let meta_len = u64::from_le_bytes(bytes[HEADER..HEADER + 8].try_into().unwrap()) as usize;
        let mut meta: MetaV6 = postcard::from_bytes(&bytes[HEADER + 8..][..meta_len]).unwrap();
        let base = HEADER + out_position(HEADER, meta_len) as usize;
        let mut data = bytes[base..].to_vec();
        edit(&mut meta, &mut data);
        let meta = postcard::to_allocvec(&meta).unwrap();
        let mut payload = (meta.len() as u64).to_le_bytes().to_vec();
        payload.extend(&meta);
        payload.resize(out_position(HEADER, meta.len()) as usize, 0);
        payload.extend(data);
        let mut out = bytes[..16].to_vec();
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        out
    }

    fn with_search(g: &MotionGraph) -> MotionGraph {
        use crate::distance::Minimum;
        let mut g = g.clone();
        let mut counts = Histogram::default().counts().to_vec();
        counts[7] = 3;
        g.candidates = Some(Arc::new(Candidates {
            minima: vec![
                Minimum {
                    from: 2,
                    to: 30,
                    distance: 0.5,
                },
                Minimum {
                    from: 9,
                    to: 44,
                    distance: 1.25,
                },
            ]
            .into(),
            histogram: Histogram::from_counts(counts).unwrap(),
            pairs: 99,
        }));
        g
    }

    #[test]
    fn version_6_round_trips_everything_and_views_what_it_maps() {
        let g = with_search(&crate::sim::tests::graph(Some((50, 4))));
        let dir = std::env::temp_dir().join(format!("duet-v6-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("g.duetgraph");
        save(&g, &path).unwrap();
        assert_eq!(
            std::fs::read(&path).unwrap(),
            to_bytes(&g),
            "save streams to_bytes"
        );
        let back = load(&path).unwrap();
        assert_eq!(back.nodes, g.nodes);
        assert_eq!(back.edges, g.edges);
        assert_eq!(back.transitions, g.transitions);
        assert_eq!(back.info, g.info);
        assert!(
            back.edges
                .iter()
                .all(|e| e.annotations.trajectory.is_view())
        );
        let (c, want) = (
            back.candidates.as_deref().unwrap(),
            g.candidates.as_deref().unwrap(),
        );
        assert!(c.minima.is_view());
        assert_eq!(c.minima, want.minima);
        assert_eq!(
            (c.pairs, c.histogram.counts()),
            (99, want.histogram.counts())
        );
        for (a, b) in back.clips.iter().zip(&g.clips) {
            assert_eq!(a.motion, b.motion);
            assert_eq!(a.style, b.style);
            // What was stored is what the clip derives from its motion afresh.
            let fresh = GraphClip::new(a.name.clone(), a.motion.clone());
            let ((r, t), (fr, ft)) = (a.local_pose_arrays(), fresh.local_pose_arrays());
            assert!(r.is_view() && t.is_view());
            assert_eq!((r, t), (fr, ft));
            assert_eq!(a.contacts(), fresh.contacts());
            assert_eq!(a.glitches(), fresh.glitches());
        }
        // And it writes back the same bytes.
        assert_eq!(to_bytes(&back), to_bytes(&g));
        drop(back);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn version_6_sections_that_make_no_sense_are_refused() {
        type Edit = Box<dyn Fn(&mut MetaV6, &mut Vec<u8>)>;
        let g = with_search(&crate::sim::tests::graph(Some((50, 4))));
        let section = |m: &MetaV6, s: Section| {
            let (offset, len) = m.sections[s as usize];
            offset as usize..(offset + len) as usize
        };
        // Edge 2's second point, in the trajectories section.
        let edge2: usize = g.edges[..2].iter().map(|e| e.frames as usize + 1).sum();
        let nan_at = |s: Section, at: usize, width: usize| -> Edit {
            Box::new(move |m, d| {
                let r = section(m, s);
                let bytes = if width == 8 {
                    f64::NAN.to_le_bytes().to_vec()
                } else {
                    f32::NAN.to_le_bytes().to_vec()
                };
                d[r.start + at..r.start + at + width].copy_from_slice(&bytes);
            })
        };
        let cases: Vec<(&str, Edit)> = vec![
            ("channel value", nan_at(Section::Channels, 8 * 13, 8)),
            (
                "rotation value 5 is not finite",
                nan_at(Section::Rotations, 20, 4),
            ),
            ("translation value", nan_at(Section::Translations, 4, 4)),
            (
                "edge 2's annotations",
                nan_at(Section::Trajectories, 12 * (edge2 + 1) + 8, 4),
            ),
            (
                "edge 3's annotations",
                nan_at(
                    Section::Edges,
                    3 * size_of::<EdgeRecord>() + 32 + 24 + 8 * 8,
                    8,
                ),
            ),
            (
                "transition 0's distance",
                nan_at(Section::Transitions, 16, 8),
            ),
            (
                "candidate 1's distance is NaN",
                nan_at(Section::Minima, 12 + 8, 4),
            ),
            (
                "edge 1 is inconsistent",
                Box::new(move |m, d| {
                    let r = section(m, Section::Edges);
                    let at = r.start + size_of::<EdgeRecord>();
                    d[at..at + 4].copy_from_slice(&9999u32.to_le_bytes());
                }),
            ),
            (
                "contacts name a leg",
                Box::new(move |m, d| d[section(m, Section::Contacts).start + 3] = 0x80),
            ),
            (
                "candidate 0 points outside the clips",
                Box::new(move |m, d| {
                    let r = section(m, Section::Minima);
                    d[r.start..r.start + 4].copy_from_slice(&u32::MAX.to_le_bytes());
                }),
            ),
            (
                "the Rotations section does not fit",
                Box::new(|m, _| m.sections[Section::Rotations as usize].0 += 4),
            ),
            (
                "the Edges section does not fit",
                Box::new(|m, _| m.edges += 1),
            ),
            (
                "the Channels section does not fit",
                Box::new(|m, _| m.clips[0].frames += 1),
            ),
            (
                "more frames than a graph can index",
                Box::new(|m, _| m.clips[0].frames = u64::MAX - 3),
            ),
            (
                "trajectory points for edges",
                Box::new(|m, _| m.sections[Section::Trajectories as usize].1 += 12 * 64),
            ),
            (
                "a glitch outside its frames",
                Box::new(|m, _| m.clips[1].glitches.push((3, 100_000))),
            ),
            ("6 sections, not 9", Box::new(|m, _| m.sections.truncate(6))),
            ("an analysis stride of 0", Box::new(|m, _| m.analysis = 0)),
        ];
        for (what, edit) in cases {
            let msg = refused(&tampered_v6(&g, |m, d| edit(m, d)));
            assert!(msg.contains(what), "{what}: {msg}");
        }
        // Untouched, it loads.
        assert!(from_bytes(&tampered_v6(&g, |_, _| {}), "ok").is_ok());
    }
}
