//! Gestures (`duet_core::analysis::gesture`): templates recorded from a pose stream or a take, and a
//! spotter that finds them in a stream.

use duet_core::analysis::gesture::{Detection, GestureSpotter, GestureTemplate};
use glam::Vec3;
use numpy::PyReadonlyArray3;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// One recorded gesture: its `name`, the recording's skeleton (joint `names`, `rest`
/// positions (J, 3), pelvis `root`), its global `positions` (F, J, 3) `frame_time` apart,
/// and the score under which it matches (None: the core's default, lower for a gesture
/// that moves little).
#[pyclass(name = "GestureTemplate", module = "pyengine._core", frozen)]
#[derive(Clone)]
pub struct PyGestureTemplate {
    pub(crate) inner: GestureTemplate,
}

#[pymethods]
impl PyGestureTemplate {
    #[new]
    #[pyo3(signature = (name, names, rest, positions, frame_time, threshold = None, root = 0))]
    #[allow(
        clippy::too_many_arguments,
        reason = "one argument per part of a recording, as Python passes them"
    )]
    fn new(
        name: &str,
        names: Vec<String>,
        rest: numpy::PyReadonlyArray2<'_, f32>,
        positions: PyReadonlyArray3<'_, f32>,
        frame_time: f64,
        threshold: Option<f64>,
        root: usize,
    ) -> crate::error::Result<Self> {
        let rest = crate::qualities::points(&rest, "the rest positions")?;
        let body = crate::qualities::body(&names, &rest, root)?;
        let poses = frames(&positions, names.len())?;
        let inner = GestureTemplate::new(name, &body, &poses, frame_time, threshold)?;
        Ok(PyGestureTemplate { inner })
    }

    /// The gesture's name.
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The score under which it matches.
    #[getter]
    fn threshold(&self) -> f64 {
        self.inner.threshold
    }

    /// Seconds it lasts.
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.duration()
    }
}

fn frames(positions: &PyReadonlyArray3<'_, f32>, joints: usize) -> PyResult<Vec<Vec3>> {
    let a = positions.as_array();
    if a.shape()[1] != joints || a.shape()[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "positions must be (frames, {joints}, 3), got shape {:?}",
            a.shape()
        )));
    }
    Ok(a.outer_iter()
        .flat_map(|f| {
            f.outer_iter()
                .map(|p| Vec3::new(p[0], p[1], p[2]))
                .collect::<Vec<_>>()
        })
        .collect())
}

/// A gesture spotted, as a dict: `{name, template, start, end, time, score, confidence}`.
pub(crate) fn detection<'py>(py: Python<'py>, d: &Detection) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("name", &d.name)?;
    out.set_item("template", d.template)?;
    out.set_item("start", d.start)?;
    out.set_item("end", d.end)?;
    out.set_item("time", d.time)?;
    out.set_item("score", d.score)?;
    out.set_item("confidence", d.confidence)?;
    Ok(out)
}

pub(crate) fn templates(list: &[PyRef<'_, PyGestureTemplate>]) -> Vec<GestureTemplate> {
    list.iter().map(|t| t.inner.clone()).collect()
}

/// Spots `templates` in the poses of a skeleton (joint `names`, `rest` positions, pelvis
/// `root`), none firing within `refractory` seconds of another: what the simulation runs on
/// the performer, for offline use (benchmarks, checking a recording).
#[pyclass(name = "GestureSpotter", module = "pyengine._core")]
pub struct PyGestureSpotter {
    inner: GestureSpotter,
    joints: usize,
}

#[pymethods]
impl PyGestureSpotter {
    #[new]
    #[pyo3(signature = (names, rest, templates, refractory = duet_core::analysis::gesture::DEFAULT_REFRACTORY, root = 0))]
    fn new(
        names: Vec<String>,
        rest: numpy::PyReadonlyArray2<'_, f32>,
        templates: Vec<PyRef<'_, PyGestureTemplate>>,
        refractory: f64,
        root: usize,
    ) -> crate::error::Result<Self> {
        let rest = crate::qualities::points(&rest, "the rest positions")?;
        let body = crate::qualities::body(&names, &rest, root)?;
        let inner = GestureSpotter::new(body, self::templates(&templates), refractory)?;
        Ok(PyGestureSpotter {
            inner,
            joints: names.len(),
        })
    }

    /// Each template's score for the best match ending at the latest sample (inf before
    /// one can end): what its threshold is set against.
    #[getter]
    fn scores(&self) -> Vec<f64> {
        self.inner.scores()
    }

    /// The pose at `t` seconds (J, 3): the gesture it completes, as a dict, or None.
    fn observe<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        pose: numpy::PyReadonlyArray2<'_, f32>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let pose = crate::qualities::points(&pose, "the pose")?;
        if pose.len() != self.joints || !t.is_finite() {
            return Err(PyValueError::new_err(format!(
                "a pose of {} joints at {t} s for a skeleton of {}",
                pose.len(),
                self.joints
            )));
        }
        self.inner
            .observe(t, &pose)
            .map(|d| detection(py, &d))
            .transpose()
    }

    /// Every gesture in a take's positions (F, J, 3) `frame_time` apart from `t0`.
    #[pyo3(signature = (positions, frame_time, t0 = 0.0))]
    fn observe_all<'py>(
        &mut self,
        py: Python<'py>,
        positions: PyReadonlyArray3<'_, f32>,
        frame_time: f64,
        t0: f64,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let poses = frames(&positions, self.joints)?;
        if poses.iter().any(|p| !p.is_finite()) || !(frame_time > 0.0 && t0.is_finite()) {
            return Err(PyValueError::new_err(
                "the positions and times must be finite, the frame time positive",
            ));
        }
        let mut out = Vec::new();
        for (f, pose) in poses.chunks_exact(self.joints).enumerate() {
            if let Some(d) = self.inner.observe(t0 + f as f64 * frame_time, pose) {
                out.push(detection(py, &d)?);
            }
        }
        Ok(out)
    }
}
