//! The two in-process devices: the simulated Delta and the ideal stand-in.

use deltacell_config::Scenario;
use deltacell_model::DeltaParams;
use deltacell_sim::{IdealPlant, Plant, PlantConfig, PlantModel, period_times};
use nalgebra::Vector3;

use crate::device::{CycleCost, Device, DeviceFault, Exchange, Joints};

/// Steps timed at open to know what one period of a model costs.
const STEP_PROBES: usize = 400;

/// An in-process model behind the [`Device`] trait: rebuilt on every `enable` (a
/// run starts from the model's seed, as `deltacell sim` does).
pub struct ModelDevice<M: PlantModel> {
    name: &'static str,
    build: Box<dyn Fn() -> M>,
    /// How a scenario builds the model: an operator's revision rebuilds it.
    of_scenario: fn(&Scenario) -> Box<dyn Fn() -> M>,
    model: M,
    substeps: u32,
}

/// The simulated Delta (the same object as `deltacell sim`).
pub type SimDevice = ModelDevice<Plant>;

/// A robot that tracks its reference exactly ([`IdealPlant`]): a stand-in plant.
pub type IdealDevice = ModelDevice<IdealPlant>;

impl SimDevice {
    /// The actual robot of `robot` under `plant` (model error, disturbance, payload).
    #[must_use]
    pub fn sim(robot: DeltaParams, plant: PlantConfig) -> Self {
        let substeps = plant.substeps;
        ModelDevice::new(
            "simulated Delta",
            substeps,
            sim_builder(robot, plant),
            |s| sim_builder(s.robot, s.plant.clone()),
        )
    }

    /// The simulated Delta of `scenario`.
    #[must_use]
    pub fn of(scenario: &Scenario) -> Self {
        Self::sim(scenario.robot, scenario.plant.clone())
    }
}

impl IdealDevice {
    /// The ideal robot following `scenario`'s references.
    #[must_use]
    pub fn of(scenario: &Scenario) -> Self {
        ModelDevice::new(
            "ideal robot",
            scenario.plant.substeps,
            ideal_builder(scenario),
            ideal_builder,
        )
    }
}

fn sim_builder(robot: DeltaParams, plant: PlantConfig) -> Box<dyn Fn() -> Plant> {
    Box::new(move || Plant::new(robot, plant.clone()))
}

fn ideal_builder(scenario: &Scenario) -> Box<dyn Fn() -> IdealPlant> {
    let refs: Vec<_> = scenario
        .references
        .as_slice()
        .iter()
        .map(|r| (r.q, r.qd))
        .collect();
    let plant = scenario.plant.clone();
    Box::new(move || IdealPlant::new(refs.clone(), &plant))
}

impl<M: PlantModel> ModelDevice<M> {
    fn new(
        name: &'static str,
        substeps: u32,
        build: Box<dyn Fn() -> M>,
        of_scenario: fn(&Scenario) -> Box<dyn Fn() -> M>,
    ) -> Self {
        let model = build();
        Self {
            name,
            build,
            of_scenario,
            model,
            substeps,
        }
    }

    fn joints(&self) -> Joints {
        let s = self.model.state();
        Joints {
            t: s.t,
            q: s.q,
            qd: s.qd,
        }
    }
}

impl<M: PlantModel> Device for ModelDevice<M> {
    fn name(&self) -> &str {
        self.name
    }

    /// The median of one model step on a throwaway model: what a step costs, not
    /// what the roles starting beside it cost (a p99 of the same 400 read 783 µs
    /// once in a loaded test run, the median stays ~8 µs).
    fn cycle_cost(&mut self) -> CycleCost {
        let mut model = (self.build)();
        let q = self.model.state().q;
        let (mut t, _) = period_times(&mut model, q, &Vector3::zeros(), STEP_PROBES, STEP_PROBES);
        t.sort_unstable();
        let ns = t[STEP_PROBES / 2];
        CycleCost {
            ns,
            what: format!(
                "one step of the {} with `cell.substeps` = {} takes {:.1} µs here (median of {STEP_PROBES}, timed at start)",
                self.name,
                self.substeps,
                ns as f64 * 1e-3
            ),
        }
    }

    fn revise(&mut self, scenario: &Scenario) {
        self.build = (self.of_scenario)(scenario);
    }

    fn enable(&mut self, _realtime: bool) -> Result<(), DeviceFault> {
        self.model = (self.build)();
        Ok(())
    }

    fn resume_at(&mut self, first: u32, samples: usize) {
        self.model.resume_at(first, samples);
    }

    fn begin_iteration(
        &mut self,
        k: u32,
        q0: &Vector3<f64>,
        qd0: &Vector3<f64>,
    ) -> Result<Joints, DeviceFault> {
        self.model.begin_iteration(k, *q0, *qd0);
        Ok(self.joints())
    }

    fn exchange(
        &mut self,
        _cycle: u64,
        torque: &Vector3<f64>,
        _answer_by_ns: u64,
    ) -> Result<Option<Exchange>, DeviceFault> {
        let a = self.model.step(torque)?;
        Ok(Some(Exchange {
            applied: a.torque,
            limited: a.limited,
            next: self.joints(),
            round_trip_ns: 0,
        }))
    }

    /// Zero torque and brakes: a simulated robot simply stops being integrated.
    fn disable(&mut self) {}
}
