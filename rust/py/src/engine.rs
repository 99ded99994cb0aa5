//! The simulation of one virtual dancer (`duet_core::engine::Sim`).

use duet_core::engine::{AvoidParams, Mode, Performer, SeekParams, Sim, Stage, StepResult};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::graph::PyMotionGraph;

/// The native simulation: a fixed-timestep, deterministic walk of a motion graph.
#[pyclass(name = "Sim", module = "pyengine._core")]
pub struct PySim {
    inner: Sim,
}

fn to_array2(rows: usize, cols: usize, flat: Vec<f32>) -> PyResult<Array2<f32>> {
    Array2::from_shape_vec((rows, cols), flat).map_err(|e| PyValueError::new_err(e.to_string()))
}

fn avoid_params(min_distance: f64, horizon: f64, stale_after: f64) -> PyResult<AvoidParams> {
    for (name, v) in [
        ("min_distance", min_distance),
        ("horizon", horizon),
        ("stale_after", stale_after),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "{name} must be a finite number >= 0, got {v}"
            )));
        }
    }
    Ok(AvoidParams {
        min_distance,
        horizon,
        stale_after,
    })
}

#[pymethods]
impl PySim {
    #[new]
    #[pyo3(signature = (graph, seed, stage, start))]
    fn new(
        graph: PyRef<'_, PyMotionGraph>,
        seed: u64,
        stage: (f64, f64),
        start: (f64, f64, f64),
    ) -> PyResult<Self> {
        let inner = Sim::new(
            graph.inner.clone(),
            seed,
            Stage {
                width: stage.0,
                depth: stage.1,
            },
            [start.0, start.1, start.2],
        )
        .map_err(crate::error::to_py)?;
        Ok(PySim { inner })
    }

    /// Random walk.
    fn set_mode_random(&mut self) {
        self.inner.set_mode(Mode::Random);
    }

    /// Avoid the performer.
    fn set_mode_avoid(
        &mut self,
        min_distance: f64,
        horizon: f64,
        stale_after: f64,
    ) -> PyResult<()> {
        let p = avoid_params(min_distance, horizon, stale_after)?;
        self.inner.set_mode(Mode::Avoid(p));
        Ok(())
    }

    /// Seek the target with branch and bound, keeping clear of the performer.
    #[allow(clippy::too_many_arguments)]
    fn set_mode_seek(
        &mut self,
        radius: f64,
        lookahead: f64,
        max_expansions: usize,
        min_distance: f64,
        horizon: f64,
        stale_after: f64,
    ) -> PyResult<()> {
        if !(radius.is_finite() && radius > 0.0 && lookahead.is_finite() && lookahead >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "seek needs radius > 0 and lookahead >= 0, got {radius} and {lookahead}"
            )));
        }
        self.inner.set_mode(Mode::Seek(SeekParams {
            radius,
            lookahead,
            max_expansions,
            avoid: avoid_params(min_distance, horizon, stale_after)?,
        }));
        Ok(())
    }

    /// Decisions come from the caller (`choose`).
    fn set_mode_external(&mut self) {
        self.inner.set_mode(Mode::External);
    }

    /// The performer's floor position and velocity measured at simulation time `time`.
    fn set_performer(&mut self, x: f64, z: f64, vx: f64, vz: f64, time: f64) -> PyResult<()> {
        if ![x, z, vx, vz, time].iter().all(|v| v.is_finite()) {
            return Err(PyValueError::new_err("performer values must be finite"));
        }
        self.inner.set_performer(Some(Performer {
            position: [x, z],
            velocity: [vx, vz],
            time,
        }));
        Ok(())
    }

    /// Forget the performer.
    fn clear_performer(&mut self) {
        self.inner.set_performer(None);
    }

    /// Set or clear the target.
    #[pyo3(signature = (target = None))]
    fn set_target(&mut self, target: Option<(f64, f64)>) -> PyResult<()> {
        if let Some((x, z)) = target {
            if !(x.is_finite() && z.is_finite()) {
                return Err(PyValueError::new_err("the target must be finite"));
            }
        }
        self.inner.set_target(target.map(|(x, z)| [x, z]));
        Ok(())
    }

    /// Place the dancer's root at `(x, z, heading)` now.
    fn place_at(&mut self, x: f64, z: f64, heading: f64) {
        self.inner.place_at([x, z, heading]);
    }

    /// Advance up to `n` ticks; returns `(ticks done, decision pending)`. It stops early only
    /// in external mode, at a decision point.
    fn step(&mut self, py: Python<'_>, n: usize) -> (usize, bool) {
        let sim = &mut self.inner;
        py.detach(|| {
            for done in 0..n {
                if sim.step() == StepResult::NeedsDecision {
                    return (done, true);
                }
            }
            (n, false)
        })
    }

    /// The candidates of the pending (or next) decision: `[(edge, path (F+1, 3) float64)]`
    /// with stage `(x, z, heading)` at every frame of the edge and at its end.
    fn candidates<'py>(&self, py: Python<'py>) -> PyResult<Vec<(u32, Bound<'py, PyArray2<f64>>)>> {
        self.inner
            .candidates()
            .into_iter()
            .map(|c| {
                let rows = c.path.len();
                let flat: Vec<f64> = c.path.into_iter().flatten().collect();
                let arr = Array2::from_shape_vec((rows, 3), flat)
                    .map_err(|e| PyValueError::new_err(e.to_string()))?;
                Ok((c.edge, arr.into_pyarray(py)))
            })
            .collect()
    }

    /// Take the caller's choice for the pending decision.
    fn choose(
        &mut self,
        chosen: usize,
        scores: Vec<f64>,
        mode: &str,
        reason: String,
    ) -> PyResult<()> {
        self.inner
            .choose(chosen, scores, mode, reason)
            .map_err(crate::error::to_py)
    }

    /// `(positions (J, 3) f32, rotations (J, 4) f32 xyzw, root (3,) f64, heading)` on stage.
    #[allow(clippy::type_complexity)]
    fn pose<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        f64,
    )> {
        let p = self.inner.pose();
        let j = p.positions.len();
        let pos: Vec<f32> = p.positions.iter().flat_map(|v| v.to_array()).collect();
        let rot: Vec<f32> = p.rotations.iter().flat_map(|q| q.to_array()).collect();
        Ok((
            to_array2(j, 3, pos)?.into_pyarray(py),
            to_array2(j, 4, rot)?.into_pyarray(py),
            Array1::from_vec(p.root.to_array().to_vec()).into_pyarray(py),
            p.heading,
        ))
    }

    /// Ticks done.
    #[getter]
    fn tick(&self) -> u64 {
        self.inner.tick()
    }

    /// Simulation time, seconds.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// `(edge, frame)` now.
    #[getter]
    fn position(&self) -> (u32, u32) {
        self.inner.position()
    }

    /// Whether seek has arrived.
    #[getter]
    fn arrived(&self) -> bool {
        self.inner.arrived()
    }

    /// Seconds since the performer was measured (None if unknown).
    #[getter]
    fn performer_age(&self) -> Option<f64> {
        self.inner.performer_age()
    }

    /// The active native mode's name (`external` for Python modes).
    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.mode().name()
    }

    /// The last decision as a dict, or None.
    fn last_decision<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(d) = self.inner.last_decision() else {
            return Ok(None);
        };
        let out = PyDict::new(py);
        out.set_item("tick", d.tick)?;
        out.set_item("mode", &d.mode)?;
        out.set_item("candidates", d.candidates.clone())?;
        out.set_item("scores", d.scores.clone())?;
        out.set_item("chosen", d.chosen)?;
        out.set_item("reason", &d.reason)?;
        Ok(Some(out))
    }
}
