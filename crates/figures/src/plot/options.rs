//! What the figures are drawn with beyond the run's own files (the file format,
//! the payload schedule, the paper's numbers), and what a drawn figure is.

/// The file format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// Scalable vector graphics (text as text).
    #[default]
    Svg,
    /// Portable network graphics (RGB, 8 bit).
    Png,
}

impl Format {
    /// The file extension, without the dot.
    #[must_use]
    pub fn extension(self) -> &'static str {
        match self {
            Self::Svg => "svg",
            Self::Png => "png",
        }
    }
}

/// A payload the plant carries over a range of iterations (from the config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadMark {
    /// First iteration carrying it.
    pub from_iteration: u32,
    /// Last iteration carrying it.
    pub to_iteration: u32,
    /// Its mass (kg).
    pub mass_kg: f64,
}

/// A number the paper reports, drawn beside a controller of its kind.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperPoint {
    /// The controller kind (`mbilc`, `pid`, `pdilc`).
    pub kind: String,
    /// The iteration.
    pub k: u32,
    /// The panel: 0 RMSE x, 1 RMSE z, 2 MaxAE x, 3 MaxAE z.
    pub panel: usize,
    /// The value (mm).
    pub value: f64,
}

/// What the figures are drawn with beyond the run's own files.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Options {
    /// SVG or PNG.
    pub format: Format,
    /// The payload schedule of the run's config, or `None` if the config could not
    /// be read (the iteration figure then says so).
    pub payload: Option<Vec<PayloadMark>>,
    /// The paper's numbers to mark on the iteration figure (triangles).
    pub paper: Vec<PaperPoint>,
}

/// One drawn figure, not yet written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Figure {
    /// File name, e.g. `errors.svg`.
    pub file: String,
    /// What it shows (a caption for the report).
    pub caption: String,
    /// The file's bytes.
    pub bytes: Vec<u8>,
}
