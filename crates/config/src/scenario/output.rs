//! `[output]`: the traced iterations and the record's queue.

use crate::raw;

use super::cell::MAX_ITERATIONS;
use super::check::{Check, ConfigError};

/// `[output]`: traced iterations and the record's queue.
pub(super) fn output(c: &Check<'_>, o: &raw::Output) -> Result<(), ConfigError> {
    for (n, k) in o.trace_iterations.iter().enumerate() {
        if *k < 1 || *k > MAX_ITERATIONS {
            return Err(c.fail(
                &format!("output.trace_iterations[{n}]"),
                format!("{k}: expected an iteration 1 ≤ value ≤ {MAX_ITERATIONS}"),
            ));
        }
    }

    if !(1024..=1 << 24).contains(&o.record_queue) {
        return Err(c.fail(
            "output.record_queue",
            format!(
                "{}: expected an integer 1024 ≤ value ≤ 16777216 (items)",
                o.record_queue
            ),
        ));
    }
    Ok(())
}
