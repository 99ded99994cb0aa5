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
