//! A loaded machine for the tests: busy loops (`deltacell soak-hog`, nice 0, not
//! pinned) that die with the test process, as a user's other programs would run
//! beside the cell.

use std::process::{Child, Command, Stdio};

use super::exe;

/// Busy loops, killed and reaped when dropped.
pub struct Load(Vec<Child>);

impl Load {
    /// `n` busy loops.
    pub fn start(n: usize) -> Self {
        let parent = std::process::id().to_string();
        Self(
            (0..n)
                .map(|_| {
                    Command::new(exe())
                        .args(["soak-hog", "--parent", &parent])
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("a busy loop starts")
                })
                .collect(),
        )
    }

    /// One busy loop per core this process may use.
    pub fn per_core() -> Self {
        Self::start(std::thread::available_parallelism().map_or(2, |n| n.get()))
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The longest a thread pinned to each core overslept a 1 ms sleep while it ran:
/// a vCPU the host did not run for that long (a nice-0 sleeper is woken within a
/// few ms beside two busy loops; tens of ms is the VM, not the guest). Started by
/// [`Probe::start`], read by [`Probe::stop`].
pub struct Probe {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl Probe {
    /// One probe thread per core.
    pub fn start() -> Self {
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..cores)
            .map(|cpu| {
                let stop = std::sync::Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut set = nix::sched::CpuSet::new();
                    let _ = set.set(cpu);
                    let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
                    let mut worst = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        let t = std::time::Instant::now();
                        std::thread::sleep(std::time::Duration::from_millis(1));
                        let over = (t.elapsed().as_micros() as u64).saturating_sub(1000);
                        worst = worst.max(over);
                    }
                    worst
                })
            })
            .collect();
        Self { stop, threads }
    }

    /// The longest oversleep of any core, µs.
    pub fn stop(self) -> u64 {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.threads
            .into_iter()
            .map(|t| t.join().unwrap_or(u64::MAX))
            .max()
            .unwrap_or(0)
    }
}
