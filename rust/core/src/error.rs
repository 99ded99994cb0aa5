//! Error types. A [`BvhError`] always names the source, the line and what was expected.

use std::fmt;

/// A BVH file could not be read: where, and what was expected there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BvhError {
    /// The file (or other source) being parsed.
    pub source_name: String,
    /// 1-based line of the offending token (0 when the error is not tied to a line).
    pub line: usize,
    /// What was wrong and what was expected.
    pub message: String,
}

impl fmt::Display for BvhError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}: {}", self.source_name, self.line, self.message)
        } else {
            write!(f, "{}: {}", self.source_name, self.message)
        }
    }
}

impl std::error::Error for BvhError {}

/// Errors of the core outside BVH parsing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoreError {
    /// A BVH parse error.
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// Two skeletons that must match do not.
    #[error("skeleton mismatch: {0}")]
    SkeletonMismatch(String),
    /// An argument is out of its valid range.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A long computation was stopped through its progress handle.
    #[error("cancelled")]
    Cancelled,
    /// A graph file is not one, is truncated, corrupt or from another format version.
    #[error("{path}: {message}")]
    GraphFile {
        /// The file.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        message: String,
    },
}

/// A number as a person writes it in a message: `1e300`, not three hundred digits.
#[must_use]
pub fn shown(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}
