//! What can fail in drawing and writing figures, named for what failed. (A run
//! folder that cannot be read is an [`InputError`](crate::InputError): bad input,
//! not a failure of this crate.)
//!
//! A variant's message says what failed; the cause is its `source`, not repeated
//! in the message (print with `{:#}`).

use std::io;
use std::path::PathBuf;

use plotters::prelude::{BitMapBackend, DrawingAreaErrorKind, DrawingBackend};
use thiserror::Error;

/// A figure that could not be drawn, or a file that could not be written.
#[derive(Debug, Error)]
pub enum FigureError {
    /// Drawing a figure in memory failed: nothing was written.
    #[error("drawing {figure}")]
    Draw {
        /// The figure's file name (`errors.svg`).
        figure: String,
        /// What failed.
        #[source]
        source: DrawError,
    },
    /// The folder for the figures cannot be created.
    #[error("creating {}", dir.display())]
    CreateDir {
        /// The folder.
        dir: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// A file cannot be written whole (its temporary file is removed).
    #[error("writing {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
}

/// plotters' error on the bitmap backend (PNG figures).
pub type BitmapError = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

/// What failed in drawing a figure: plotters on the backend drawn to (its error
/// type is the backend's), or the PNG encoder.
#[derive(Debug, Error)]
pub enum DrawError {
    /// plotters, drawing an SVG figure.
    #[error(transparent)]
    Svg(DrawingAreaErrorKind<io::Error>),
    /// plotters, drawing a PNG figure's bitmap.
    #[error(transparent)]
    Bitmap(DrawingAreaErrorKind<BitmapError>),
    /// Encoding the bitmap as PNG.
    #[error(transparent)]
    Png(#[from] png::EncodingError),
}
