//! The simulation of one virtual dancer (`duet_core::sim::Sim`) and the facts it owns: the
//! built-in modes with their parameters, the default stage.
//!
//! Records go to Python as dicts keyed by the core's field names, and the Python records are
//! built with `Record(**dict)`: a field added on one side and not the other fails at once.

use duet_core::analysis::qualities::Qualities;
use duet_core::graph::locker::FootLock;
use duet_core::sim::{Commitments, MODES, Mode, MusicReading, Sim, Stage, StepResult};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::graph::PyMotionGraph;

/// The native simulation: a fixed-timestep, deterministic walk of a motion graph.
/// Ticks simulated between looks at Ctrl-C in a long `step` (a fraction of a second).
const SIGNAL_TICKS: usize = 4096;

#[pyclass(name = "Sim", module = "pyengine._core")]
pub struct PySim {
    inner: Sim,
}

fn to_array2(rows: usize, cols: usize, flat: Vec<f32>) -> PyResult<Array2<f32>> {
    Array2::from_shape_vec((rows, cols), flat).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Every dancer's committed move in an ensemble, by index: what each dancer keeps clear of
/// when it decides (see `Sim.step`'s `among`), the core's [`Commitments`].
#[pyclass(name = "Commitments", module = "pyengine._core")]
pub struct PyCommitments {
    inner: Commitments,
}

#[pymethods]
impl PyCommitments {
    /// Room for `dancers` dancers' commitments, none known yet.
    #[new]
    fn new(dancers: usize) -> crate::error::Result<Self> {
        Ok(PyCommitments {
            inner: Commitments::new(dancers)?,
        })
    }

    /// Leave dancer `index`'s commitment as `sim` has it now (after a choice from outside).
    fn update(&mut self, index: usize, sim: PyRef<'_, PySim>) -> crate::error::Result<()> {
        Ok(self.inner.update(index, &sim.inner)?)
    }

    /// Where dancer `index` is committed to be at simulation time `at`, `(x, z, slack)`
    /// meters, or None before it has stepped.
    fn at(&self, index: usize, at: f64) -> crate::error::Result<Option<(f64, f64, f64)>> {
        self.inner.check(index)?;
        Ok(self.inner.get(index).map(|c| {
            let w = c.at(at);
            (w[0], w[1], w[2])
        }))
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }
}

/// Check built-in mode `name` with `params` against the core's table, changing nothing:
/// `ValueError` naming the mode and the parameter, as `Sim.set_mode` would raise it.
#[pyfunction]
pub fn check_mode(name: &str, params: Vec<(String, f64)>) -> crate::error::Result<()> {
    let given: Vec<(&str, f64)> = params.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    Mode::from_params(name, &given)?;
    Ok(())
}

/// The built-in modes: `[{name, doc, params: [{name, unit, default, min, max, integer,
/// doc}]}]`, the core's table.
#[pyfunction]
pub fn builtin_modes(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    MODES
        .iter()
        .map(|m| {
            let params = m
                .params
                .iter()
                .map(|p| {
                    let d = PyDict::new(py);
                    d.set_item("name", p.name)?;
                    d.set_item("unit", p.unit)?;
                    d.set_item("default", p.default)?;
                    d.set_item("min", p.min)?;
                    d.set_item("max", p.max)?;
                    d.set_item("integer", p.integer)?;
                    d.set_item("doc", p.doc)?;
                    Ok(d)
                })
                .collect::<PyResult<Vec<_>>>()?;
            let d = PyDict::new(py);
            d.set_item("name", m.name)?;
            d.set_item("doc", m.doc)?;
            d.set_item("params", params)?;
            Ok(d)
        })
        .collect()
}

/// The foot-lock mode named `name`, or an error listing the names.
pub fn foot_lock(name: &str) -> PyResult<FootLock> {
    FootLock::from_name(name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "unknown foot lock '{name}'; choose one of {}",
            FootLock::NAMES.join(", ")
        ))
    })
}

/// The foot contact rule and the foot lock's constants, by name (the docs and the quality
/// report read them here).
pub fn foot_rule(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use duet_core::analysis::contacts as c;
    use duet_core::graph::locker as f;
    let d = PyDict::new(py);
    for (k, v) in [
        ("height_on", f64::from(c::HEIGHT_ON)),
        ("height_off", f64::from(c::HEIGHT_OFF)),
        ("speed_on", f64::from(c::SPEED_ON)),
        ("speed_off", f64::from(c::SPEED_OFF)),
        ("floor_quantile", c::FLOOR_QUANTILE),
        ("min_gap", c::MIN_GAP),
        ("min_contact", c::MIN_CONTACT),
        ("release", f::RELEASE),
        ("soft", f64::from(f::SOFT)),
        ("max_drift", f64::from(f::MAX_DRIFT)),
        ("max_reach", f64::from(f::MAX_REACH)),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// The phase lock's constants, by name (the engine's defaults and the docs read them here).
pub fn phase_lock(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use duet_core::sim::warp as w;
    let d = PyDict::new(py);
    for (k, v) in [
        ("band", w::WARP_BAND),
        ("max_band", w::MAX_WARP_BAND),
        ("confidence", w::LOCK_CONFIDENCE),
        ("lock_time", w::LOCK_TIME),
        ("smoothing", w::WARP_SMOOTHING),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// The stage a simulation gets when none is given, `(width, depth)` meters.
pub fn default_stage() -> (f64, f64) {
    let s = Stage::default();
    (s.width, s.depth)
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
    ) -> crate::error::Result<Self> {
        let stage = Stage::new(stage.0, stage.1)?;
        let inner = Sim::new(
            graph.inner.clone(),
            seed,
            stage,
            [start.0, start.1, start.2],
        )?;
        Ok(PySim { inner })
    }

    /// Switch to the built-in mode `name` with `params` (the rest at their defaults, each
    /// checked against its range), or to `external` (decisions come from `choose`), which
    /// with `params` (the `avoid` mode's; an empty list for its defaults) slides out of other
    /// bodies' way as the built-in modes do, and without them does not.
    #[pyo3(signature = (name, params = None))]
    fn set_mode(
        &mut self,
        name: &str,
        params: Option<Vec<(String, f64)>>,
    ) -> crate::error::Result<()> {
        let given: Option<Vec<(&str, f64)>> = params
            .as_ref()
            .map(|p| p.iter().map(|(k, v)| (k.as_str(), *v)).collect());
        let mode = if name == "external" {
            Mode::external(given.as_deref())
        } else {
            Mode::from_params(name, &given.unwrap_or_default())
        }?;
        self.inner.set_mode(mode);
        Ok(())
    }

    /// The active native mode's parameters with their values, in the table's order.
    fn mode_params(&self) -> Vec<(&'static str, f64)> {
        self.inner.mode().params()
    }

    /// The performer measured now at `(x, z)`, with its velocity (estimated when None).
    #[pyo3(signature = (x, z, velocity = None))]
    fn observe_performer(
        &mut self,
        x: f64,
        z: f64,
        velocity: Option<(f64, f64)>,
    ) -> crate::error::Result<()> {
        Ok(self
            .inner
            .observe_performer([x, z], velocity.map(|(vx, vz)| [vx, vz]))?)
    }

    /// Forget the performer.
    fn clear_performer(&mut self) {
        self.inner.set_performer(None);
        self.inner.set_performer_heading(None);
    }

    /// The performer's skeleton: joint `names` and `rest` positions (J, 3), the pelvis
    /// `root`, qualities smoothed over `window` seconds; None for `names` forgets it.
    #[pyo3(signature = (names, rest = None, root = 0, window = duet_core::analysis::qualities::DEFAULT_WINDOW))]
    fn set_performer_body(
        &mut self,
        names: Option<Vec<String>>,
        rest: Option<numpy::PyReadonlyArray2<'_, f32>>,
        root: usize,
        window: f64,
    ) -> PyResult<()> {
        let Some(names) = names else {
            self.inner.set_performer_body(None, window);
            return Ok(());
        };
        let Some(rest) = rest else {
            return Err(PyValueError::new_err(
                "a performer body needs its rest positions",
            ));
        };
        if !(window.is_finite() && window >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "the quality window {window} s is not a duration"
            )));
        }
        let rest = crate::qualities::points(&rest, "the rest positions")?;
        let body = crate::qualities::body(&names, &rest, root)?;
        self.inner.set_performer_body(Some(body), window);
        Ok(())
    }

    /// The performer's pose now, (J, 3) global positions in the body's joint order: returns
    /// its smoothed qualities in `QUALITY_NAMES`' order, or None without a body.
    fn observe_performer_pose(
        &mut self,
        pose: numpy::PyReadonlyArray2<'_, f32>,
    ) -> crate::error::Result<Option<[f64; Qualities::COUNT]>> {
        let p = crate::qualities::points(&pose, "the pose")?;
        Ok(self.inner.observe_performer_pose(&p)?.map(|q| q.to_array()))
    }

    /// The performer's qualities over the last `seconds` (one every `PERFORMER_HISTORY_STEP`
    /// s, at most a minute): `(time, qualities)` oldest first, in `QUALITY_NAMES`' order.
    fn performer_history(&self, seconds: f64) -> Vec<(f64, [f64; Qualities::COUNT])> {
        self.inner
            .performer_history(seconds)
            .map(|(t, q)| (*t, q.to_array()))
            .collect()
    }

    /// What `echo` answers now: `{clip, start, end, distance, asked, joined}`, or None.
    fn echo_answer<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(a) = self.inner.echo_answer() else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        let clip = &self.inner.graph().clips[a.phrase.clip as usize].name;
        d.set_item("clip", clip)?;
        d.set_item("start", a.phrase.start)?;
        d.set_item("end", a.phrase.end)?;
        d.set_item("distance", f64::from(a.phrase.distance))?;
        d.set_item("asked", a.asked)?;
        d.set_item("joined", a.joined)?;
        Ok(Some(d))
    }

    /// The gestures to spot in the performer's poses (None for none), none firing within
    /// `refractory` seconds of another; read once the performer's body is set.
    #[pyo3(signature = (templates, refractory = duet_core::analysis::gesture::DEFAULT_REFRACTORY))]
    fn set_gestures(
        &mut self,
        templates: Option<Vec<PyRef<'_, crate::gesture::PyGestureTemplate>>>,
        refractory: f64,
    ) -> crate::error::Result<()> {
        let set = templates.map(|t| (crate::gesture::templates(&t), refractory));
        Ok(self.inner.set_gestures(set)?)
    }

    /// The performer's pose (J, 3) at `t` seconds on the gesture clock (it goes on while the
    /// show is paused): the gesture it completes as a dict, or None.
    fn observe_gesture<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        pose: numpy::PyReadonlyArray2<'_, f32>,
    ) -> crate::error::Result<Option<Bound<'py, PyDict>>> {
        let pose = crate::qualities::points(&pose, "the pose")?;
        let d = self.inner.observe_gesture(t, &pose)?;
        Ok(d.map(|d| crate::gesture::detection(py, &d)).transpose()?)
    }

    /// The performer body's (pelvis, head, left hand, right hand, left foot, right foot)
    /// joint indices, when it names them all.
    #[getter]
    fn performer_landmarks(&self) -> Option<[usize; 6]> {
        self.inner.performer_landmarks()
    }

    /// Whether gestures are read (templates given, and a performer body naming a head,
    /// hands and feet).
    #[getter]
    fn reads_gestures(&self) -> bool {
        self.inner.reads_gestures()
    }

    /// The performer's dance style as the `style` mode recognises it: `(style, confidence)`,
    /// or None (another mode, or not yet a window of movement).
    fn recognised_style(&self) -> Option<(String, f64)> {
        self.inner
            .recognised_style()
            .map(|r| (r.style, r.confidence))
    }

    /// How far each dancer turns from facing the other, radians: `(dancer, performer)`
    /// (the performer's None until a pose told their front), or None without a performer.
    #[getter]
    fn facing(&self) -> Option<(f64, Option<f64>)> {
        self.inner.facing()
    }

    /// The performer as the simulation knows it: `{position, velocity, age, stale, heading}`,
    /// or None.
    fn performer<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let (Some(p), Some(age), Some(stale)) = (
            self.inner.performer(),
            self.inner.performer_age(),
            self.inner.performer_stale(),
        ) else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("position", (p.position[0], p.position[1]))?;
        d.set_item("velocity", (p.velocity[0], p.velocity[1]))?;
        d.set_item("age", age)?;
        d.set_item("stale", stale)?;
        d.set_item("heading", self.inner.performer_heading())?;
        Ok(Some(d))
    }

    /// Set or clear the target.
    #[pyo3(signature = (target = None))]
    fn set_target(&mut self, target: Option<(f64, f64)>) -> crate::error::Result<()> {
        Ok(self.inner.set_target(target.map(|(x, z)| [x, z]))?)
    }

    /// Decisions taken since the start (edges begun): what changes when `last_decision`
    /// does.
    #[getter]
    fn decisions(&self) -> u64 {
        self.inner.edges_started()
    }

    /// The other dancers the last decision looked at (those within its reach).
    #[getter]
    fn neighbours_near(&self) -> usize {
        self.inner.neighbours_near()
    }

    /// Place the dancer's root at `(x, z, heading)` now.
    fn place_at(&mut self, x: f64, z: f64, heading: f64) {
        self.inner.place_at([x, z, heading]);
    }

    /// Advance up to `n` ticks; returns `(ticks done, decision pending)`. It stops early only
    /// in external mode, at a decision point. With `among`, `(commitments, index)`, the
    /// dancer is number `index` of an ensemble: it keeps clear of the others' commitments as
    /// they are when it decides, and leaves its own there after each tick.
    #[pyo3(signature = (n, among = None))]
    fn step(
        &mut self,
        py: Python<'_>,
        n: usize,
        among: Option<(Bound<'_, PyCommitments>, usize)>,
    ) -> crate::error::Result<(usize, bool)> {
        let sim = &mut self.inner;
        let Some((board, index)) = among else {
            // In pieces, with Ctrl-C looked at between them: a long call stays interruptible.
            let mut done = 0;
            while done < n {
                let piece = (n - done).min(SIGNAL_TICKS);
                let (ran, pending) = py.detach(|| {
                    for k in 0..piece {
                        if sim.step() == StepResult::NeedsDecision {
                            return (k, true);
                        }
                    }
                    (piece, false)
                });
                done += ran;
                if pending {
                    return Ok((done, true));
                }
                py.check_signals()?;
            }
            return Ok((n, false));
        };
        board.borrow().inner.check(index)?;
        for done in 0..n {
            if done % SIGNAL_TICKS == SIGNAL_TICKS - 1 {
                py.check_signals()?;
            }
            if sim.step_among(&mut board.borrow_mut().inner, index) == StepResult::NeedsDecision {
                return Ok((done, true));
            }
        }
        Ok((n, false))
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
    ) -> crate::error::Result<()> {
        Ok(self.inner.choose(chosen, scores, mode, reason)?)
    }

    /// Path samples the last decision's lookahead evaluated (of `WORK_BUDGET`).
    fn last_work(&self) -> usize {
        self.inner.last_work()
    }

    /// Decide the pending decision with the built-in random walk, under `mode`, saying `why`.
    fn choose_fallback(&mut self, mode: &str, why: &str) -> crate::error::Result<()> {
        Ok(self.inner.choose_fallback(mode, why)?)
    }

    /// `(positions (J, 3) f32, rotations (J, 4) f32 xyzw, root (3,) f64, heading)` on stage.
    #[allow(
        clippy::type_complexity,
        reason = "the tuple is the Python return value, spelled where it is built"
    )]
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
        let pos: Vec<f32> = p.positions.iter().flat_map(glam::Vec3::to_array).collect();
        let rot: Vec<f32> = p.rotations.iter().flat_map(glam::Quat::to_array).collect();
        Ok((
            to_array2(j, 3, pos)?.into_pyarray(py),
            to_array2(j, 4, rot)?.into_pyarray(py),
            Array1::from_vec(p.root.to_array().to_vec()).into_pyarray(py),
            p.heading,
        ))
    }

    /// Where feet are held: `blends`, `everywhere` or `off`; setting it lets go of every lock.
    #[getter]
    fn get_foot_lock(&self) -> &'static str {
        self.inner.foot_lock().name()
    }

    #[setter]
    fn set_foot_lock(&mut self, name: &str) -> PyResult<()> {
        self.inner.set_foot_lock(foot_lock(name)?);
        Ok(())
    }

    /// The music the phase lock follows: `(seconds per measure, phase 0..1, at time,
    /// confidence 0..1)`, or None for the recorded tempo; with what the clock hears of the
    /// audio (loudness dBFS, onsets per second), which the `music` mode follows.
    #[pyo3(signature = (music = None, loudness = None, onset_rate = None))]
    fn set_music(
        &mut self,
        music: Option<(f64, f64, f64, f64)>,
        loudness: Option<f64>,
        onset_rate: Option<f64>,
    ) -> crate::error::Result<()> {
        let music = music
            .map(|(period, phase, time, conf)| MusicReading::new(period, phase, time, conf))
            .transpose()?
            .map(|m| m.with_audio(loudness, onset_rate));
        self.inner.set_music(music);
        Ok(())
    }

    /// How the performer moves now, one value per name of `QUALITY_NAMES`, or None to
    /// forget it (what `mirror` and `contrast` answer).
    #[pyo3(signature = (qualities = None))]
    fn set_performer_qualities(&mut self, qualities: Option<[f64; Qualities::COUNT]>) {
        self.inner
            .set_performer_qualities(qualities.map(Qualities::from_array));
    }

    /// The music's energy (0..1, smoothed) as the `music` mode follows it, or None.
    #[getter]
    fn music_energy(&self) -> Option<f64> {
        self.inner.music_energy()
    }

    /// The playback rate of the last tick (1: the recorded tempo).
    #[getter]
    fn warp(&self) -> f64 {
        self.inner.warp()
    }

    /// The phase lock's band: the rate stays within `1 ± band`.
    #[getter]
    fn get_warp_band(&self) -> f64 {
        self.inner.warp_band()
    }

    #[setter]
    fn set_warp_band(&mut self, band: f64) -> crate::error::Result<()> {
        Ok(self.inner.set_warp_band(band)?)
    }

    /// Whether the phase lock follows the music (a measure graph, a confident clock).
    #[getter]
    fn phase_locked(&self) -> bool {
        self.inner.phase_locked()
    }

    /// Seconds the dancer's measure is ahead of the music's (negative: behind), or None.
    #[getter]
    fn phase_error(&self) -> Option<f64> {
        self.inner.phase_error()
    }

    /// How fast the dancer's path slides now, on top of its moves, `(vx, vz)` m/s (the
    /// mode's `steer` at most).
    #[getter]
    fn slide(&self) -> (f64, f64) {
        let s = self.inner.slide();
        (s[0], s[1])
    }

    /// How the stage is kept: `(meters past its edge now, the most ever, seconds past it)`,
    /// read from the root shown at each tick.
    #[getter]
    fn off_stage(&self) -> (f64, f64, f64) {
        self.inner.off_stage()
    }

    /// Per leg of the graph, whether its foot is held now.
    #[getter]
    fn feet_locked(&self) -> Vec<bool> {
        let m = self.inner.feet_locked();
        (0..self.inner.graph().legs().len())
            .map(|i| m & (1 << i) != 0)
            .collect()
    }

    /// The current edge's floor transform onto the stage, `(x0, z0, theta)` (the `start` of
    /// `MotionGraph.synthesize` for a walk from here).
    #[getter]
    fn transform(&self) -> (f64, f64, f64) {
        let f = self.inner.transform();
        (f.x0, f.z0, f.theta)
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

    /// The active native mode's name (`external` for Python modes).
    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.mode().name()
    }

    /// The stage, `(width, depth)` meters.
    #[getter]
    fn stage(&self) -> (f64, f64) {
        (self.inner.stage.width, self.inner.stage.depth)
    }

    /// Where the dancer is in the music: `{measure, phase, beats, beat}`, or None in a free
    /// graph.
    fn meter<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(m) = self.inner.meter() else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("measure", m.measure)?;
        d.set_item("phase", m.phase)?;
        d.set_item("beats", m.beats)?;
        d.set_item("beat", m.beat)?;
        Ok(Some(d))
    }

    /// The last decision as a dict of the core's `Decision` fields, or None.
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
