//! The all-pairs search in blocks, for builds whose search runs elsewhere (a cluster's
//! workers): `PairSearch` searches a block, `Candidates` carries what it found.

use std::sync::Arc;

use duet_core::CoreError;
use duet_core::body::fk;
use duet_core::distance::{Candidates, PairSearch, Progress};
use glam::Vec3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};

use crate::gil::EnterCore;
use crate::motion::PyMotion;

/// What an all-pairs search found: local minima, pairs compared, the distance histogram.
/// Immutable; picklable (as its bytes), so workers can send it.
#[pyclass(name = "Candidates", module = "pyengine._core", frozen)]
pub struct PyCandidates {
    pub(crate) inner: Arc<Candidates>,
}

#[pymethods]
impl PyCandidates {
    /// No candidates (what merging starts from).
    #[new]
    fn new() -> Self {
        PyCandidates {
            inner: Arc::new(Candidates::default()),
        }
    }

    /// Candidates from `to_bytes`, checked (frames below `frames`).
    #[staticmethod]
    #[pyo3(signature = (data, frames = u32::MAX as usize))]
    fn from_bytes(data: &[u8], frames: usize) -> PyResult<Self> {
        Candidates::from_bytes(data, frames)
            .map(|c| PyCandidates { inner: Arc::new(c) })
            .map_err(PyValueError::new_err)
    }

    /// The bytes `from_bytes` reads.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let from = py.get_type::<PyCandidates>().getattr("from_bytes")?;
        let args = PyTuple::new(py, [self.to_bytes(py)])?;
        PyTuple::new(py, [from, args.into_any()])
    }

    /// These and `others` together (blocks of one matrix that do not overlap), sorted.
    fn merged(&self, py: Python<'_>, others: Vec<PyRef<'_, PyCandidates>>) -> PyResult<Self> {
        let mut all = (*self.inner).clone();
        let rest: Vec<Arc<Candidates>> = others.iter().map(|o| o.inner.clone()).collect();
        let all = py.enter(move || {
            for o in &rest {
                all.merge(o);
            }
            all.sort();
            Ok(all)
        })?;
        Ok(PyCandidates {
            inner: Arc::new(all),
        })
    }

    /// The whole matrix's candidates from its upper half's (each minimum and its mirror).
    fn mirrored(&self, py: Python<'_>, window: usize) -> PyResult<Self> {
        if window == 0 {
            return Err(PyValueError::new_err("the window must be at least 1 frame"));
        }
        let c = (*self.inner).clone();
        let all = py.enter(move || Ok(c.mirrored(window)))?;
        Ok(PyCandidates {
            inner: Arc::new(all),
        })
    }

    /// Frame pairs compared (outside the trivial band, both windows inside a clip).
    #[getter]
    fn pairs(&self) -> u64 {
        self.inner.pairs
    }

    /// Distances the histogram sampled.
    #[getter]
    fn samples(&self) -> u64 {
        self.inner.histogram.samples
    }

    /// The minima as `(M, 3)` float64 rows `(from frame, to frame, D)`.
    fn minima<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = self
            .inner
            .minima
            .iter()
            .flat_map(|m| [f64::from(m.from), f64::from(m.to), f64::from(m.distance)])
            .collect();
        let arr = Array2::from_shape_vec((self.inner.minima.len(), 3), flat)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }

    fn __len__(&self) -> usize {
        self.inner.minima.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Candidates({} minima from {} pairs)",
            self.inner.minima.len(),
            self.inner.pairs
        )
    }
}

/// The all-pairs search over clips laid end to end, ready to search any block of the
/// distance matrix's upper half (`candidates`); the same pair gives the same bits in any
/// block, so blocks searched anywhere merge into exactly the whole search.
#[pyclass(name = "PairSearch", module = "pyengine._core", frozen)]
pub struct PyPairSearch {
    inner: Arc<PairSearch>,
}

#[pymethods]
impl PyPairSearch {
    /// From each clip's global joint positions, `(frames, joints, 3)` float32 in meters.
    #[new]
    fn new(
        py: Python<'_>,
        positions: Vec<PyReadonlyArray3<'_, f32>>,
        weights: Vec<f64>,
        window: usize,
        band: usize,
    ) -> PyResult<Self> {
        let mut clips = Vec::with_capacity(positions.len());
        for (i, a) in positions.iter().enumerate() {
            let shape = a.shape();
            if shape[2] != 3 || shape[1] != weights.len() {
                return Err(PyValueError::new_err(format!(
                    "clip {i}'s positions have shape {shape:?}, expected (frames, {}, 3)",
                    weights.len()
                )));
            }
            let flat = a.as_array();
            let v: Vec<Vec3> = flat
                .as_standard_layout()
                .as_slice()
                .unwrap_or_default()
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2]))
                .collect();
            clips.push(v);
        }
        let points = weights.len();
        let search = py.enter(move || {
            let views: Vec<&[Vec3]> = clips.iter().map(Vec::as_slice).collect();
            PairSearch::new(&views, points, &weights, window, band)
        })?;
        Ok(PyPairSearch {
            inner: Arc::new(search),
        })
    }

    /// Each clip's global joint positions, as `PairSearch` takes them (FK on all cores).
    #[staticmethod]
    fn positions_of<'py>(
        py: Python<'py>,
        motions: Vec<PyRef<'_, PyMotion>>,
    ) -> PyResult<Vec<Bound<'py, numpy::PyArray3<f32>>>> {
        let ms: Vec<Arc<duet_core::Motion>> = motions.iter().map(|m| m.inner.clone()).collect();
        let poses = py.enter(move || {
            use rayon::prelude::*;
            Ok::<_, CoreError>(
                ms.par_iter()
                    .map(|m| {
                        let p = fk::forward_kinematics(m, false).positions;
                        (p, m.num_frames(), m.skeleton.num_joints())
                    })
                    .collect::<Vec<_>>(),
            )
        })?;
        poses
            .into_iter()
            .map(|(p, f, j)| {
                let flat: Vec<f32> = p.iter().flat_map(Vec3::to_array).collect();
                numpy::ndarray::Array3::from_shape_vec((f, j, 3), flat)
                    .map(|a| a.into_pyarray(py))
                    .map_err(|e| PyValueError::new_err(e.to_string()))
            })
            .collect()
    }

    /// Frames of all the clips together.
    #[getter]
    fn frames(&self) -> usize {
        self.inner.frames()
    }

    /// The first frame of each clip, and the end of the last.
    fn clip_starts(&self) -> Vec<usize> {
        self.inner.clip_starts()
    }

    /// The column strips a search of columns `start .. end` runs in parallel.
    fn strips(&self, start: usize, end: usize) -> Vec<(usize, usize)> {
        self.inner
            .strips(start..end.max(start))
            .into_iter()
            .map(|r| (r.start, r.end))
            .collect()
    }

    /// The candidates of one block of the upper half: window starts `rows` (start, end)
    /// against window ends `cols`, in strips on all of this process's cores, or with
    /// `one_strip` as a single strip on the calling thread (the GIL released either way).
    #[pyo3(signature = (rows, cols, one_strip = false))]
    fn candidates(
        &self,
        py: Python<'_>,
        rows: (usize, usize),
        cols: (usize, usize),
        one_strip: bool,
    ) -> PyResult<PyCandidates> {
        let s = self.inner.clone();
        let found = py.enter(move || {
            let (r, c) = (rows.0..rows.1.max(rows.0), cols.0..cols.1.max(cols.0));
            if one_strip {
                s.strip_candidates(r, c, &Progress::default())
            } else {
                s.candidates(r, c, &Progress::default())
            }
        })?;
        Ok(PyCandidates {
            inner: Arc::new(found),
        })
    }

    fn __repr__(&self) -> String {
        format!("PairSearch({} frames)", self.inner.frames())
    }
}
