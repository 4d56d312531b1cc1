//! The bridge's side of the wire allocates nothing per cycle: `UdpDrive::exchange`
//! (encode, send, poll, receive, decode, check) against the emulator serving in a
//! thread of the same process, counted on the test's thread after a warm-up, in
//! lockstep and in realtime.

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;
mod support;

use counting_alloc::counted;
use deltacell_bridge::{Device, monotonic_ns};
use deltacell_udp_drive::{LinkLimits, UdpDrive};
use nalgebra::Vector3;

#[test]
fn an_exchange_over_the_wire_allocates_nothing() {
    let scenario = support::case1();
    let drive = support::Drive::start(&scenario);
    let first = scenario.references.as_slice()[0];
    let mut d = UdpDrive::open(drive.addr, first.q, LinkLimits::default()).unwrap();
    let torque = Vector3::new(0.5, -0.25, 0.1);
    for realtime in [false, true] {
        d.enable(realtime).unwrap();
        d.begin_iteration(1, &first.q, &first.qd).unwrap();
        // Realtime: a generous answer-by (a loaded test machine), still a deadline.
        let by = || {
            if realtime {
                monotonic_ns() + 500_000_000
            } else {
                u64::MAX
            }
        };
        for n in 0..100 {
            d.exchange(n, &torque, by()).unwrap().expect("an answer");
        }
        let (answered, allocations) = counted(|| {
            (100..600)
                .filter(|&n| matches!(d.exchange(n, &torque, by()), Ok(Some(_))))
                .count()
        });
        assert_eq!(answered, 500, "realtime {realtime}");
        assert_eq!(
            allocations, 0,
            "realtime {realtime}: {allocations} allocations"
        );
        d.disable();
    }
    let report = drive.stop();
    assert_eq!(report.cycles, 2 * 600);
}
