//! The core's streaming BVH writer (`duet_core::bvh::StreamWriter`): the one writer every
//! recording goes through (the performer, the virtual dancer, the default data), and the
//! global-to-local conversion recorders need.

use std::path::PathBuf;

use duet_core::body::fk;
use duet_core::body::skeleton::Skeleton;
use duet_core::bvh::{self, StreamWriter};
use glam::{DQuat, DVec3, Quat, Vec3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::motion::{PyMotion, parent_list};

fn rows<const N: usize>(
    what: &str,
    a: &PyReadonlyArray2<'_, f64>,
    n: usize,
) -> PyResult<Vec<[f64; N]>> {
    let shape = a.shape();
    if shape != [n, N] {
        return Err(PyValueError::new_err(format!(
            "{what} must be ({n}, {N}), got {shape:?}"
        )));
    }
    Ok(a.as_array()
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|k| r[k]))
        .collect())
}

/// An End Site as Python gives it: `(bone, (x, y, z))`.
type EndSiteArg = (usize, (f64, f64, f64));

/// A BVH file written frame by frame: complete on disk after every frame, never holding a
/// non-finite value (such a frame raises `ValueError` and nothing is written).
#[pyclass(name = "BvhWriter", module = "pyengine._core")]
pub struct PyBvhWriter {
    inner: Option<StreamWriter>,
    path: PathBuf,
    /// The frame count once closed.
    closed_frames: usize,
}

impl PyBvhWriter {
    fn open(path: PathBuf, skeleton: Skeleton, frame_time: f64) -> crate::error::Result<Self> {
        let inner = StreamWriter::create(&path, skeleton, frame_time)?;
        Ok(PyBvhWriter {
            inner: Some(inner),
            path,
            closed_frames: 0,
        })
    }

    fn writer(&mut self) -> PyResult<&mut StreamWriter> {
        self.inner.as_mut().ok_or_else(|| {
            PyValueError::new_err(format!("{}: the recording is closed", self.path.display()))
        })
    }
}

#[pymethods]
impl PyBvhWriter {
    /// Record on the skeleton of `like` (its channel layout kept) at `frame_time` (default:
    /// `like`'s).
    #[new]
    #[pyo3(signature = (path, like, frame_time = None))]
    fn new(
        path: PathBuf,
        like: PyRef<'_, PyMotion>,
        frame_time: Option<f64>,
    ) -> crate::error::Result<Self> {
        let m = &like.inner;
        Self::open(path, m.skeleton.clone(), frame_time.unwrap_or(m.frame_time))
    }

    /// Record bones in the layout recorders write (root: position and ZXY rotation channels,
    /// the others ZXY rotations): `names`, `parents` (-1 for the root, joint 0), `offsets`
    /// (J, 3) from the parent, End Sites as `(bone, (x, y, z))`.
    #[staticmethod]
    #[pyo3(signature = (path, names, parents, offsets, frame_time, end_sites = None))]
    fn from_bones(
        path: PathBuf,
        names: Vec<String>,
        parents: Vec<i64>,
        offsets: PyReadonlyArray2<'_, f64>,
        frame_time: f64,
        end_sites: Option<Vec<EndSiteArg>>,
    ) -> crate::error::Result<Self> {
        let par = parent_list(&parents)?;
        let off: Vec<DVec3> = rows::<3>("offsets", &offsets, names.len())?
            .into_iter()
            .map(DVec3::from_array)
            .collect();
        let ends: Vec<(usize, DVec3)> = end_sites
            .unwrap_or_default()
            .into_iter()
            .map(|(j, (x, y, z))| (j, DVec3::new(x, y, z)))
            .collect();
        let sk = Skeleton::from_bones(&names, &par, &off, &ends)?;
        Self::open(path, sk, frame_time)
    }

    /// Append whole frames of channel values `(n, channels)` in the skeleton's order.
    fn append_channels(
        &mut self,
        py: Python<'_>,
        values: PyReadonlyArray2<'_, f64>,
    ) -> crate::error::Result<()> {
        let w = self.writer()?;
        let c = w.skeleton().num_channels();
        if values.shape()[1] != c {
            return Err(PyValueError::new_err(format!(
                "frames of this skeleton have {c} channels, got {:?}",
                values.shape()
            ))
            .into());
        }
        let flat: Vec<f64> = values.as_array().iter().copied().collect();
        Ok(py.detach(|| w.append_channels(&flat))?)
    }

    /// Append one frame from local rotations (J, 4) xyzw and translations (J, 3) (they fill
    /// the position channels), after `repeat_last` copies of the previous frame (lost frames).
    #[pyo3(signature = (rotations, translations, repeat_last = 0))]
    fn append_local(
        &mut self,
        rotations: PyReadonlyArray2<'_, f64>,
        translations: PyReadonlyArray2<'_, f64>,
        repeat_last: usize,
    ) -> crate::error::Result<()> {
        let w = self.writer()?;
        let n = w.skeleton().num_joints();
        let rot: Vec<DQuat> = rows::<4>("rotations", &rotations, n)?
            .into_iter()
            .map(|q| DQuat::from_array(q).normalize())
            .collect();
        let tr: Vec<DVec3> = rows::<3>("translations", &translations, n)?
            .into_iter()
            .map(DVec3::from_array)
            .collect();
        Ok(w.append_local(&rot, &tr, repeat_last)?)
    }

    /// Frames in the file.
    #[getter]
    fn frames(&self) -> usize {
        self.inner
            .as_ref()
            .map_or(self.closed_frames, StreamWriter::frames)
    }

    /// Why appending stopped (a write failed: the file keeps its whole frames), or None.
    #[getter]
    fn failed(&self) -> Option<String> {
        self.inner
            .as_ref()
            .and_then(|w| w.failed().map(str::to_owned))
    }

    /// The file.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Sync the file to disk and close it (idempotent); later appends raise.
    fn close(&mut self) -> crate::error::Result<()> {
        if let Some(mut w) = self.inner.take() {
            self.closed_frames = w.finish()?;
        }
        Ok(())
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    #[pyo3(signature = (*_exc))]
    fn __exit__(&mut self, _exc: &Bound<'_, pyo3::types::PyTuple>) -> crate::error::Result<()> {
        self.close()
    }
}

/// Make a recording cut short by a hard kill load again; returns its frame count.
#[pyfunction]
pub fn repair_bvh(py: Python<'_>, path: PathBuf) -> crate::error::Result<usize> {
    Ok(py.detach(|| bvh::repair(&path))?)
}

/// Local rotations (J, 4) xyzw and translations (J, 3) of one frame from global positions
/// and rotations: the inverse of `forward_kinematics`.
#[pyfunction]
#[allow(
    clippy::type_complexity,
    reason = "the tuple is the Python return value, spelled where it is built"
)]
pub fn global_to_local<'py>(
    py: Python<'py>,
    parents: Vec<i64>,
    positions: PyReadonlyArray2<'py, f64>,
    rotations: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>)> {
    let par = parent_list(&parents)?;
    let n = par.len();
    let pos: Vec<Vec3> = rows::<3>("positions", &positions, n)?
        .into_iter()
        .map(|p| DVec3::from_array(p).as_vec3())
        .collect();
    let rot: Vec<Quat> = rows::<4>("rotations", &rotations, n)?
        .into_iter()
        .map(|q| DQuat::from_array(q).normalize().as_quat())
        .collect();
    let (lr, lt) = fk::global_to_local(&par, &pos, &rot);
    let to = |v: Vec<f32>, k: usize| {
        Array2::from_shape_vec((n, k), v).map_err(|e| PyValueError::new_err(e.to_string()))
    };
    Ok((
        to(lr.iter().flat_map(Quat::to_array).collect(), 4)?.into_pyarray(py),
        to(lt.iter().flat_map(Vec3::to_array).collect(), 3)?.into_pyarray(py),
    ))
}
