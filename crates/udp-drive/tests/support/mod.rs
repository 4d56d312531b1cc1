//! The tests' drive: the emulator of Case 1 serving in a thread of the test's
//! process, on a loopback port of its own.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use deltacell_config::Scenario;
use deltacell_udp_drive::{EmulatorOptions, EmulatorReport, emulator};

/// Case 1's scenario (`configs/case1.toml`).
pub fn case1() -> Scenario {
    Scenario::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs/case1-delta-model.toml"),
    )
    .unwrap()
}

/// The emulator serving `scenario` until [`Drive::stop`].
pub struct Drive {
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: JoinHandle<EmulatorReport>,
}

impl Drive {
    pub fn start(scenario: &Scenario) -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = socket.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (stop, scenario) = (Arc::clone(&stop), scenario.clone());
            std::thread::spawn(move || {
                emulator::serve(&socket, &scenario, EmulatorOptions::default(), &stop).unwrap()
            })
        };
        Self { addr, stop, thread }
    }

    /// Stops serving; what the drive saw.
    pub fn stop(self) -> EmulatorReport {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}
