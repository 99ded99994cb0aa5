//! `Motion` and the BVH functions.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use duet_core::body::fk;
use duet_core::units::{guess_units, rest_height};
use duet_core::{CoreError, Motion, bvh};
use glam::{Quat, Vec3};
use numpy::ndarray::{Array, Array2, Array3, ArrayView2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::gil::EnterCore;

/// One clip of motion-capture data: a skeleton, a frame time and the channel values of
/// every frame. Immutable; methods that change it return a new `Motion`.
#[pyclass(name = "Motion", module = "pyengine._core", frozen)]
pub struct PyMotion {
    pub(crate) inner: Arc<Motion>,
    source: String,
}

impl PyMotion {
    pub(crate) fn new(inner: Motion, source: String) -> Self {
        PyMotion {
            inner: Arc::new(inner),
            source,
        }
    }

    fn derived(&self, inner: Motion) -> PyMotion {
        PyMotion::new(inner, self.source.clone())
    }
}

/// `(outer, inner, N)` float32 array from glam vectors, reusing the allocation when it can.
fn flat_array<T: bytemuck::Pod>(
    v: Vec<T>,
    outer: usize,
    inner: usize,
    n: usize,
) -> PyResult<Array3<f32>> {
    let flat: Vec<f32> = bytemuck::allocation::try_cast_vec(v)
        .unwrap_or_else(|(_, v): (_, Vec<T>)| bytemuck::cast_slice(&v).to_vec());
    Array::from_shape_vec((outer, inner, n), flat).map_err(|e| PyValueError::new_err(e.to_string()))
}

fn vec3s_to_array(v: Vec<Vec3>, outer: usize, inner: usize) -> PyResult<Array3<f32>> {
    flat_array(v, outer, inner, 3)
}

fn quats_to_array(v: Vec<Quat>, outer: usize, inner: usize) -> PyResult<Array3<f32>> {
    flat_array(v, outer, inner, 4)
}

#[pymethods]
impl PyMotion {
    /// ROOT and JOINT names in file order (End Sites excluded).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.skeleton.joint_names()
    }

    /// Parent index of every joint, -1 for the root.
    #[getter]
    fn parents<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        self.inner.skeleton.parents().into_pyarray(py)
    }

    /// Joint OFFSETs `(J, 3)` in the motion's units.
    #[getter]
    fn offsets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let j = &self.inner.skeleton.joints;
        let flat: Vec<f64> = j.iter().flat_map(|j| j.offset.to_array()).collect();
        Ok(Array2::from_shape_vec((j.len(), 3), flat)
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .into_pyarray(py))
    }

    /// Each joint's channel names in file order, e.g. `["Zrotation", "Xrotation", "Yrotation"]`.
    #[getter]
    fn joint_channels(&self) -> Vec<Vec<String>> {
        self.inner
            .skeleton
            .joints
            .iter()
            .map(|j| j.channels.iter().map(|c| c.name()).collect())
            .collect()
    }

    /// Parent joint index of every End Site.
    #[getter]
    fn end_site_parents<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        self.inner
            .skeleton
            .end_sites
            .iter()
            .map(|e| i32::try_from(e.parent).unwrap_or(i32::MAX))
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// End Site OFFSETs `(E, 3)` from their parent joints.
    #[getter]
    fn end_site_offsets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let e = &self.inner.skeleton.end_sites;
        let flat: Vec<f64> = e.iter().flat_map(|e| e.offset.to_array()).collect();
        Ok(Array2::from_shape_vec((e.len(), 3), flat)
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .into_pyarray(py))
    }

    /// Seconds between frames, as the file says.
    #[getter]
    fn frame_time(&self) -> f64 {
        self.inner.frame_time
    }

    /// Frames per second, `1 / frame_time` (for display).
    #[getter]
    fn fps(&self) -> f64 {
        1.0 / self.inner.frame_time
    }

    /// Number of frames.
    #[getter]
    fn num_frames(&self) -> usize {
        self.inner.num_frames()
    }

    /// Number of joints (End Sites excluded).
    #[getter]
    fn num_joints(&self) -> usize {
        self.inner.skeleton.num_joints()
    }

    /// Seconds from the first to the last frame.
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration()
    }

    /// Where the motion came from (a path, or a name given to `loads_bvh`).
    #[getter]
    fn source(&self) -> &str {
        &self.source
    }

    /// Channel values `(F, C)` in degrees and file units: a read-only view, no copy.
    #[getter]
    fn channels<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = &slf.get().inner;
        let view = ArrayView2::from_shape((m.num_frames(), m.num_channels()), m.channels())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        // SAFETY: the array borrows the `Vec` inside `slf`'s `Arc<Motion>`, which is never
        // mutated (the class is frozen, the Motion immutable) and lives as long as `slf`,
        // which numpy keeps alive as the array's base object.
        #[allow(unsafe_code, reason = "a zero-copy read-only view; see SAFETY")]
        let arr = unsafe { PyArray2::borrow_from_array(&view, slf.clone().into_any()) };
        arr.readwrite().make_nonwriteable();
        Ok(arr)
    }

    /// World joint positions `(F, J, 3)` float32, in the motion's units.
    fn global_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let m = Arc::clone(&self.inner);
        let pose = py.enter(move || Ok(fk::forward_kinematics(&m, false)))?;
        Ok(vec3s_to_array(
            pose.positions,
            self.inner.num_frames(),
            self.inner.skeleton.num_joints(),
        )?
        .into_pyarray(py))
    }

    /// World End Site positions `(F, E, 3)` float32.
    fn end_site_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let m = Arc::clone(&self.inner);
        let pose = py.enter(move || Ok(fk::forward_kinematics(&m, false)))?;
        Ok(vec3s_to_array(
            pose.end_sites,
            self.inner.num_frames(),
            self.inner.skeleton.end_sites.len(),
        )?
        .into_pyarray(py))
    }

    /// World joint rotations `(F, J, 4)` xyzw float32.
    fn global_rotations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let m = Arc::clone(&self.inner);
        let pose = py.enter(move || Ok(fk::forward_kinematics(&m, true)))?;
        Ok(quats_to_array(
            pose.rotations,
            self.inner.num_frames(),
            self.inner.skeleton.num_joints(),
        )?
        .into_pyarray(py))
    }

    /// Local joint rotations `(F, J, 4)` xyzw float32, from each joint's Euler channels.
    fn local_rotations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let m = Arc::clone(&self.inner);
        let q = py.enter(move || Ok(m.local_rotations()))?;
        Ok(
            quats_to_array(q, self.inner.num_frames(), self.inner.skeleton.num_joints())?
                .into_pyarray(py),
        )
    }

    /// Local joint translations `(F, J, 3)` float64: OFFSETs with position channels applied.
    fn local_translations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let m = Arc::clone(&self.inner);
        let t = py.enter(move || Ok(m.local_translations()))?;
        let flat: Vec<f64> = t.iter().flat_map(glam::DVec3::to_array).collect();
        Ok(Array::from_shape_vec(
            (self.inner.num_frames(), self.inner.skeleton.num_joints(), 3),
            flat,
        )
        .map_err(|e| PyValueError::new_err(e.to_string()))?
        .into_pyarray(py))
    }

    /// The same motion with every length multiplied by `factor`.
    fn scaled(&self, py: Python<'_>, factor: f64) -> PyResult<PyMotion> {
        let m = Arc::clone(&self.inner);
        Ok(self.derived(py.enter(move || m.scaled(factor))?))
    }

    /// The motion resampled to `frame_time` seconds (slerp for rotations).
    fn resampled(&self, py: Python<'_>, frame_time: f64) -> PyResult<PyMotion> {
        let m = Arc::clone(&self.inner);
        Ok(self.derived(py.enter(move || m.resampled(frame_time))?))
    }

    /// Frames `start` to `stop` (exclusive) as a new motion.
    fn slice(&self, start: usize, stop: usize) -> crate::error::Result<PyMotion> {
        Ok(self.derived(self.inner.slice(start, stop)?))
    }

    /// This motion on `reference`'s skeleton: joints reordered (and renamed by `rename`, a
    /// mapping from this motion's names to the reference's), rotations rewritten in the
    /// reference's channel orders; this clip's bone lengths are kept.
    #[pyo3(signature = (reference, rename=None))]
    fn conformed(
        &self,
        py: Python<'_>,
        reference: &PyMotion,
        rename: Option<HashMap<String, String>>,
    ) -> PyResult<PyMotion> {
        let (m, r) = (Arc::clone(&self.inner), Arc::clone(&reference.inner));
        let rename = rename.unwrap_or_default();
        Ok(self.derived(py.enter(move || m.conformed(&r.skeleton, &rename))?))
    }

    /// Whether `other` has the same joint names, parents and channel layouts.
    fn same_skeleton_layout(&self, other: &PyMotion) -> bool {
        let (a, b) = (&self.inner.skeleton.joints, &other.inner.skeleton.joints);
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| x.name == y.name && x.parent == y.parent && x.channels == y.channels)
    }

    /// Capture glitches of this motion (in meters): `(speed limit m/s, [(start, end, joint,
    /// speed)])`, each the frames `start..end` to leave out because `joint` moved at `speed`.
    #[allow(
        clippy::type_complexity,
        reason = "the tuple is the Python return value"
    )]
    fn glitches(&self, py: Python<'_>) -> (f64, Vec<(usize, usize, String, f64)>) {
        let (limit, found) = py.detach(|| duet_core::analysis::glitch::find_glitches(&self.inner));
        let names = &self.inner.skeleton.joints;
        let list = found
            .into_iter()
            .map(|g| {
                (
                    g.frames.start,
                    g.frames.end,
                    names[g.joint].name.clone(),
                    g.speed,
                )
            })
            .collect();
        (limit, list)
    }

    /// Foot contacts by the core's rule (`FOOT_RULE`, in meters: a database clip):
    /// `(legs as (hip, knee, ankle) names, (frames, legs) bool)`.
    #[allow(
        clippy::type_complexity,
        reason = "the tuple is the Python return value"
    )]
    fn foot_contacts<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Vec<(String, String, String)>,
        Bound<'py, numpy::PyArray2<bool>>,
    )> {
        let (legs, mask) =
            py.detach(|| duet_core::analysis::contacts::motion_contacts(&self.inner));
        let names = &self.inner.skeleton.joints;
        let name = |j: usize| names[j].name.clone();
        Ok((
            legs.iter()
                .map(|l| (name(l.hip), name(l.knee), name(l.ankle)))
                .collect(),
            crate::graph::masks(py, &mask, legs.len())?,
        ))
    }

    /// Claps of this motion (in meters: a database clip), the core's rule: `{times (seconds),
    /// count_in ((first, end) indices into times, or None), bpm, first_downbeat}`.
    fn claps<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let c = py.detach(|| duet_core::analysis::claps::find_claps(&self.inner));
        let d = pyo3::types::PyDict::new(py);
        d.set_item("times", c.times)?;
        d.set_item("count_in", c.count_in.map(|r| (r.start, r.end)))?;
        d.set_item("bpm", c.bpm)?;
        d.set_item("first_downbeat", c.first_downbeat)?;
        Ok(d)
    }

    /// Height of the rest pose (OFFSETs only), in the motion's units.
    fn rest_height(&self) -> f64 {
        rest_height(&self.inner.skeleton)
    }

    /// Per frame, the qualities of movement (F, Q), in `QUALITY_NAMES`' order: the body's
    /// size its rest height, its pelvis the carrier joint (no smoothing).
    fn qualities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = &self.inner;
        let root = duet_core::body::motion::carrier_joint(&[m]);
        let body = duet_core::analysis::qualities::Body::of_skeleton(&m.skeleton, root);
        let j = m.skeleton.num_joints();
        let out: Vec<f64> = py.detach(|| {
            let pos = duet_core::body::fk::forward_kinematics(m, false).positions;
            duet_core::analysis::qualities::take_qualities(&body, &pos, j, m.frame_time)
                .iter()
                .flat_map(duet_core::analysis::qualities::Qualities::to_array)
                .collect()
        });
        let n = duet_core::analysis::qualities::Qualities::COUNT;
        numpy::ndarray::Array2::from_shape_vec((out.len() / n, n), out)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// The unit decided from the figure's standing height over the take: `"m"`, `"cm"`,
    /// `"in"`, or `None` when no unit, or more than one, gives a human size (see
    /// `unit_guess` for the reasoning).
    fn detect_units(&self) -> Option<&'static str> {
        guess_units(&self.inner)
            .unit
            .map(duet_core::units::Unit::name)
    }

    /// The unit decision in full: `{"unit", "height", "plausible", "reasoning"}`.
    fn unit_guess<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let g = py.detach(|| guess_units(&self.inner));
        let d = pyo3::types::PyDict::new(py);
        d.set_item("unit", g.unit.map(duet_core::units::Unit::name))?;
        d.set_item("height", g.height)?;
        let names: Vec<&str> = g.plausible.iter().map(|u| u.name()).collect();
        d.set_item("plausible", names)?;
        d.set_item("reasoning", g.reasoning)?;
        Ok(d)
    }

    fn __len__(&self) -> usize {
        self.inner.num_frames()
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<PyMotion>()
            .is_ok_and(|o| *o.get().inner == *self.inner)
    }

    #[allow(clippy::unused_self, reason = "Python's protocol: __hash__ takes self")]
    fn __hash__(&self) -> PyResult<isize> {
        Err(pyo3::exceptions::PyTypeError::new_err(
            "Motion is not hashable",
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Motion(source={:?}, joints={}, frames={}, frame_time={})",
            self.source,
            self.inner.skeleton.num_joints(),
            self.inner.num_frames(),
            self.inner.frame_time
        )
    }
}

/// Read a BVH file.
/// The joint that carries the body's translation and facing in `motions` (one skeleton):
/// the root, or below a dummy root that never moves (see the core's `carrier_joint`).
#[pyfunction]
pub fn carrier_joint(motions: Vec<PyRef<'_, PyMotion>>) -> PyResult<usize> {
    if let Some((i, _)) = motions
        .iter()
        .enumerate()
        .find(|(_, m)| !m.same_skeleton_layout(&motions[0]))
    {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "motion {i} has another skeleton than motion 0"
        )));
    }
    let refs: Vec<&duet_core::Motion> = motions.iter().map(|m| &*m.inner).collect();
    Ok(duet_core::body::motion::carrier_joint(&refs))
}

/// A length unit by name (`m`, `cm`, `mm`, `in` or a long name such as `centimetres`):
/// `(canonical name, meters per unit)`.
#[pyfunction]
pub fn unit_to_meters(name: &str) -> PyResult<(&'static str, f64)> {
    use duet_core::units::Unit;
    let u = Unit::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = Unit::ALL.iter().map(|u| u.name()).collect();
        PyValueError::new_err(format!(
            "unknown unit '{name}': expected one of {} (or a long name such as centimeters)",
            known.join(", ")
        ))
    })?;
    Ok((u.name(), u.to_meters()))
}

#[pyfunction]
pub fn load_bvh(py: Python<'_>, path: PathBuf) -> PyResult<PyMotion> {
    let source = path.display().to_string();
    let m = py.enter(move || bvh::read_file(&path))?;
    Ok(PyMotion::new(m, source))
}

/// Read many BVH files in parallel; raises the error of the first bad file (in the given order).
#[pyfunction]
pub fn load_bvh_many(py: Python<'_>, paths: Vec<PathBuf>) -> PyResult<Vec<PyMotion>> {
    use rayon::prelude::*;
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    let motions = py.enter(move || {
        paths
            .par_iter()
            .map(|p| bvh::read_file(p))
            .collect::<Result<Vec<_>, CoreError>>()
    })?;
    Ok(motions
        .into_iter()
        .zip(names)
        .map(|(m, n)| PyMotion::new(m, n))
        .collect())
}

/// Parse BVH text (`str` or `bytes`); `name` (default `<string>`) is used in error messages.
#[pyfunction]
#[pyo3(signature = (text, name=None))]
pub fn loads_bvh(
    py: Python<'_>,
    text: &Bound<'_, PyAny>,
    name: Option<String>,
) -> PyResult<PyMotion> {
    let name = name.unwrap_or_else(|| "<string>".to_string());
    let bytes: Vec<u8> = if let Ok(s) = text.extract::<String>() {
        s.into_bytes()
    } else {
        text.extract::<Vec<u8>>()?
    };
    let n = name.clone();
    let m = py.enter(move || Ok(bvh::parse(&bytes, &n)?))?;
    Ok(PyMotion::new(m, name))
}

/// Write `motion` to `path` (atomically: a temporary file, then a rename).
#[pyfunction]
pub fn save_bvh(py: Python<'_>, motion: &PyMotion, path: PathBuf) -> PyResult<()> {
    let m = Arc::clone(&motion.inner);
    py.enter(move || bvh::write_file(&m, &path))
}

/// BVH text of `motion`.
#[pyfunction]
pub fn dumps_bvh(py: Python<'_>, motion: &PyMotion) -> PyResult<String> {
    let m = Arc::clone(&motion.inner);
    py.enter(move || Ok(bvh::write(&m)))
}

/// Parents as indices before their child (-1 for a root), or `ValueError` naming the joint.
pub fn parent_list(parents: &[i64]) -> PyResult<Vec<Option<usize>>> {
    parents
        .iter()
        .enumerate()
        .map(|(j, &p)| match usize::try_from(p) {
            Err(_) if p < 0 => Ok(None),
            Ok(p) if p < j => Ok(Some(p)),
            _ => Err(PyValueError::new_err(format!(
                "parents[{j}] = {p}: every parent must come before its child (or be -1)"
            ))),
        })
        .collect()
}

/// FK from local rotations `(F, J, 4)` xyzw and translations `(F, J, 3)` float32, with
/// `parents` (-1 for roots, each parent before its children). Returns world positions
/// `(F, J, 3)` and rotations `(F, J, 4)`.
#[pyfunction]
#[allow(
    clippy::type_complexity,
    reason = "the tuple is the Python return value, spelled where it is built"
)]
pub fn forward_kinematics<'py>(
    py: Python<'py>,
    parents: Vec<i64>,
    rotations: PyReadonlyArray3<'py, f32>,
    translations: PyReadonlyArray3<'py, f32>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray3<f32>>)> {
    let jn = parents.len();
    let (rs, ts) = (rotations.shape().to_vec(), translations.shape().to_vec());
    if rs[1] != jn || rs[2] != 4 || ts != [rs[0], jn, 3] {
        return Err(PyValueError::new_err(format!(
            "expected rotations (F, {jn}, 4) and translations (F, {jn}, 3), got {rs:?} and {ts:?}"
        )));
    }
    let par = parent_list(&parents)?;
    let frames = rs[0];
    let r: Vec<Quat> = rotations
        .as_array()
        .as_standard_layout()
        .as_slice()
        .map_or_else(Vec::new, |s| bytemuck::cast_slice(s).to_vec());
    let t: Vec<Vec3> = translations
        .as_array()
        .as_standard_layout()
        .as_slice()
        .map_or_else(Vec::new, |s| bytemuck::cast_slice(s).to_vec());
    let (pos, rot) = py.detach(move || fk::forward_kinematics_local(&par, &r, &t));
    Ok((
        vec3s_to_array(pos, frames, jn)?.into_pyarray(py),
        quats_to_array(rot, frames, jn)?.into_pyarray(py),
    ))
}

/// The side a joint is on from its name, the core's one rule: `(left, the rest in lower case)`,
/// or None.
#[pyfunction]
pub fn joint_side(name: &str) -> Option<(bool, String)> {
    duet_core::body::joints::side(name)
}
