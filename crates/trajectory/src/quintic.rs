/// The quintic of eq. (37): x(t) = x_i + (x_f − x_i)(6s⁵ − 15s⁴ + 10s³), s = t/t_f,
/// with zero velocity and acceleration at both ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    /// x_i, the value at t = 0.
    pub start: f64,
    /// x_f, the value at t = t_f.
    pub end: f64,
    /// t_f (s), > 0.
    pub duration: f64,
}

impl Quintic {
    /// Position, velocity and acceleration at `t`; held at the end values outside
    /// `[0, t_f]`.
    #[must_use]
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let tf = self.duration;
        let s = (t / tf).clamp(0.0, 1.0);
        let d = self.end - self.start;
        let (s2, s3) = (s * s, s * s * s);
        [
            self.start + d * s3 * (10.0 - 15.0 * s + 6.0 * s2),
            d * 30.0 * s2 * (1.0 - 2.0 * s + s2) / tf,
            d * 60.0 * s * (1.0 - 3.0 * s + 2.0 * s2) / (tf * tf),
        ]
    }
}
