//! Why a cycle payload or its `ros2msg` definition could not be read back (by
//! `cdr::Layout`, as a viewer reads them): typed, each variant with the data it
//! names, its message the words a reader has always shown.

use serde::de::value::Error as DeError;
use thiserror::Error;

/// A CDR payload or definition this reader refuses, and why.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CdrError {
    /// A definition line that is not `<primitive>[<n>] <name>` with a primitive
    /// the writer's definitions use.
    #[error("unsupported definition line {line:?}")]
    UnsupportedLine {
        /// The line, its comment cut off.
        line: String,
    },
    /// A payload that does not begin with the little-endian CDR encapsulation
    /// header.
    #[error("not a little-endian CDR payload")]
    NotLittleEndian,
    /// A payload that ends inside a field.
    #[error("the payload ends in {field}")]
    Truncated {
        /// The field.
        field: String,
    },
    /// A payload longer than its fields.
    #[error("{extra} bytes beyond the last field")]
    TrailingBytes {
        /// How many bytes follow the last field.
        extra: usize,
    },
    /// Fields not of the shape of the type they are read into.
    #[error(transparent)]
    Shape(#[from] DeError),
}
