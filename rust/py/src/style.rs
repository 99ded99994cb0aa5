//! Dance styles from the qualities of movement (`duet_core::analysis::style`).

use duet_core::analysis::qualities::Qualities;
use duet_core::analysis::style::{FEATURE, StyleModel, take_features};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn rows<const N: usize>(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<[f64; N]>> {
    let v = a.as_array();
    if v.ncols() != N {
        return Err(PyValueError::new_err(format!(
            "{what} must have {N} columns, got shape {:?}",
            v.shape()
        )));
    }
    let out: Vec<[f64; N]> = v
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|i| r[i]))
        .collect();
    if out.iter().flatten().any(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what} has a value that is not finite"
        )));
    }
    Ok(out)
}

/// The style features (W, 8) of a take's per-frame qualities (F, 4) `frame_time` seconds
/// apart: the mean and spread of each quality over windows of `window` seconds every `hop`.
#[pyfunction]
#[pyo3(signature = (qualities, frame_time, window = duet_core::analysis::style::DEFAULT_WINDOW, hop = None))]
pub fn style_features<'py>(
    py: Python<'py>,
    qualities: PyReadonlyArray2<'py, f64>,
    frame_time: f64,
    window: f64,
    hop: Option<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let hop = hop.unwrap_or(window / 2.0);
    for (name, v) in [("frame time", frame_time), ("window", window), ("hop", hop)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(PyValueError::new_err(format!(
                "the {name} {v} s is not a duration"
            )));
        }
    }
    let q: Vec<Qualities> = rows::<{ Qualities::COUNT }>(&qualities, "the qualities")?
        .into_iter()
        .map(Qualities::from_array)
        .collect();
    let f = take_features(&q, frame_time, window, hop);
    let flat: Vec<f64> = f.iter().flatten().copied().collect();
    let a = Array2::from_shape_vec((f.len(), FEATURE), flat)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// Nearest-centroid dance styles, fit from labelled style features (`style_features`).
#[pyclass(name = "StyleModel", module = "pyengine._core", frozen)]
pub struct PyStyleModel {
    inner: StyleModel,
}

#[pymethods]
impl PyStyleModel {
    /// A model of the styles `labels` name, one per row of `features` (N, 8).
    #[new]
    fn new(labels: Vec<String>, features: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let f = rows::<FEATURE>(&features, "the features")?;
        if labels.len() != f.len() {
            return Err(PyValueError::new_err(format!(
                "{} labels for {} feature rows",
                labels.len(),
                f.len()
            )));
        }
        let names: Vec<&str> = labels.iter().map(String::as_str).collect();
        StyleModel::fit(&names, &f)
            .map(|inner| PyStyleModel { inner })
            .ok_or_else(|| PyValueError::new_err("a style model needs at least one window"))
    }

    /// The styles it knows, in order of first appearance.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names().to_vec()
    }

    /// The style nearest one feature (8,), and how sure (0 halfway between two, 1 on one).
    fn classify(&self, feature: PyReadonlyArray1<'_, f64>) -> PyResult<(String, f64)> {
        let s = feature.as_slice()?;
        let f: [f64; FEATURE] = s.try_into().map_err(|_| {
            PyValueError::new_err(format!(
                "a style feature has {FEATURE} numbers, got {}",
                s.len()
            ))
        })?;
        if f.iter().any(|x| !x.is_finite()) {
            return Err(PyValueError::new_err(
                "the feature has a value that is not finite",
            ));
        }
        let v = self.inner.classify(&f);
        Ok((self.inner.names()[v.style].clone(), v.confidence))
    }
}
