//! An answer to an earlier frame is never taken for the answer awaited. Requests
//! share cycle numbers (the probes, the reset and the first home are all cycle 0;
//! a home names the cycle the last exchange answered), so a resend's second
//! answer, arriving late, has the awaited cycle and a newer drive sequence: only
//! the echo of the command it answers tells it apart. Here a wire resends every
//! frame's predecessor before the frame, so that each transaction first meets an
//! answer to the one before it.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use deltacell_bridge::Device;
use deltacell_udp_drive::{LinkLimits, UdpDrive};
use nalgebra::Vector3;

mod support;

/// Between the bridge and the drive: before forwarding each frame of the bridge,
/// it forwards the previous one again (a resend), so the drive answers that first.
struct Resender {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Resender {
    fn start(drive: SocketAddr) -> Self {
        let outer = UdpSocket::bind("127.0.0.1:0").unwrap();
        let inner = UdpSocket::bind("127.0.0.1:0").unwrap();
        inner.connect(drive).unwrap();
        outer.set_nonblocking(true).unwrap();
        inner.set_nonblocking(true).unwrap();
        let addr = outer.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let mut bridge = None;
            let mut previous: Option<Vec<u8>> = None;
            let mut buf = [0u8; 256];
            while !s.load(Ordering::Relaxed) {
                let mut idle = true;
                if let Ok((n, from)) = outer.recv_from(&mut buf) {
                    bridge = Some(from);
                    if let Some(p) = &previous {
                        let _ = inner.send(p);
                    }
                    let _ = inner.send(&buf[..n]);
                    previous = Some(buf[..n].to_vec());
                    idle = false;
                }
                if let (Ok(n), Some(to)) = (inner.recv(&mut buf), bridge) {
                    let _ = outer.send_to(&buf[..n], to);
                    idle = false;
                }
                if idle {
                    std::thread::sleep(Duration::from_micros(20));
                }
            }
        });
        Self {
            addr,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Resender {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[test]
fn a_late_answer_to_an_earlier_frame_is_ignored_and_counted() {
    let scenario = support::case1();
    let drive = support::Drive::start(&scenario);
    let wire = Resender::start(drive.addr);
    let refs = scenario.references.as_slice();
    let first = refs[0];
    let mut d = UdpDrive::open(wire.addr, first.q, LinkLimits::default()).unwrap();
    d.enable(false).unwrap();
    let n = refs.len() as u64;
    let mut last = None;
    for k in 1..=2u32 {
        // Homed where the path starts: not the reset's state, nor the state the
        // iteration before ended in.
        let home = d
            .begin_iteration(k, &first.q, &first.qd)
            .unwrap_or_else(|e| panic!("iteration {k}: {e}"));
        assert_eq!(home.q, first.q, "iteration {k}");
        for i in 0..n {
            let cycle = u64::from(k - 1) * n + i;
            // A torque of its own per cycle: an answer says which it applied.
            let torque = Vector3::new(0.5, -0.25, 0.1) * (1.0 + cycle as f64 * 1e-3);
            let e = d
                .exchange(cycle, &torque, u64::MAX)
                .unwrap()
                .expect("lockstep: an answer");
            assert_eq!(
                e.applied, torque,
                "cycle {cycle}: the answer to this torque"
            );
            last = Some(e.next.q);
        }
    }
    assert_ne!(last, Some(first.q), "the robot moved");
    let c = d.counters();
    // Every transaction after the first met an answer to the frame before it.
    assert!(
        c.wrong_cycle >= 2 * n,
        "{} late answers counted over {} exchanges",
        c.wrong_cycle,
        2 * n
    );
    assert_eq!((c.crc_failures, c.malformed), (0, 0));
    d.disable();
    drop(wire);
    drive.stop();
}
