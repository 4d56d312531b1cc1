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

/// The paper's Case 1 cycle: `start` → `end` → `start`, each leg a quintic of
/// `leg_duration` in x, y and z, with a transit hump on z that rises by
/// `transit_height` over the first half of each leg and falls back over the second
/// (each half a quintic), so the platform lifts off and sets down vertically at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickPlacePath {
    /// Pick position (m); also where each iteration starts and ends.
    pub start: Vector3<f64>,
    /// Place position (m).
    pub end: Vector3<f64>,
    /// Height of the transit hump (m), ≥ 0.
    pub transit_height: f64,
    /// Duration of one leg (s); the cycle lasts two legs.
    pub leg_duration: f64,
}

impl PickPlacePath {
    /// The path of the paper's Case 1: (−0.15, 0, −0.37) m → (0.15, 0, −0.37) m and
    /// back, 0.04 m transit height, 0.4 s per leg (delta-model.md's reading).
    #[must_use]
    pub fn paper() -> Self {
        Self {
            start: Vector3::new(-0.15, 0.0, -0.37),
            end: Vector3::new(0.15, 0.0, -0.37),
            transit_height: 0.04,
            leg_duration: 0.4,
        }
    }

    /// Duration of one iteration: out and back.
    #[must_use]
    pub fn duration(&self) -> f64 {
        2.0 * self.leg_duration
    }

    /// The path at `t` seconds into the iteration (held at the start outside it).
    #[must_use]
    pub fn eval(&self, t: f64) -> Waypoint {
        let tl = self.leg_duration;
        let (from, to, tau) = if t < tl {
            (self.start, self.end, t.max(0.0))
        } else if t < 2.0 * tl {
            (self.end, self.start, t - tl)
        } else {
            (self.start, self.start, 0.0)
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
                duration: tl,
            }
            .eval(tau);
            w.p[axis] = p;
            w.v[axis] = v;
            w.a[axis] = a;
        }
        let half = 0.5 * tl;
        let hump = if tau < half {
            Quintic {
                start: 0.0,
                end: self.transit_height,
                duration: half,
            }
            .eval(tau)
        } else {
            Quintic {
                start: self.transit_height,
                end: 0.0,
                duration: half,
            }
            .eval(tau - half)
        };
        w.p.z += hump[0];
        w.v.z += hump[1];
        w.a.z += hump[2];
        w
    }
}
