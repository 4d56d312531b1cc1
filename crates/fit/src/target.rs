//! The numbers a fit is scored against: the paper's (Case 1 and Table 2), or any
//! list of the same shape read from JSON.

use serde::{Deserialize, Serialize};

/// Which metric of an iteration a number is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// RMSE of x (mm), eq. (38).
    RmseX,
    /// MaxAE of x (mm), eq. (39).
    MaxaeX,
    /// RMSE of z (mm).
    RmseZ,
    /// MaxAE of z (mm).
    MaxaeZ,
}

impl Metric {
    /// Its value in `m`.
    #[must_use]
    pub fn of(self, m: &deltacell_run_folder::IterationMetrics) -> f64 {
        match self {
            Self::RmseX => m.rmse_mm.x,
            Self::MaxaeX => m.maxae_mm.x,
            Self::RmseZ => m.rmse_mm.z,
            Self::MaxaeZ => m.maxae_mm.z,
        }
    }

    /// How the paper's tables name it.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::RmseX => "RMSE x",
            Self::MaxaeX => "MaxAE x",
            Self::RmseZ => "RMSE z",
            Self::MaxaeZ => "MaxAE z",
        }
    }
}

/// Which experiment a number comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Case {
    /// Case 1: the reading as configured.
    Case1,
    /// Case 2: the same reading with the paper's payload (+0.2 kg from k = 30).
    Case2,
}

/// One reported number: a metric of one controller kind at one iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Where the paper reports it (or what a target file calls it).
    pub source: String,
    /// The controller kind it is of: `mbilc`, `pid` or `pdilc` (the first
    /// `[[controller]]` of that kind in the config).
    pub kind: String,
    /// The experiment.
    pub case: Case,
    /// The iteration.
    pub k: u32,
    /// The metric.
    pub metric: Metric,
    /// The reported value (mm).
    pub value: f64,
    /// Fitted (true) or held out (false: reported as it comes, never searched on).
    pub fitted: bool,
}

impl Target {
    fn new(source: &str, kind: &str, case: Case, k: u32, metric: Metric, value: f64) -> Self {
        Self {
            source: source.to_string(),
            kind: kind.to_string(),
            case,
            k,
            metric,
            value,
            // Everything of Case 1, and Table 2 before the payload (k < 30:
            // the same runs as Case 1), is fitted; the rest is held out.
            fitted: case == Case::Case1,
        }
    }
}

/// The numbers the paper reports, x and z in mm. Table 2's iterations 1 and 10
/// precede the payload (iteration 30), so they are numbers of Case 1's run and
/// fitted; its RMSE x at k = 1 is the 2.17 mm of the text and counted once.
/// Table 2 at k = 30, 50, 90 is held out.
#[must_use]
pub fn paper() -> Vec<Target> {
    use Metric::{MaxaeX, MaxaeZ, RmseX, RmseZ};
    let text = "Case 1 text";
    let t2 = "Table 2";
    let mut t = vec![
        Target::new(text, "mbilc", Case::Case1, 1, RmseX, 2.17),
        Target::new(t2, "mbilc", Case::Case1, 10, RmseX, 1.60),
        Target::new(text, "mbilc", Case::Case1, 90, RmseX, 0.06),
        Target::new(text, "pid", Case::Case1, 90, RmseX, 1.48),
        Target::new(text, "pdilc", Case::Case1, 90, RmseX, 0.12),
    ];
    let table2: [(u32, [f64; 4]); 5] = [
        (1, [2.17, 3.43, 1.10, 2.40]),
        (10, [1.60, 2.21, 0.85, 1.73]),
        (30, [2.76, 4.02, 1.30, 2.73]),
        (50, [1.22, 1.85, 0.58, 1.16]),
        (90, [0.20, 0.33, 0.16, 0.33]),
    ];
    for (k, row) in table2 {
        let case = if k < 30 { Case::Case1 } else { Case::Case2 };
        for (metric, v) in [RmseX, MaxaeX, RmseZ, MaxaeZ].into_iter().zip(row) {
            if case == Case::Case1 && metric == RmseX {
                continue; // the text's numbers, above
            }
            t.push(Target::new(t2, "mbilc", case, k, metric, v));
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_has_eleven_fitted_and_twelve_held_out_numbers() {
        let t = paper();
        assert_eq!(t.iter().filter(|t| t.fitted).count(), 11);
        assert_eq!(t.iter().filter(|t| !t.fitted).count(), 12);
        assert!(t.iter().all(|t| t.fitted == (t.case == Case::Case1)));
        assert!(t.iter().filter(|t| !t.fitted).all(|t| t.k >= 30));
    }
}
