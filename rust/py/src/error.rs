//! The one place where core errors become Python exceptions.

use duet_core::CoreError;
use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyValueError};

create_exception!(
    pyengine,
    BvhError,
    PyValueError,
    "A BVH file is malformed; the message names the file, the line and what was expected."
);
create_exception!(
    pyengine,
    SkeletonError,
    PyValueError,
    "Two skeletons that must match do not (joints missing, extra, or with other parents)."
);

create_exception!(
    pyengine,
    GraphFileError,
    PyValueError,
    "A graph file is not one, is truncated or corrupt, or was written by another format version."
);

/// A binding call's failure: the core's (mapped by [`to_py`]) or Python's own. Methods return
/// [`Result`], so `?` works on both and no call site maps an error by hand.
pub enum Error {
    /// The core refused or failed.
    Core(CoreError),
    /// Python itself raised (a conversion, a callback).
    Py(PyErr),
}

/// The result of a binding call.
pub type Result<T> = std::result::Result<T, Error>;

impl From<CoreError> for Error {
    fn from(e: CoreError) -> Self {
        Error::Core(e)
    }
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error::Py(e)
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> Self {
        match e {
            Error::Core(c) => to_py(c),
            Error::Py(p) => p,
        }
    }
}

/// Map a core error to its Python exception.
pub fn to_py(e: CoreError) -> PyErr {
    match e {
        CoreError::Bvh(b) => BvhError::new_err(b.to_string()),
        CoreError::SkeletonMismatch(_) => SkeletonError::new_err(e.to_string()),
        CoreError::InvalidArgument(m) => PyValueError::new_err(m),
        CoreError::Io { .. } => PyOSError::new_err(e.to_string()),
        CoreError::GraphFile { .. } => GraphFileError::new_err(e.to_string()),
        CoreError::Cancelled => PyKeyboardInterrupt::new_err("cancelled"),
    }
}
