//! Qualities of movement (`duet_core::analysis::qualities`): a live tracker for the performer and the
//! qualities of a take, frame by frame.

use duet_core::analysis::qualities::{
    Body, DEFAULT_WINDOW, Qualities, QualityTracker, take_qualities,
};
use glam::Vec3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub(crate) fn points(a: &PyReadonlyArray2<'_, f32>, what: &str) -> PyResult<Vec<Vec3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "{what} must be (J, 3) positions, got shape {:?}",
            v.shape()
        )));
    }
    let out: Vec<Vec3> = v
        .rows()
        .into_iter()
        .map(|r| Vec3::new(r[0], r[1], r[2]))
        .collect();
    if out.iter().any(|p| !p.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what} has a value that is not finite"
        )));
    }
    Ok(out)
}

pub(crate) fn body(names: &[String], rest: &[Vec3], root: usize) -> PyResult<Body> {
    if names.len() != rest.len() || names.is_empty() {
        return Err(PyValueError::new_err(format!(
            "{} joint names for {} rest positions",
            names.len(),
            rest.len()
        )));
    }
    if root >= names.len() {
        return Err(PyValueError::new_err(format!(
            "root {root} is not one of the {} joints",
            names.len()
        )));
    }
    Ok(Body::new(names, rest, root))
}

/// A live tracker of the qualities of movement of a pose stream: the skeleton's joint
/// `names`, its `rest` positions (J, 3) (their height is the body's size), the pelvis
/// `root`, smoothed over `window` seconds.
#[pyclass(name = "QualityTracker", module = "pyengine._core")]
pub struct PyQualityTracker {
    inner: QualityTracker,
    joints: usize,
}

#[pymethods]
impl PyQualityTracker {
    #[new]
    #[pyo3(signature = (names, rest, root = 0, window = DEFAULT_WINDOW))]
    fn new(
        names: Vec<String>,
        rest: PyReadonlyArray2<'_, f32>,
        root: usize,
        window: f64,
    ) -> PyResult<Self> {
        if !(window.is_finite() && window >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "a quality window of {window} s is not a duration"
            )));
        }
        let rest = points(&rest, "the rest pose")?;
        let b = body(&names, &rest, root)?;
        Ok(PyQualityTracker {
            inner: QualityTracker::new(b, window),
            joints: names.len(),
        })
    }

    /// The pose (J, 3) at `t` seconds; returns the smoothed qualities, in `QUALITY_NAMES`'
    /// order.
    fn observe(
        &mut self,
        t: f64,
        pose: PyReadonlyArray2<'_, f32>,
    ) -> PyResult<[f64; Qualities::COUNT]> {
        let p = points(&pose, "the pose")?;
        if p.len() != self.joints {
            return Err(PyValueError::new_err(format!(
                "a pose of {} joints for a body of {}",
                p.len(),
                self.joints
            )));
        }
        if !t.is_finite() {
            return Err(PyValueError::new_err("the time must be finite"));
        }
        Ok(self.inner.observe(t, &p).to_array())
    }

    /// Which way the last pose faced, radians (yaw from +Z towards +X), or None.
    #[getter]
    fn heading(&self) -> Option<f64> {
        self.inner.heading()
    }

    /// The body's size (its rest height) in the positions' unit.
    #[getter]
    fn size(&self) -> f32 {
        self.inner.body().size
    }

    /// The joints read as hands, feet and head.
    #[getter]
    fn extremities(&self) -> Vec<usize> {
        self.inner.body().extremities.clone()
    }

    /// The left and right twins.
    #[getter]
    fn pairs(&self) -> Vec<(usize, usize)> {
        self.inner.body().pairs.clone()
    }
}

/// Per frame, the qualities (F, Q) of positions (F, J, 3) `frame_time` seconds apart, for a
/// skeleton with joint `names`, `rest` positions and pelvis `root` (no smoothing).
#[pyfunction]
#[pyo3(signature = (names, rest, positions, frame_time, root = 0))]
pub fn movement_qualities<'py>(
    py: Python<'py>,
    names: Vec<String>,
    rest: PyReadonlyArray2<'py, f32>,
    positions: PyReadonlyArray3<'py, f32>,
    frame_time: f64,
    root: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rest = points(&rest, "the rest pose")?;
    let b = body(&names, &rest, root)?;
    let v = positions.as_array();
    let (frames, joints) = (v.shape()[0], v.shape()[1]);
    if joints != names.len() || v.shape()[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "positions of shape {:?} for {} joints",
            v.shape(),
            names.len()
        )));
    }
    if !(frame_time.is_finite() && frame_time > 0.0) {
        return Err(PyValueError::new_err("the frame time must be positive"));
    }
    let flat: Vec<Vec3> = v
        .outer_iter()
        .flat_map(|f| {
            f.rows()
                .into_iter()
                .map(|r| Vec3::new(r[0], r[1], r[2]))
                .collect::<Vec<_>>()
        })
        .collect();
    let q = take_qualities(&b, &flat, joints, frame_time);
    let out: Vec<f64> = q
        .iter()
        .flat_map(duet_core::analysis::qualities::Qualities::to_array)
        .collect();
    Array2::from_shape_vec((frames, Qualities::COUNT), out)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| PyValueError::new_err(e.to_string()))
}
