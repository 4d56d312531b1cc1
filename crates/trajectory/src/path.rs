use nalgebra::Vector3;

use crate::Quintic;

/// Task-space position, velocity and acceleration of the platform at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Position x_d (m).
    pub p: Vector3<f64>,
    /// Velocity ẋ_d (m/s).
    pub v: Vector3<f64>,
    /// Acceleration ẍ_d (m/s²).
    pub a: Vector3<f64>,
}

/// The shape of the transit: how z leaves the straight line between the two
/// positions. The paper says only "with a height of transit equal to 0.04 m".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Transit {
    /// x, y and z move over the whole leg (each a quintic); z also rises by the
    /// transit height over the first half of the leg and falls back over the second,
    /// each half a quintic (delta-model.md's reading).
    #[default]
    Halves,
    /// x, y and z move over the whole leg; z also carries one smooth bump
    /// h·64 s³(1 − s)³, s = t/t_leg, at rest at both ends.
    Bump,
    /// Lift, move, set down: z rises by the transit height over the first third
    /// of the leg, x and y then move over the middle third, z falls back over the
    /// last third (each a quintic): a gate-shaped pick-and-place path.
    Sequential,
}

/// The paper's Case 1 cycle: `start` → `end` in `out_duration`, then back to
/// `start` in `back_duration`, each leg a quintic in x, y and z (eq. 37) with a
/// transit of `transit_height` shaped as [`Transit`] says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickPlacePath {
    /// Pick position (m); also where each iteration starts and ends.
    pub start: Vector3<f64>,
    /// Place position (m).
    pub end: Vector3<f64>,
    /// Height of the transit (m), ≥ 0.
    pub transit_height: f64,
    /// Duration of the leg out, start → end (s).
    pub out_duration: f64,
    /// Duration of the leg back, end → start (s).
    pub back_duration: f64,
    /// The transit's shape.
    pub transit: Transit,
}

impl PickPlacePath {
    /// The path of the paper's Case 1: (−0.15, 0, −0.37) m → (0.15, 0, −0.37) m and
    /// back, 0.04 m transit height, 0.4 s per leg, the transit in two halves
    /// (delta-model.md's reading).
    #[must_use]
    pub fn paper() -> Self {
        Self {
            start: Vector3::new(-0.15, 0.0, -0.37),
            end: Vector3::new(0.15, 0.0, -0.37),
            transit_height: 0.04,
            out_duration: 0.4,
            back_duration: 0.4,
            transit: Transit::Halves,
        }
    }

    /// Duration of one iteration: out and back.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.out_duration + self.back_duration
    }

    /// The path at `t` seconds into the iteration (held at the start outside it).
    #[must_use]
    pub fn eval(&self, t: f64) -> Waypoint {
        let (from, to, tau, tl) = if t < self.out_duration {
            (self.start, self.end, t.max(0.0), self.out_duration)
        } else if t < self.duration() {
            (
                self.end,
                self.start,
                t - self.out_duration,
                self.back_duration,
            )
        } else {
            (self.start, self.start, 0.0, self.back_duration)
        };
        // The move along the line, and when it happens within the leg.
        let (move_from, move_len) = match self.transit {
            Transit::Halves | Transit::Bump => (0.0, tl),
            Transit::Sequential => (tl / 3.0, tl / 3.0),
        };
        let mut w = Waypoint {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
        };
        for axis in 0..3 {
            let [p, v, a] = Quintic {
                start: from[axis],
                end: to[axis],
                duration: move_len,
            }
            .eval(tau - move_from);
            w.p[axis] = p;
            w.v[axis] = v;
            w.a[axis] = a;
        }
        let h = self.transit_height;
        let rise_fall = |part: f64| {
            if tau < part {
                Quintic {
                    start: 0.0,
                    end: h,
                    duration: part,
                }
                .eval(tau)
            } else if tau < tl - part {
                [h, 0.0, 0.0]
            } else {
                Quintic {
                    start: h,
                    end: 0.0,
                    duration: part,
                }
                .eval(tau - (tl - part))
            }
        };
        let hump = match self.transit {
            Transit::Halves => rise_fall(0.5 * tl),
            Transit::Sequential => rise_fall(tl / 3.0),
            Transit::Bump => bump(h, tau, tl),
        };
        w.p.z += hump[0];
        w.v.z += hump[1];
        w.a.z += hump[2];
        w
    }
}

/// h·64 s³(1 − s)³ over [0, tl] with its first two time derivatives: peak h at
/// s = ½, velocity and acceleration zero at both ends.
fn bump(h: f64, t: f64, tl: f64) -> [f64; 3] {
    let s = (t / tl).clamp(0.0, 1.0);
    let (a, b) = (s, 1.0 - s);
    let p = 64.0 * a.powi(3) * b.powi(3);
    // d/ds = 192 s²(1 − s)²(1 − 2s); d²/ds² = 192 [ (2s − 6s² + 4s³)(1 − 2s) − 2 s²(1 − s)² ].
    let g = a * a * b * b;
    let dg = 2.0 * s - 6.0 * s * s + 4.0 * s * s * s;
    let v = 192.0 * g * (1.0 - 2.0 * s);
    let acc = 192.0 * (dg * (1.0 - 2.0 * s) - 2.0 * g);
    [h * p, h * v / tl, h * acc / (tl * tl)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shape starts and ends each leg at rest on the line, is continuous,
    /// and its velocity and acceleration are the finite differences of its
    /// position.
    #[test]
    fn every_transit_is_smooth_and_its_derivatives_match_finite_differences() {
        for transit in [Transit::Halves, Transit::Bump, Transit::Sequential] {
            let path = PickPlacePath {
                out_duration: 0.6,
                back_duration: 0.4,
                transit,
                ..PickPlacePath::paper()
            };
            for t in [0.0, 0.6, 1.0 - 1e-12] {
                let w = path.eval(t);
                assert!(w.v.norm() < 1e-9 && w.a.norm() < 1e-6, "{transit:?} t={t}");
            }
            assert!((path.eval(0.6).p - path.end).norm() < 1e-12);
            let dt = 1e-6;
            let mut t = 0.013;
            let mut peak: f64 = 0.0;
            while t < 0.99 {
                let (a, b, c) = (path.eval(t - dt), path.eval(t), path.eval(t + dt));
                let v = (c.p - a.p) / (2.0 * dt);
                let acc = (c.v - a.v) / (2.0 * dt);
                assert!((v - b.v).norm() < 1e-5, "{transit:?} v at {t}");
                assert!((acc - b.a).norm() < 1e-3, "{transit:?} a at {t}");
                peak = peak.max(b.p.z - path.start.z);
                t += 0.0173;
            }
            assert!((peak - 0.04).abs() < 2e-3, "{transit:?} peak {peak}");
        }
    }
}
