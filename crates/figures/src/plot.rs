//! The paper's figures from a run, drawn with `plotters` as SVG or PNG:
//! - `errors`: RMSE and MaxAE of x and z against the iteration, every controller,
//!   log scale, the payload steps of the schedule marked;
//! - per controller, `tracking-<name>` (x and z error against time), `torques-<name>`
//!   (τ1..τ3 against time) and `path-<name>` (desired and actual path in the x–z
//!   plane), one line per traced iteration;
//! - for a realtime run, `period_jitter` and `round_trip_cdf`, drawn from the only
//!   points `latency.json` keeps: p50, p99, p99.9 and the maximum of each histogram;
//! - from a bench report (`deltacell bench --json`), `bench-transports`: the
//!   event-driven ping-pong round trip of every transport, p50 and p99 bars.
//!
//! PNG text is drawn with DejaVu Sans, compiled in (the `dejavu` crate): nothing of
//! the system's fonts is used. SVG text names `sans-serif`, laid out with the same
//! font's metrics.
//!
//! One module per figure family (`errors`, `traces`, `latency`, `profiles`,
//! `transports`), on the parts they share (`style`, `frame`, `scale`, and
//! `backend`, which draws a figure as SVG or PNG); `render` draws a run's
//! figures, `options` says what with.

mod backend;
mod errors;
mod frame;
mod latency;
mod options;
mod profiles;
mod render;
mod scale;
mod style;
mod traces;
mod transports;

pub use options::{Figure, Format, Options, PaperPoint, PayloadMark};
pub use profiles::{ProfilePanel, profiles};
pub use render::render;
pub use transports::{BENCH_TRANSPORTS, render_bench};
