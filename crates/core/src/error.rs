//! Errors of the core model.

use std::path::PathBuf;

/// What can go wrong when building or loading core types.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// An image file could not be read or decoded.
    #[error("{path}: cannot read image: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A data file (a point cloud, a table) that does not hold what its format says.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the header line or field.
        message: String,
    },
    /// Buffers whose sizes disagree (for example colours that do not match positions).
    #[error("{what}: expected {expected} elements, found {found}")]
    SizeMismatch {
        /// Which buffer.
        what: String,
        /// The size it should have.
        expected: usize,
        /// The size it has.
        found: usize,
    },
    /// An index that points past the end of a buffer.
    #[error("{what}: index {index} out of range for length {len}")]
    IndexOutOfRange {
        /// Which buffer.
        what: String,
        /// The index.
        index: usize,
        /// The buffer length.
        len: usize,
    },
    /// Anything else that makes a value unusable.
    #[error("{0}")]
    Invalid(String),
}
