//! Phrase retrieval (`duet_core::analysis::phrases`): the index the `echo` mode answers from, for tests,
//! benchmarks and tools.

use duet_core::analysis::phrases::{FEATURE, PhraseIndex, motion_phrase};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::motion::PyMotion;

/// One phrase feature per frame of every take in `motions`, for phrases of `window`
/// seconds; `nearest` answers a query.
#[pyclass(name = "PhraseIndex", module = "pyengine._core", frozen)]
pub struct PyPhraseIndex {
    inner: PhraseIndex,
}

#[pymethods]
impl PyPhraseIndex {
    #[new]
    #[pyo3(signature = (motions, window = duet_core::analysis::phrases::DEFAULT_WINDOW))]
    fn new(py: Python<'_>, motions: Vec<PyRef<'_, PyMotion>>, window: f64) -> PyResult<Self> {
        if !(window.is_finite() && window > 0.0) {
            return Err(PyValueError::new_err(format!(
                "the phrase window {window} s is not a duration"
            )));
        }
        let clips: Vec<&duet_core::body::motion::Motion> =
            motions.iter().map(|m| m.inner.as_ref()).collect();
        let inner = py.detach(|| PhraseIndex::new(&clips, window));
        Ok(PyPhraseIndex { inner })
    }

    /// Seconds of the phrases it holds.
    #[getter]
    fn window(&self) -> f64 {
        self.inner.window()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// The feature of the phrase of `motion` ending at frame `end`, or None before a whole
    /// window (or without the head, hands and feet to read it from).
    fn feature<'py>(
        &self,
        py: Python<'py>,
        motion: PyRef<'_, PyMotion>,
        end: usize,
    ) -> Option<Bound<'py, PyArray1<f32>>> {
        motion_phrase(&motion.inner, end, self.inner.window()).map(|v| v.into_pyarray(py))
    }

    /// The `k` phrases nearest `query` (a feature), nearest first, at most one within
    /// `apart` frames of a take: `(take index, first frame, last frame, distance)`.
    #[pyo3(signature = (query, k = 1, apart = 1))]
    fn nearest(
        &self,
        py: Python<'_>,
        query: PyReadonlyArray1<'_, f32>,
        k: usize,
        apart: u32,
    ) -> PyResult<Vec<(u32, u32, u32, f32)>> {
        let q = query.as_slice()?.to_vec();
        if q.len() != FEATURE {
            return Err(PyValueError::new_err(format!(
                "a phrase feature has {FEATURE} numbers, got {}",
                q.len()
            )));
        }
        let found = py.detach(|| self.inner.nearest(&q, k.max(1), apart.max(1)));
        Ok(found
            .into_iter()
            .map(|m| (m.clip, m.start, m.end, m.distance))
            .collect())
    }
}
