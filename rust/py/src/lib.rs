//! `pyengine._core`: the thin `PyO3` binding of `duet-core`.
//!
//! Conventions at the numpy boundary: positions float32 `(F, J, 3)` in the motion's units,
//! quaternions float32 `(F, J, 4)` in **xyzw** order, channel values float64 `(F, C)` in degrees
//! and file units. Heavy calls release the GIL through [`gil::EnterCore`]; core errors become
//! Python exceptions in one place, [`error::to_py`], which methods reach through
//! [`error::Result`]: `?` works on the core's errors and Python's alike.
#![allow(
    clippy::needless_pass_by_value,
    reason = "PyO3 extracts Python arguments as owned values"
)]

mod echo;
mod error;
mod gesture;
mod gil;
mod graph;
mod motion;
mod qualities;
mod search;
mod sim;
mod style;
mod writer;

use pyo3::prelude::*;

/// The native module.
#[pymodule(gil_used = false)]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("BvhError", py.get_type::<error::BvhError>())?;
    m.add("SkeletonError", py.get_type::<error::SkeletonError>())?;
    m.add("GraphFileError", py.get_type::<error::GraphFileError>())?;
    m.add_class::<motion::PyMotion>()?;
    m.add_class::<graph::PyMotionGraph>()?;
    m.add_class::<search::PyPairSearch>()?;
    m.add_class::<search::PyCandidates>()?;
    m.add_class::<sim::PySim>()?;
    m.add_class::<sim::PyCommitments>()?;
    m.add_class::<qualities::PyQualityTracker>()?;
    m.add_class::<gesture::PyGestureTemplate>()?;
    m.add_class::<gesture::PyGestureSpotter>()?;
    m.add(
        "GESTURE_THRESHOLD",
        duet_core::analysis::gesture::DEFAULT_THRESHOLD,
    )?;
    m.add(
        "GESTURE_REFRACTORY",
        duet_core::analysis::gesture::DEFAULT_REFRACTORY,
    )?;
    m.add("STILL_SPEED", duet_core::analysis::phrases::STILL)?;
    m.add_class::<echo::PyPhraseIndex>()?;
    m.add_class::<style::PyStyleModel>()?;
    m.add_function(wrap_pyfunction!(style::style_features, m)?)?;
    m.add("PHRASE_FEATURE", duet_core::analysis::phrases::FEATURE)?;
    m.add(
        "PERFORMER_HISTORY_STEP",
        duet_core::sim::PERFORMER_HISTORY_STEP,
    )?;
    m.add("GRAPH_FILE_VERSION", duet_core::io::graph_file::VERSION)?;
    m.add_function(wrap_pyfunction!(qualities::movement_qualities, m)?)?;
    m.add(
        "QUALITY_NAMES",
        duet_core::analysis::qualities::Qualities::NAMES.to_vec(),
    )?;
    m.add(
        "DEFAULT_QUALITY_WINDOW",
        duet_core::analysis::qualities::DEFAULT_WINDOW,
    )?;
    m.add_function(wrap_pyfunction!(sim::builtin_modes, m)?)?;
    m.add_function(wrap_pyfunction!(sim::check_mode, m)?)?;
    m.add("DEFAULT_STAGE", sim::default_stage())?;
    m.add("DOWNSTAGE", duet_core::sim::Stage::DOWNSTAGE)?;
    m.add("STAGE_SIDE_RANGE", duet_core::sim::Stage::SIDE_RANGE)?;
    m.add("START_REACH", duet_core::sim::Stage::START_REACH)?;
    m.add("MAX_DANCERS", duet_core::sim::MAX_DANCERS)?;
    m.add("STAGE_TOLERANCE", duet_core::sim::STAGE_TOLERANCE)?;
    m.add("STAGE_GUARD_INSET", duet_core::sim::GUARD_INSET)?;
    m.add(
        "FRAME_TIME_RANGE",
        duet_core::body::motion::FRAME_TIME_RANGE,
    )?;
    m.add("WORK_BUDGET", duet_core::sim::WORK_BUDGET)?;
    m.add(
        "TRANSITION_METHODS",
        duet_core::graph::TransitionMethod::NAMES.to_vec(),
    )?;
    m.add("DEFAULT_COVERAGE", duet_core::graph::DEFAULT_COVERAGE)?;
    m.add(
        "FOOT_LOCK_MODES",
        duet_core::graph::locker::FootLock::NAMES.to_vec(),
    )?;
    m.add("FOOT_RULE", sim::foot_rule(py)?)?;
    m.add("PHASE_LOCK", sim::phase_lock(py)?)?;
    m.add("BUILD_STAGES", duet_core::graph::BuildStage::NAMES.to_vec())?;
    m.add_function(wrap_pyfunction!(motion::unit_to_meters, m)?)?;
    let units: Vec<&str> = duet_core::units::Unit::ALL
        .iter()
        .map(|u| u.name())
        .collect();
    m.add("UNITS", units)?;
    m.add_function(wrap_pyfunction!(motion::carrier_joint, m)?)?;
    m.add_function(wrap_pyfunction!(motion::joint_side, m)?)?;
    m.add_class::<writer::PyBvhWriter>()?;
    m.add_function(wrap_pyfunction!(writer::repair_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(writer::global_to_local, m)?)?;
    m.add_function(wrap_pyfunction!(graph::frame_distance, m)?)?;
    m.add_function(wrap_pyfunction!(graph::distance_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(graph::default_joint_weight, m)?)?;
    m.add_function(wrap_pyfunction!(graph::transition_candidates, m)?)?;
    m.add_function(wrap_pyfunction!(graph::build_graph, m)?)?;
    m.add_function(wrap_pyfunction!(graph::extend_graph, m)?)?;
    m.add_function(wrap_pyfunction!(graph::load_graph, m)?)?;
    m.add_function(wrap_pyfunction!(graph::loads_graph, m)?)?;
    m.add_function(wrap_pyfunction!(graph::save_graph, m)?)?;
    m.add_function(wrap_pyfunction!(graph::dumps_graph, m)?)?;
    m.add_function(wrap_pyfunction!(motion::load_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::load_bvh_many, m)?)?;
    m.add_function(wrap_pyfunction!(motion::loads_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::save_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::dumps_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::forward_kinematics, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // Whether this core was built without optimisations (`duet doctor` warns of it).
    m.add("DEBUG_BUILD", cfg!(debug_assertions))?;
    Ok(())
}
