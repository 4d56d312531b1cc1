//! A whole bridge in a few dozen lines: a [`Device`] and a `main`. Where a real
//! bridge talks to its drive (a socket, a CAN bus, an EtherCAT master), this one
//! holds the simulated Delta, and checks on every call what the library promises
//! a device (a broken promise aborts the process, and the cell's tests see it).
//!
//! Run it as the cell's plant: `[process.plant] command = ["target/debug/examples/minimal_bridge"]`.

use clap::Parser;
use deltacell_bridge::{
    CycleCost, Device, DeviceFault, Exchange, Joints, PlantArgs, SimDevice, serve,
};
use nalgebra::Vector3;

struct MinimalBridge {
    drive: SimDevice,
    command_limit: f64,
    next_cycle: Option<u64>,
    exchanges: u64,
}

impl Device for MinimalBridge {
    fn name(&self) -> &str {
        "minimal bridge"
    }
    fn cycle_cost(&mut self) -> CycleCost {
        self.drive.cycle_cost()
    }
    fn enable(&mut self, realtime: bool) -> Result<(), DeviceFault> {
        self.next_cycle = Some(0);
        self.exchanges = 0;
        self.drive.enable(realtime) // power the drive on
    }
    fn begin_iteration(
        &mut self,
        k: u32,
        q0: &Vector3<f64>,
        qd0: &Vector3<f64>,
    ) -> Result<Joints, DeviceFault> {
        assert!(self.next_cycle.is_some(), "begin_iteration before enable");
        self.drive.begin_iteration(k, q0, qd0) // home the robot
    }
    fn exchange(
        &mut self,
        cycle: u64,
        torque: &Vector3<f64>,
        answer_by_ns: u64,
    ) -> Result<Option<Exchange>, DeviceFault> {
        assert_eq!(Some(cycle), self.next_cycle, "cycles without gaps");
        assert!(
            torque
                .iter()
                .all(|t| t.is_finite() && t.abs() <= self.command_limit),
            "the library checks the torque: {torque:?}"
        );
        self.next_cycle = Some(cycle + 1);
        self.exchanges += 1;
        self.drive.exchange(cycle, torque, answer_by_ns) // torque out, state in
    }
    fn disable(&mut self) {
        eprintln!(
            "minimal_bridge: run ended after {} exchanges",
            self.exchanges
        );
        self.next_cycle = None;
        self.drive.disable(); // torque off, brakes on
    }
}

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    plant: PlantArgs,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    serve("minimal_bridge", &args.plant, |scenario| {
        Ok(MinimalBridge {
            drive: SimDevice::of(scenario),
            command_limit: scenario.plant.command_limit,
            next_cycle: None,
            exchanges: 0,
        })
    })
}
