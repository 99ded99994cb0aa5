//! Release the GIL around core work, in one place.

use duet_core::CoreError;
use pyo3::prelude::*;

/// Run pure Rust work with the GIL released and map its error to Python.
pub trait EnterCore {
    /// Detach from the interpreter, run `f`, map a [`CoreError`] to its exception.
    fn enter<T, F>(self, f: F) -> PyResult<T>
    where
        F: Send + FnOnce() -> Result<T, CoreError>,
        T: Send;
}

impl EnterCore for Python<'_> {
    fn enter<T, F>(self, f: F) -> PyResult<T>
    where
        F: Send + FnOnce() -> Result<T, CoreError>,
        T: Send,
    {
        self.detach(f).map_err(crate::error::to_py)
    }
}
