use std::f64::consts::TAU;

use deltacell_model::{Delta, DeltaParams, KinematicsError};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use thiserror::Error;

/// The paper's external disturbance d_j(t) = amplitude · ρ · sin(2π f t) on every
/// joint, ρ uniform in [0, 1) from the seeded generator, drawn as [`Draw`] says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Amplitude (N·m).
    pub amplitude: f64,
    /// Frequency f (Hz).
    pub frequency: f64,
    /// When ρ is drawn.
    pub draw: Draw,
}

/// When the disturbance's ρ is drawn: the paper's "rand(k) is a random function
/// taking its values between 0 and 1" can be read per iteration k or per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Draw {
    /// Once per iteration, at its start: ρ_k (delta-model.md's reading).
    #[default]
    PerIteration,
    /// Afresh at every control period, held over it.
    PerSample,
}

/// A payload carried from iteration `from_iteration` to `to_iteration`, inclusive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadStep {
    /// First iteration carrying it (1-based).
    pub from_iteration: u32,
    /// Last iteration carrying it.
    pub to_iteration: u32,
    /// Mass (kg).
    pub mass: f64,
}

/// How the plant integrates and what it adds to the ideal robot.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// Control period h (s): the torque is held over it.
    pub period: f64,
    /// RK4 substeps per period.
    pub substeps: u32,
    /// Per-joint torque limit (N·m); larger commands are clipped and counted.
    pub torque_limit: f64,
    /// Per-joint command limit (N·m): a command beyond it is a fault, refused before
    /// anything moves (a controller gone wrong, not a saturating actuator).
    pub command_limit: f64,
    /// External disturbance.
    pub disturbance: Disturbance,
    /// Payload schedule; overlapping entries add up.
    pub payload: Vec<PayloadStep>,
    /// Seed of the disturbance generator.
    pub seed: u64,
}

impl Default for PlantConfig {
    /// The paper's setting with delta-model.md's defaults: h = 1 ms, 10 RK4 substeps,
    /// 50 N·m limit, d = 0.2·ρ_k·sin(2πt) N·m, no payload, seed 1.
    fn default() -> Self {
        Self {
            period: 1e-3,
            substeps: 10,
            torque_limit: 50.0,
            command_limit: 500.0,
            disturbance: Disturbance {
                amplitude: 0.2,
                frequency: 1.0,
                draw: Draw::PerIteration,
            },
            payload: Vec::new(),
            seed: 1,
        }
    }
}

impl PlantConfig {
    /// Payload carried during iteration `k` (kg).
    #[must_use]
    pub fn payload_at(&self, k: u32) -> f64 {
        self.payload
            .iter()
            .filter(|p| (p.from_iteration..=p.to_iteration).contains(&k))
            .map(|p| p.mass)
            .sum()
    }
}

/// What the plant measures at a sample: the state the controller receives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Iteration (1-based).
    pub k: u32,
    /// Sample index within the iteration.
    pub i: usize,
    /// Time into the iteration (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: Vector3<f64>,
    /// Joint velocities (rad/s).
    pub qd: Vector3<f64>,
}

/// Why the plant stopped. `Copy`: raised inside the cycle.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlantError {
    /// The command holds a NaN or an infinity: refused, nothing integrated.
    #[error("non-finite torque command {0:?}")]
    NonFiniteCommand([f64; 3]),
    /// The command exceeds the command limit: refused, nothing integrated.
    #[error("torque command {command:?} beyond the command limit of {limit} N·m")]
    CommandOutOfLimit {
        /// The command.
        command: [f64; 3],
        /// The limit.
        limit: f64,
    },
    /// The robot left its workspace or reached a singularity during integration.
    #[error("robot left the workspace: {0}")]
    Kinematics(#[from] KinematicsError),
    /// The integrated state became non-finite.
    #[error("integration diverged")]
    Diverged,
}

/// The outcome of one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// The torque actually applied (after clipping), N·m.
    pub torque: Vector3<f64>,
    /// Whether any joint was clipped at the limit.
    pub limited: bool,
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct Plant {
    robot: Delta,
    config: PlantConfig,
    rng: ChaCha8Rng,
    /// ρ_k of the current iteration.
    rho: f64,
    state: Measurement,
}

impl Plant {
    /// The actual robot `params` (without payload; the schedule adds it) under `config`.
    #[must_use]
    pub fn new(params: DeltaParams, config: PlantConfig) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Self {
            robot: Delta::new(params),
            config,
            rng,
            rho: 0.0,
            state: Measurement {
                k: 0,
                i: 0,
                t: 0.0,
                q: Vector3::zeros(),
                qd: Vector3::zeros(),
            },
        }
    }

    /// Starts iteration `k` at (q0, q̇0), the paper's resetting condition (A2): sets
    /// the payload of the schedule and draws this iteration's ρ_k.
    pub fn begin_iteration(&mut self, k: u32, q0: Vector3<f64>, qd0: Vector3<f64>) {
        self.robot.set_payload(self.config.payload_at(k));
        self.rho = uniform01(&mut self.rng);
        self.state = Measurement {
            k,
            i: 0,
            t: 0.0,
            q: q0,
            qd: qd0,
        };
    }

    /// Draws the disturbance as iterations `1..first` of `samples` samples each
    /// would have: a run resumed at iteration `first` (from a learning memory)
    /// then draws what a run from iteration 1 draws there.
    pub fn skip_iterations_before(&mut self, first: u32, samples: usize) {
        let per_iteration = match self.config.disturbance.draw {
            Draw::PerIteration => 1,
            // One at the iteration's start, one per period after sample 0.
            Draw::PerSample => samples.max(1),
        };
        for _ in 1..first {
            for _ in 0..per_iteration {
                self.rho = uniform01(&mut self.rng);
            }
        }
    }

    /// The state at the current sample.
    #[must_use]
    pub fn state(&self) -> &Measurement {
        &self.state
    }

    /// ρ of the current iteration (drawn per iteration), or of the period last
    /// integrated (drawn per sample; before the first, the iteration's draw).
    #[must_use]
    pub fn disturbance_scale(&self) -> f64 {
        self.rho
    }

    /// The actual robot, with the current payload.
    #[must_use]
    pub fn robot(&self) -> &Delta {
        &self.robot
    }

    /// Disturbance torque at time `t` of the current iteration.
    #[must_use]
    pub fn disturbance(&self, t: f64) -> f64 {
        let d = self.config.disturbance;
        d.amplitude * self.rho * (TAU * d.frequency * t).sin()
    }

    /// Total mechanical energy (J) of the current state.
    ///
    /// # Errors
    /// If the state is not a valid configuration.
    pub fn energy(&self) -> Result<f64, KinematicsError> {
        let pose = self.robot.pose(&self.state.q)?;
        Ok(self.robot.kinetic_energy(&pose, &self.state.qd) + self.robot.potential_energy(&pose))
    }

    /// Applies `command` (clipped at the torque limit) over one period and advances
    /// to the next sample. A non-finite command is refused before anything moves.
    ///
    /// # Errors
    /// [`PlantError`]; the state is left at the last good sample.
    pub fn step(&mut self, command: &Vector3<f64>) -> Result<Actuation, PlantError> {
        check_command(command, self.config.command_limit)?;
        if self.config.disturbance.draw == Draw::PerSample && self.state.i > 0 {
            // Sample 0's draw is the one begin_iteration made.
            self.rho = uniform01(&mut self.rng);
        }
        let limit = self.config.torque_limit;
        let torque = command.map(|v| v.clamp(-limit, limit));
        let limited = torque != *command;
        let dt = self.config.period / f64::from(self.config.substeps);
        let (mut q, mut qd) = (self.state.q, self.state.qd);
        let t0 = self.state.t;
        for s in 0..self.config.substeps {
            let t = t0 + f64::from(s) * dt;
            let f = |q: &Vector3<f64>, qd: &Vector3<f64>, t: f64| {
                let pose = self.robot.pose(q)?;
                let tau = torque - Vector3::repeat(self.disturbance(t));
                self.robot.forward_dynamics(&pose, qd, &tau)
            };
            let a1 = f(&q, &qd, t)?;
            let (q2, v2) = (q + qd * (0.5 * dt), qd + a1 * (0.5 * dt));
            let a2 = f(&q2, &v2, t + 0.5 * dt)?;
            let (q3, v3) = (q + v2 * (0.5 * dt), qd + a2 * (0.5 * dt));
            let a3 = f(&q3, &v3, t + 0.5 * dt)?;
            let (q4, v4) = (q + v3 * dt, qd + a3 * dt);
            let a4 = f(&q4, &v4, t + dt)?;
            q += (qd + (v2 + v3) * 2.0 + v4) * (dt / 6.0);
            qd += (a1 + (a2 + a3) * 2.0 + a4) * (dt / 6.0);
        }
        if !q.iter().chain(qd.iter()).all(|v| v.is_finite()) {
            return Err(PlantError::Diverged);
        }
        self.state.q = q;
        self.state.qd = qd;
        self.state.i += 1;
        self.state.t = self.state.i as f64 * self.config.period;
        Ok(Actuation { torque, limited })
    }
}

/// Refuses a non-finite command or one beyond `limit`: the plant contract.
///
/// # Errors
/// [`PlantError::NonFiniteCommand`] or [`PlantError::CommandOutOfLimit`].
pub fn check_command(command: &Vector3<f64>, limit: f64) -> Result<(), PlantError> {
    if !command.iter().all(|v| v.is_finite()) {
        return Err(PlantError::NonFiniteCommand((*command).into()));
    }
    if command.iter().any(|v| v.abs() > limit) {
        return Err(PlantError::CommandOutOfLimit {
            command: (*command).into(),
            limit,
        });
    }
    Ok(())
}

/// What the cell needs of a plant, simulated or ideal: the per-cycle contract.
pub trait PlantModel {
    /// Starts iteration `k` at (q0, q̇0).
    fn begin_iteration(&mut self, k: u32, q0: Vector3<f64>, qd0: Vector3<f64>);
    /// The run starts at iteration `first` of `samples` samples: a model with a
    /// random disturbance draws it as iterations `1..first` would have.
    fn resume_at(&mut self, first: u32, samples: usize) {
        let _ = (first, samples);
    }
    /// The state at the current sample.
    fn state(&self) -> &Measurement;
    /// Applies a command over one period.
    ///
    /// # Errors
    /// [`PlantError`]: refused command or a robot out of its workspace.
    fn step(&mut self, command: &Vector3<f64>) -> Result<Actuation, PlantError>;
}

/// How long each of `n` periods of `model` takes here (ns), under the constant
/// command `tau` from `q0` at rest, restarted there every `restart_every`
/// periods so that a long probe stays near `q0`; and the first refusal, if a
/// period was refused (it is timed all the same). What one period of a model
/// costs: the cell's start-up check of its period and the bench's lockstep floor
/// both time it so.
pub fn period_times<M: PlantModel + ?Sized>(
    model: &mut M,
    q0: Vector3<f64>,
    tau: &Vector3<f64>,
    n: usize,
    restart_every: usize,
) -> (Vec<u64>, Option<PlantError>) {
    let mut refused = None;
    let mut k = 0;
    let times = (0..n)
        .map(|i| {
            if i % restart_every.max(1) == 0 {
                k += 1;
                model.begin_iteration(k, q0, Vector3::zeros());
            }
            let t0 = std::time::Instant::now();
            let stepped = model.step(tau);
            let ns = t0.elapsed().as_nanos() as u64;
            if let Err(e) = stepped {
                refused.get_or_insert(e);
            }
            ns
        })
        .collect();
    (times, refused)
}

impl PlantModel for Plant {
    fn resume_at(&mut self, first: u32, samples: usize) {
        self.skip_iterations_before(first, samples);
    }
    fn begin_iteration(&mut self, k: u32, q0: Vector3<f64>, qd0: Vector3<f64>) {
        Plant::begin_iteration(self, k, q0, qd0);
    }
    fn state(&self) -> &Measurement {
        Plant::state(self)
    }
    fn step(&mut self, command: &Vector3<f64>) -> Result<Actuation, PlantError> {
        Plant::step(self, command)
    }
}

/// A robot that tracks its reference perfectly whatever it is told: the state of
/// sample i is the reference of sample i. It checks and clips commands like the
/// simulated plant. A stand-in that proves the cell runs with another plant.
#[derive(Debug, Clone)]
pub struct IdealPlant {
    references: Vec<(Vector3<f64>, Vector3<f64>)>,
    period: f64,
    torque_limit: f64,
    command_limit: f64,
    state: Measurement,
}

impl IdealPlant {
    /// Follows `references` (q_d, q̇_d per sample) at `period`, with `config`'s limits.
    #[must_use]
    pub fn new(references: Vec<(Vector3<f64>, Vector3<f64>)>, config: &PlantConfig) -> Self {
        Self {
            references,
            period: config.period,
            torque_limit: config.torque_limit,
            command_limit: config.command_limit,
            state: Measurement {
                k: 0,
                i: 0,
                t: 0.0,
                q: Vector3::zeros(),
                qd: Vector3::zeros(),
            },
        }
    }

    fn settle(&mut self) {
        let last = self.references.len().saturating_sub(1);
        let (q, qd) = self.references[self.state.i.min(last)];
        self.state.q = q;
        self.state.qd = qd;
        self.state.t = self.state.i as f64 * self.period;
    }
}

impl PlantModel for IdealPlant {
    fn begin_iteration(&mut self, k: u32, _q0: Vector3<f64>, _qd0: Vector3<f64>) {
        self.state.k = k;
        self.state.i = 0;
        self.settle();
    }
    fn state(&self) -> &Measurement {
        &self.state
    }
    fn step(&mut self, command: &Vector3<f64>) -> Result<Actuation, PlantError> {
        check_command(command, self.command_limit)?;
        let torque = command.map(|v| v.clamp(-self.torque_limit, self.torque_limit));
        self.state.i += 1;
        self.settle();
        Ok(Actuation {
            torque,
            limited: torque != *command,
        })
    }
}

/// A uniform draw in [0, 1) from the top 53 bits of the generator.
fn uniform01(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
