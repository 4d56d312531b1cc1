use deltacell_telemetry::Quantiles;
use hdrhistogram::Histogram;

/// A latency histogram in nanoseconds, 1 ns to 100 s at 3 significant digits.
/// Memory is allocated once in [`Latency::new`]; [`Latency::record`] never allocates.
#[derive(Debug, Clone)]
pub struct Latency {
    hist: Histogram<u64>,
    /// Values beyond the range, clamped to its top.
    clamped: u64,
}

const HIGHEST_NS: u64 = 100_000_000_000;

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    /// An empty histogram.
    #[must_use]
    pub fn new() -> Self {
        Self {
            hist: Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("static bounds are valid"),
            clamped: 0,
        }
    }

    /// Records one value (ns); values of 0 count as 1 ns, values beyond 100 s as 100 s.
    pub fn record(&mut self, ns: u64) {
        let v = ns.clamp(1, HIGHEST_NS);
        if v != ns && ns > HIGHEST_NS {
            self.clamped += 1;
        }
        // In range by construction: cannot fail, never resizes.
        let _ = self.hist.record(v);
    }

    /// Adds every value of `other`.
    pub fn merge(&mut self, other: &Self) {
        let _ = self.hist.add(&other.hist);
        self.clamped += other.clamped;
    }

    /// Number of values recorded.
    #[must_use]
    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    /// The mean (ns, to the histogram's 3 digits): what a sum of these values
    /// takes per value, stalls included; 0 if empty.
    #[must_use]
    pub fn mean_ns(&self) -> f64 {
        if self.hist.is_empty() {
            0.0
        } else {
            self.hist.mean()
        }
    }

    /// p50, p99, p99.9, max and count, in the run folder's form (`latency.json`
    /// holds them as they are).
    #[must_use]
    pub fn summary(&self) -> Quantiles {
        if self.hist.is_empty() {
            return Quantiles::default();
        }
        Quantiles {
            p50_ns: self.hist.value_at_quantile(0.5),
            p99_ns: self.hist.value_at_quantile(0.99),
            p999_ns: self.hist.value_at_quantile(0.999),
            max_ns: self.hist.max(),
            count: self.hist.len(),
        }
    }
}
