//! The percentiles a latency histogram is reported by: in `latency.json`, the
//! bench's report and the soak's.

use serde::{Deserialize, Serialize};

/// Percentiles of one latency histogram (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Quantiles {
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest value.
    pub max_ns: u64,
    /// Number of values.
    pub count: u64,
}

impl Quantiles {
    /// The known points of the distribution, `(value ns, share of values at or
    /// below it)`: p50, p99, p99.9 and the maximum.
    #[must_use]
    pub fn points(&self) -> [(u64, f64); 4] {
        [
            (self.p50_ns, 0.5),
            (self.p99_ns, 0.99),
            (self.p999_ns, 0.999),
            (self.max_ns, 1.0),
        ]
    }
}
