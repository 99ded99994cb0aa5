//! Frame distances and the motion graph.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use duet_core::body::fk;
use duet_core::body::floor::Floor;
use duet_core::distance::{self, Progress};
use duet_core::graph::locker::FootLock;
use duet_core::graph::{
    Edge, GraphClip, GraphParams, MeasureSpec, MotionGraph, Threshold, TransitionMethod,
};
use duet_core::{CoreError, Motion, graph_file};
use glam::Vec3;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::gil::EnterCore;
use crate::motion::PyMotion;

/// Global joint positions of frames `range` of a motion, frame-major.
fn positions(m: &Motion, start: usize, end: usize) -> Result<Vec<Vec3>, CoreError> {
    Ok(fk::forward_kinematics(&m.slice(start, end)?, false).positions)
}

/// Per-frame bit masks as a `(frames, legs)` bool array.
pub(crate) fn masks<'py>(
    py: Python<'py>,
    mask: &[u8],
    legs: usize,
) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let flat: Vec<bool> = mask
        .iter()
        .flat_map(|m| (0..legs).map(move |i| m & (1 << i) != 0))
        .collect();
    let arr = Array2::from_shape_vec((mask.len(), legs), flat)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(arr.into_pyarray(py))
}

fn check_frame(what: &str, f: isize, frames: usize) -> PyResult<usize> {
    usize::try_from(f)
        .ok()
        .filter(|&f| f < frames)
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "{what} {f} is outside the motion's {frames} frames"
            ))
        })
}

/// `(D, (x0, z0, theta))`, the distance and the placement of `b` (in the one placement order)
/// that aligns it, for the window starting at frame `i` of `a` and the window ending at
/// frame `j` of `b`, `window` frames long, with one weight per joint.
#[pyfunction]
pub fn frame_distance(
    py: Python<'_>,
    a: PyRef<'_, PyMotion>,
    i: isize,
    b: PyRef<'_, PyMotion>,
    j: isize,
    window: usize,
    weights: Vec<f64>,
) -> PyResult<(f64, (f64, f64, f64))> {
    let (ma, mb) = (a.inner.clone(), b.inner.clone());
    let i = check_frame("frame i", i, ma.num_frames())?;
    let j = check_frame("frame j", j, mb.num_frames())?;
    if ma.skeleton.num_joints() != mb.skeleton.num_joints() {
        return Err(PyValueError::new_err(format!(
            "the motions have {} and {} joints; distances compare the same skeleton",
            ma.skeleton.num_joints(),
            mb.skeleton.num_joints()
        )));
    }
    if window == 0 || i + window > ma.num_frames() || j + 1 < window {
        return Err(PyValueError::new_err(format!(
            "a {window}-frame window starting at frame {i} of a ({} frames) and one ending at \
             frame {j} of b ({} frames) do not fit",
            ma.num_frames(),
            mb.num_frames()
        )));
    }
    let al = py.enter(move || {
        let p = ma.skeleton.num_joints();
        let pa = positions(&ma, i, i + window)?;
        let pb = positions(&mb, j + 1 - window, j + 1)?;
        distance::frame_distance(&pa, 0, &pb, window - 1, p, &weights, window)
    })?;
    let f = al.floor;
    Ok((al.distance, (f.x0, f.z0, f.theta)))
}

/// The distance matrix of `a` against `b` (float64): element `(i, c)` is `D(a_i, b_{c+k-1})`.
#[pyfunction]
pub fn distance_matrix<'py>(
    py: Python<'py>,
    a: PyRef<'_, PyMotion>,
    b: PyRef<'_, PyMotion>,
    window: usize,
    weights: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (ma, mb) = (a.inner.clone(), b.inner.clone());
    let (rows, cols, data) = py.enter(move || {
        let p = ma.skeleton.num_joints();
        if mb.skeleton.num_joints() != p {
            return Err(CoreError::InvalidArgument(format!(
                "the motions have {p} and {} joints; distances compare the same skeleton",
                mb.skeleton.num_joints()
            )));
        }
        let pa = fk::forward_kinematics(&ma, false).positions;
        let pb = fk::forward_kinematics(&mb, false).positions;
        distance::distance_matrix(&pa, &pb, p, &weights, window, &Progress::default())
    })?;
    let arr = Array2::from_shape_vec((rows, cols), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(arr.into_pyarray(py))
}

/// The all-pairs pass alone, over clips laid end to end: local minima of the distance outside
/// the trivial band as `(M, 3)` float64 rows `(from frame, to frame, D)` (frames counted over
/// the clips in order), and the number of valid pairs compared. For analysis and benchmarks.
#[pyfunction]
pub fn transition_candidates<'py>(
    py: Python<'py>,
    motions: Vec<PyRef<'_, PyMotion>>,
    window: usize,
    weights: Vec<f64>,
    band: usize,
) -> PyResult<(Bound<'py, PyArray2<f64>>, u64)> {
    let ms: Vec<Arc<Motion>> = motions.iter().map(|m| m.inner.clone()).collect();
    let found = py.enter(move || {
        let p = ms.first().map_or(0, |m| m.skeleton.num_joints());
        if ms.iter().any(|m| m.skeleton.num_joints() != p) {
            return Err(CoreError::InvalidArgument(
                "every motion must have the same skeleton".into(),
            ));
        }
        let poses: Vec<Vec<Vec3>> = ms
            .iter()
            .map(|m| fk::forward_kinematics(m, false).positions)
            .collect();
        let views: Vec<&[Vec3]> = poses.iter().map(Vec::as_slice).collect();
        distance::transition_candidates(&views, p, &weights, window, band, &Progress::default())
    })?;
    let flat: Vec<f64> = found
        .minima
        .iter()
        .flat_map(|m| [f64::from(m.from), f64::from(m.to), f64::from(m.distance)])
        .collect();
    let arr = Array2::from_shape_vec((found.minima.len(), 3), flat)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((arr.into_pyarray(py), found.pairs))
}

/// The default distance weight of a joint, from its name.
#[pyfunction]
pub fn default_joint_weight(name: &str, is_root: bool) -> f64 {
    distance::default_joint_weight(name, is_root)
}

/// A motion graph built from a database: nodes, edges with their annotations, transitions.
/// Immutable. Its records cross as plain values (dicts of the record's fields, tuples in the
/// record's order); `pyengine.library.graph.MotionGraph`, a subclass, makes them records.
#[pyclass(name = "MotionGraph", module = "pyengine._core", frozen, subclass)]
pub struct PyMotionGraph {
    pub(crate) inner: Arc<MotionGraph>,
}

fn edge_kind(e: &Edge) -> &'static str {
    if e.transition.is_some() {
        "transition"
    } else {
        "clip"
    }
}

#[pymethods]
impl PyMotionGraph {
    /// Whether the graph keeps what its all-pairs search found, so that takes can be added
    /// to it (`extend_graph`); free graphs built by this version do.
    #[getter]
    fn extendable(&self) -> bool {
        self.inner.candidates.is_some() && self.inner.info.analysis == 1
    }

    /// The search ran on every `analysis_stride`-th frame (1: every frame), its minima
    /// refined at the full rate.
    #[getter]
    fn analysis_stride(&self) -> usize {
        self.inner.info.analysis
    }

    /// What the all-pairs search found (free graphs built by this version), else None.
    fn search_candidates(&self) -> Option<crate::search::PyCandidates> {
        self.inner
            .candidates
            .clone()
            .map(|inner| crate::search::PyCandidates { inner })
    }

    /// Number of nodes.
    #[getter]
    fn num_nodes(&self) -> usize {
        self.inner.nodes.len()
    }

    /// Number of edges (clip pieces and transitions).
    #[getter]
    fn num_edges(&self) -> usize {
        self.inner.edges.len()
    }

    /// Number of transitions kept.
    #[getter]
    fn num_transitions(&self) -> usize {
        self.inner.transitions.len()
    }

    /// Seconds per frame.
    #[getter]
    fn frame_time(&self) -> f64 {
        self.inner.frame_time
    }

    /// The graph's identity: the CRC-32 of its graph file's payload (the same for the same
    /// graph however it was made), which a show log stamps and a replay checks.
    fn identity(&self, py: Python<'_>) -> u32 {
        let g = self.inner.clone();
        py.detach(move || graph_file::identity(&g))
    }

    /// Window and blend length, frames.
    #[getter]
    fn window_frames(&self) -> usize {
        self.inner.info.window
    }

    /// Trivial band, frames.
    #[getter]
    fn band(&self) -> usize {
        self.inner.info.band
    }

    /// The distance threshold used (the definition's units: weighted squared meters).
    #[getter]
    fn threshold(&self) -> f64 {
        self.inner.info.threshold
    }

    /// The threshold rule asked for: `("absolute", value)`, `("quantile", fraction)` or
    /// `("coverage", share)`.
    #[getter]
    fn threshold_fields(&self) -> (&'static str, f64) {
        match self.inner.info.threshold_rule {
            Threshold::Absolute(v) => ("absolute", v),
            Threshold::Quantile(q) => ("quantile", q),
            Threshold::Coverage(c) => ("coverage", c),
        }
    }

    /// Frames per measure in a measure-synchronous graph, else None.
    #[getter]
    fn measure_frames(&self) -> Option<usize> {
        self.inner.info.measure_frames
    }

    /// Beats per measure in a measure-synchronous graph built from music, else None.
    #[getter]
    fn measure_beats(&self) -> Option<u32> {
        self.inner.info.measure_beats
    }

    /// Valid frame pairs compared.
    #[getter]
    fn pairs(&self) -> u64 {
        self.inner.info.pairs
    }

    /// Candidate transitions found (local minima, or boundary pairs in measure mode).
    #[getter]
    fn candidates(&self) -> usize {
        self.inner.info.candidates
    }

    /// Transitions under the threshold before pruning.
    #[getter]
    fn transitions_before_pruning(&self) -> usize {
        self.inner.info.transitions_before
    }

    /// What pruning to the largest strongly connected component removed:
    /// nodes, edges, transitions and database frames no kept edge plays.
    #[getter]
    fn pruned_fields<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.inner.info.pruned;
        let d = PyDict::new(py);
        d.set_item("nodes", p.nodes)?;
        d.set_item("edges", p.edges)?;
        d.set_item("transitions", p.transitions)?;
        d.set_item("frames", p.frames)?;
        Ok(d)
    }

    /// Per-joint weights of the distance.
    #[getter]
    fn weights(&self) -> Vec<f64> {
        self.inner.info.weights.clone()
    }

    /// Clip names, in database order.
    #[getter]
    fn clip_names(&self) -> Vec<String> {
        self.inner.clips.iter().map(|c| c.name.clone()).collect()
    }

    /// Each clip's dance style tag (None where it has none), in database order.
    #[getter]
    fn clip_styles(&self) -> Vec<Option<String>> {
        self.inner.clips.iter().map(|c| c.style.clone()).collect()
    }

    /// Joint names of the skeleton.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.skeleton.joint_names()
    }

    /// Frames of the database.
    #[getter]
    fn database_frames(&self) -> usize {
        self.inner.database_frames()
    }

    /// One clip's motion.
    fn clip_motion(&self, index: usize) -> PyResult<PyMotion> {
        let c = self.inner.clips.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "clip {index} does not exist; the graph has {} clips",
                self.inner.clips.len()
            ))
        })?;
        Ok(PyMotion::new(c.motion.clone(), c.name.clone()))
    }

    /// The legs foot locking holds, as `(hip, knee, ankle)` joint names (column `i` of every
    /// contact array is leg `i`).
    #[getter]
    fn legs(&self) -> Vec<(String, String, String)> {
        let name = |j: usize| self.inner.skeleton.joints[j].name.clone();
        self.inner
            .legs()
            .iter()
            .map(|l| (name(l.hip), name(l.knee), name(l.ankle)))
            .collect()
    }

    /// How transitions play: `"blend"` or `"inertialize"` (`TRANSITION_METHODS`).
    #[getter]
    fn transition_method(&self) -> &'static str {
        self.inner.info.transition.name()
    }

    /// The joint placed on the stage and read as the dancer's root: the root, or the joint
    /// carrying the translation and facing below a dummy root that never moves.
    #[getter]
    fn carrier(&self) -> String {
        self.inner.skeleton.joints[self.inner.carrier().joint]
            .name
            .clone()
    }

    /// Clip `index`'s foot contacts, `(frames, legs)` bool.
    fn contacts<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let c = self.inner.clips.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "clip {index} does not exist; the graph has {} clips",
                self.inner.clips.len()
            ))
        })?;
        masks(py, c.contacts(), self.inner.legs().len())
    }

    /// Edge `index`'s frames: `(blend (frames,) bool, contacts (frames, legs) bool)`, a blend
    /// frame's contacts being the feet planted in both of its source frames.
    #[allow(
        clippy::type_complexity,
        reason = "the tuple is the Python return value, spelled where it is built"
    )]
    fn edge_contacts<'py>(
        &self,
        py: Python<'py>,
        index: usize,
    ) -> PyResult<(Bound<'py, PyArray1<bool>>, Bound<'py, PyArray2<bool>>)> {
        let edge = self.inner.edges.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "edge {index} does not exist; the graph has {}",
                self.inner.edges.len()
            ))
        })?;
        let (blend, mask): (Vec<bool>, Vec<u8>) = (0..edge.frames as usize)
            .map(|p| self.inner.frame_contacts(index, p))
            .unzip();
        Ok((
            Array1::from_vec(blend).into_pyarray(py),
            masks(py, &mask, self.inner.legs().len())?,
        ))
    }

    /// Nodes as `(N, 2)` int64: clip index and frame.
    fn nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let flat: Vec<i64> = self
            .inner
            .nodes
            .iter()
            .flat_map(|n| [i64::from(n.clip), i64::from(n.frame)])
            .collect();
        let arr = Array2::from_shape_vec((self.inner.nodes.len(), 2), flat)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }

    /// Edges as `(E, 4)` int64: from node, to node, frames, transition index (-1 for none).
    fn edge_table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let flat: Vec<i64> = self
            .inner
            .edges
            .iter()
            .flat_map(|e| {
                [
                    i64::from(e.from),
                    i64::from(e.to),
                    i64::from(e.frames),
                    e.transition.map_or(-1, i64::from),
                ]
            })
            .collect();
        let arr = Array2::from_shape_vec((self.inner.edges.len(), 4), flat)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }

    /// Indices of the edges leaving a node.
    fn out_edges(&self, node: usize) -> PyResult<Vec<u32>> {
        if node >= self.inner.nodes.len() {
            return Err(PyValueError::new_err(format!(
                "node {node} does not exist; the graph has {} nodes",
                self.inner.nodes.len()
            )));
        }
        Ok(self.inner.out_edges(node as u32).collect())
    }

    /// One edge and its annotations: the fields of a `pyengine.records.Edge`.
    fn edge_fields<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let e = self.inner.edges.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "edge {index} does not exist; the graph has {} edges",
                self.inner.edges.len()
            ))
        })?;
        let a = &e.annotations;
        let d = PyDict::new(py);
        d.set_item("index", index)?;
        d.set_item("from_node", e.from)?;
        d.set_item("to_node", e.to)?;
        d.set_item("kind", edge_kind(e))?;
        d.set_item("transition", e.transition)?;
        d.set_item("clip", e.clip)?;
        d.set_item("tail", (e.tail.start, e.tail.end))?;
        d.set_item("align", placement(e.align))?;
        d.set_item("frames", e.frames)?;
        d.set_item("duration", a.duration)?;
        d.set_item(
            "displacement",
            (a.displacement[0], a.displacement[1], a.displacement[2]),
        )?;
        d.set_item("speed_mean", a.speed_mean)?;
        d.set_item("speed_max", a.speed_max)?;
        d.set_item("accel_mean", a.accel_mean)?;
        d.set_item("accel_max", a.accel_max)?;
        d.set_item(
            "head_end",
            a.head_end.iter().map(|&v| f64::from(v)).collect::<Vec<_>>(),
        )?;
        let traj: Vec<f32> = a.trajectory.iter().flatten().copied().collect();
        let arr = Array2::from_shape_vec((a.trajectory.len(), 3), traj)
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .into_pyarray(py);
        d.set_item("trajectory", arr)?;
        d.set_item("energy", a.energy)?;
        d.set_item("extension", a.extension)?;
        let q = self.inner.edge_qualities(index);
        let qd = PyDict::new(py);
        for (k, v) in duet_core::analysis::qualities::Qualities::NAMES
            .iter()
            .zip(q.to_array())
        {
            qd.set_item(k, v)?;
        }
        d.set_item("qualities", qd)?;
        Ok(d)
    }

    /// One transition: the fields of a `pyengine.records.Transition`.
    fn transition_fields<'py>(
        &self,
        py: Python<'py>,
        index: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = self.inner.transitions.get(index).ok_or_else(|| {
            PyValueError::new_err(format!(
                "transition {index} does not exist; the graph has {}",
                self.inner.transitions.len()
            ))
        })?;
        let d = PyDict::new(py);
        d.set_item("index", index)?;
        d.set_item("from_clip", t.from_clip)?;
        d.set_item("from_frame", t.from_frame)?;
        d.set_item("to_clip", t.to_clip)?;
        d.set_item("to_frame", t.to_frame)?;
        d.set_item("distance", t.distance)?;
        d.set_item("align", placement(t.align))?;
        Ok(d)
    }

    /// The motion of a walk: the edges played in order (each starting where the previous one
    /// ends), placed on the stage by the floor transform `start = (x0, z0, theta)` (default:
    /// as recorded), feet held as `foot_lock` says (default: the core's, as the engine plays it).
    #[pyo3(signature = (edges, start = None, foot_lock = None))]
    fn synthesize(
        &self,
        py: Python<'_>,
        edges: Vec<u32>,
        start: Option<(f64, f64, f64)>,
        foot_lock: Option<&str>,
    ) -> PyResult<PyMotion> {
        let (x0, z0, theta) = start.unwrap_or((0.0, 0.0, 0.0));
        let g = self.inner.clone();
        let floor = Floor { theta, x0, z0 };
        let feet = foot_lock.map_or(Ok(FootLock::default()), crate::sim::foot_lock)?;
        let m = py.enter(move || g.synthesize(&edges, floor, feet))?;
        Ok(PyMotion::new(m, "<walk>".to_string()))
    }

    /// A view of `graph`: the same graph, shared (what a subclass is made from).
    #[new]
    fn new(graph: PyRef<'_, PyMotionGraph>) -> Self {
        PyMotionGraph {
            inner: graph.inner.clone(),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "<MotionGraph {} nodes, {} edges, {} transitions>",
            self.inner.nodes.len(),
            self.inner.edges.len(),
            self.inner.transitions.len()
        )
    }
}

/// A floor placement as `(x, z, heading)`: the one order (`pyengine.records.Placement`).
fn placement(f: Floor) -> (f64, f64, f64) {
    (f.x0, f.z0, f.theta)
}

/// Write a graph file atomically (temporary file, then rename).
#[pyfunction]
pub fn save_graph(py: Python<'_>, graph: PyRef<'_, PyMotionGraph>, path: PathBuf) -> PyResult<()> {
    let g = graph.inner.clone();
    py.enter(move || graph_file::save(&g, &path))
}

/// A graph file's bytes.
#[pyfunction]
pub fn dumps_graph<'py>(py: Python<'py>, graph: PyRef<'_, PyMotionGraph>) -> Bound<'py, PyBytes> {
    let g = graph.inner.clone();
    let bytes = py.detach(move || graph_file::to_bytes(&g));
    PyBytes::new(py, &bytes)
}

/// Read a graph file.
#[pyfunction]
pub fn load_graph(py: Python<'_>, path: PathBuf) -> PyResult<PyMotionGraph> {
    let g = py.enter(move || graph_file::load(&path))?;
    Ok(PyMotionGraph { inner: Arc::new(g) })
}

/// A graph from a graph file's bytes; `name` appears in error messages.
#[pyfunction]
#[pyo3(signature = (data, name = "<bytes>"))]
pub fn loads_graph(py: Python<'_>, data: &[u8], name: &str) -> PyResult<PyMotionGraph> {
    let (data, name) = (data.to_vec(), name.to_string());
    let g = py.enter(move || graph_file::from_bytes(&data, &name))?;
    Ok(PyMotionGraph { inner: Arc::new(g) })
}

/// Build a graph. `clips` are `(name, Motion)` on one skeleton and frame rate, in meters.
/// `threshold` is `("absolute", D)`, `("quantile", q)` or `("coverage", share)`; `measure` is
/// `(frames per measure, beats per measure or None, first downbeat frame of each clip)`;
/// `transition` one of `TRANSITION_METHODS`; `carrier` the joint index the database names as
/// carrying the body (None: detected); `styles` each clip's style tag (None: untagged);
/// `candidates` the whole matrix's, when the search ran elsewhere (`PairSearch` blocks,
/// merged and mirrored); `analysis` the stride of a coarse search (1: every frame).
/// `progress(done, total, stage name)` is called
/// about ten times a second from the calling thread; Ctrl-C stops the build.
#[pyfunction]
#[pyo3(signature = (
    clips, window, weights, threshold, band, measure = None, progress = None,
    transition = "blend", carrier = None, styles = None, candidates = None, analysis = 1
))]
#[allow(
    clippy::too_many_arguments,
    reason = "one argument per build parameter, as the Python wrapper passes them"
)]
pub fn build_graph(
    py: Python<'_>,
    clips: Vec<(String, PyRef<'_, PyMotion>)>,
    window: usize,
    weights: Vec<f64>,
    threshold: (String, f64),
    band: usize,
    measure: Option<(usize, Option<u32>, Vec<usize>)>,
    progress: Option<Bound<'_, PyAny>>,
    transition: &str,
    carrier: Option<usize>,
    styles: Option<Vec<Option<String>>>,
    candidates: Option<PyRef<'_, crate::search::PyCandidates>>,
    analysis: usize,
) -> PyResult<PyMotionGraph> {
    let transition = TransitionMethod::from_name(transition).ok_or_else(|| {
        PyValueError::new_err(format!(
            "unknown transition method '{transition}'; choose one of {}",
            TransitionMethod::NAMES.join(", ")
        ))
    })?;
    let rule = match threshold.0.as_str() {
        "absolute" => Threshold::Absolute(threshold.1),
        "quantile" => Threshold::Quantile(threshold.1),
        "coverage" => Threshold::Coverage(threshold.1),
        other => {
            return Err(PyValueError::new_err(format!(
                "threshold rule {other:?}: expected 'absolute', 'quantile' or 'coverage'"
            )));
        }
    };
    let params = GraphParams {
        window,
        weights,
        threshold: rule,
        band,
        measure: measure.map(|(frames, beats, first_downbeat)| MeasureSpec {
            frames,
            beats,
            first_downbeat,
        }),
        transition,
        carrier,
        analysis,
    };
    let clips = graph_clips(py, &clips, styles)?;
    let found = candidates.map(|c| (*c.inner).clone());
    let graph = with_progress(py, progress.as_ref(), |state| {
        MotionGraph::build_with(clips, &params, found, state)
    })?;
    Ok(PyMotionGraph {
        inner: Arc::new(graph),
    })
}

/// The core's clips from `(name, motion)` pairs and their style tags (none: untagged).
fn graph_clips(
    py: Python<'_>,
    clips: &[(String, PyRef<'_, PyMotion>)],
    styles: Option<Vec<Option<String>>>,
) -> PyResult<Vec<GraphClip>> {
    let styles = styles.unwrap_or_else(|| vec![None; clips.len()]);
    if styles.len() != clips.len() {
        return Err(PyValueError::new_err(format!(
            "{} style tags for {} clips",
            styles.len(),
            clips.len()
        )));
    }
    let owned: Vec<(String, duet_core::Motion, Option<String>)> = clips
        .iter()
        .zip(styles)
        .map(|((n, m), s)| (n.clone(), (*m.inner).clone(), s))
        .collect();
    // Each clip's FK, contacts, qualities and glitches are its own: on every core, without
    // the GIL (sequential, they were a tenth of a 30 fps salsa build).
    Ok(py.detach(|| {
        use rayon::prelude::*;
        owned
            .into_par_iter()
            .map(|(n, m, s)| GraphClip::new(n, m).with_style(s))
            .collect()
    }))
}

/// Run a graph job on a worker thread, reporting `(done, total, stage)` to `progress` every
/// 100 ms; Ctrl-C (or an exception from the callback) cancels it.
fn with_progress(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    job: impl FnOnce(&Progress) -> Result<MotionGraph, CoreError> + Send,
) -> PyResult<MotionGraph> {
    let state = Progress::default();
    std::thread::scope(|s| -> PyResult<MotionGraph> {
        let worker = s.spawn(|| job(&state));
        let stop = |e: PyErr| {
            state.cancel.store(true, Ordering::Relaxed);
            e
        };
        let report = |cb: &Bound<'_, PyAny>| -> PyResult<()> {
            let done = state.done.load(Ordering::Relaxed);
            let total = state.total.load(Ordering::Relaxed);
            let stage = state.stage.load(Ordering::Relaxed);
            let name = duet_core::graph::BuildStage::NAMES
                .get(usize::from(stage))
                .copied()
                .unwrap_or("building");
            cb.call1((done, total, name)).map(|_| ())
        };
        while !worker.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(100)));
            py.check_signals().map_err(stop)?;
            if let Some(cb) = progress {
                report(cb).map_err(stop)?;
            }
        }
        let graph = worker
            .join()
            .map_err(|_| PyValueError::new_err("internal error: the graph build panicked"))?
            .map_err(crate::error::to_py)?; // in a scope that returns PyResult
        // The last word is the finished state, however short the build (a bar ends at 100%).
        if let Some(cb) = progress {
            report(cb)?;
        }
        Ok(graph)
    })
}

/// `graph` with `clips` added (see the core's `MotionGraph::extend`): the graph a full
/// build of all the clips gives, searching only the new pairs. `progress` as for
/// `build_graph`.
#[pyfunction]
#[pyo3(signature = (graph, clips, styles=None, progress=None))]
pub fn extend_graph(
    py: Python<'_>,
    graph: PyRef<'_, PyMotionGraph>,
    clips: Vec<(String, PyRef<'_, PyMotion>)>,
    styles: Option<Vec<Option<String>>>,
    progress: Option<Bound<'_, PyAny>>,
) -> PyResult<PyMotionGraph> {
    let old = graph.inner.clone();
    let clips = graph_clips(py, &clips, styles)?;
    let extended = with_progress(py, progress.as_ref(), |state| old.extend(clips, state))?;
    Ok(PyMotionGraph {
        inner: Arc::new(extended),
    })
}
