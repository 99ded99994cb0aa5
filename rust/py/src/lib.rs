//! `pyengine._core`: the thin PyO3 binding of `duet-core`.
//!
//! Conventions at the numpy boundary: positions float32 `(F, J, 3)` in the motion's units,
//! quaternions float32 `(F, J, 4)` in **xyzw** order, channel values float64 `(F, C)` in degrees
//! and file units. Heavy calls release the GIL through [`gil::EnterCore`]; core errors become
//! Python exceptions in one place, [`error::to_py`].

mod error;
mod gil;
mod motion;

use pyo3::prelude::*;

/// The native module.
#[pymodule(gil_used = false)]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("BvhError", py.get_type::<error::BvhError>())?;
    m.add("SkeletonError", py.get_type::<error::SkeletonError>())?;
    m.add_class::<motion::PyMotion>()?;
    m.add_function(wrap_pyfunction!(motion::load_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::load_bvh_many, m)?)?;
    m.add_function(wrap_pyfunction!(motion::loads_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::save_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::dumps_bvh, m)?)?;
    m.add_function(wrap_pyfunction!(motion::forward_kinematics, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
