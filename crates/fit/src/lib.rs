//! Which reading of the paper reproduces it: a seeded search over named config
//! keys (the readings of its gaps, [`knob::shipped`]) against the numbers it
//! reports ([`target::paper`]).
//!
//! The objective is the mean squared log ratio of ours against the paper's over
//! the *fitted* numbers (Case 1, and Table 2 before the payload); the *held-out*
//! ones (Table 2 from k = 30, the Case 2 claims) are run and reported for the
//! best reading only, as they come, and never searched on. A number a reading
//! does not reach (its controller diverged first) counts as 1000× off.
//!
//! [`search::fit`] evaluates a space-filling start on every core, refines the
//! best starts by Nelder–Mead (argmin) over the range knobs and a sweep of the
//! choice knobs, and profiles the objective along each knob at the best: where
//! no reading gets close, the profiles show which numbers pull which knob apart.

pub mod claims;
pub mod eval;
pub mod knob;
pub mod report;
pub mod search;
pub mod target;

pub use knob::{Domain, Knob, Value};
pub use search::{Evaluation, Fit, FitError, Options, Problem, Reading, fit, read};
pub use target::{Case, Metric, Target};
