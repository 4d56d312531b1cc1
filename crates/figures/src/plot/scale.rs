//! The axes' ranges (log and linear, padded) and the thinning of a long trace to
//! what a figure can show without losing a peak.

/// `(lo, hi)` of a log axis covering `values` (positive, finite ones), padded.
pub(super) fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    let (lo, hi) = if hi / lo < 10.0 {
        let mid = (lo * hi).sqrt();
        (mid / 3.2, mid * 3.2)
    } else {
        (lo, hi)
    };
    (lo / 1.6, hi * 1.6)
}

/// `(lo, hi)` of a linear axis covering `values`, padded by 5 %.
pub(super) fn lin_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05)
        .max(1e-9)
        .max(hi.abs().max(lo.abs()) * 1e-6);
    (lo - pad, hi + pad)
}

/// The points of one series, thinned for a long trace: at most 2 × 2000 points,
/// the smallest and largest of each stretch kept so that no peak is lost.
pub(super) fn thin(t: &[f64], v: &[f64]) -> Vec<(f64, f64)> {
    const MAX: usize = 4000;
    if t.len() <= MAX {
        return t.iter().copied().zip(v.iter().copied()).collect();
    }
    let per = t.len().div_ceil(MAX / 2);
    let mut out = Vec::with_capacity(MAX + 2);
    for start in (0..t.len()).step_by(per) {
        let end = (start + per).min(t.len());
        let (mut lo, mut hi) = (start, start);
        for j in start..end {
            if v[j] < v[lo] {
                lo = j;
            }
            if v[j] > v[hi] {
                hi = j;
            }
        }
        for j in if lo <= hi { [lo, hi] } else { [hi, lo] } {
            out.push((t[j], v[j]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_trace_is_thinned_without_losing_its_peaks() {
        let t: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut v = vec![0.0; 10_000];
        v[4321] = 7.0;
        v[8765] = -3.0;
        let p = thin(&t, &v);
        assert!(p.len() <= 4002, "{}", p.len());
        assert!(p.contains(&(4321.0, 7.0)) && p.contains(&(8765.0, -3.0)));
        assert!(p.windows(2).all(|w| w[0].0 <= w[1].0), "in time order");
        assert_eq!(thin(&t[..10], &v[..10]).len(), 10);
    }

    #[test]
    fn log_ranges_cover_their_values() {
        let (lo, hi) = log_range([0.5, 13.0, 0.0, f64::NAN].into_iter());
        assert!(lo < 0.5 && hi > 13.0 && lo > 0.0);
        let (lo, hi) = log_range(std::iter::empty());
        assert!(lo > 0.0 && hi > lo);
    }
}
