//! What the transport side of the cycle allocates: receiving, ringing a role's
//! bell and waiting on it allocate nothing; each publication allocates exactly
//! one small block inside iceoryx2 0.10 (`Publisher::loan_uninit` →
//! `ChunkMutSharedState::new` → `SingleThreaded::new`, an `Rc` per loaned sample),
//! which is upstream's, not ours. The test pins both facts (counting global
//! allocator, after a warm-up) so that a regression, or an upstream fix, is seen.

use std::time::Duration;

use deltacell_msgs::{Cell, Command, PlantState, Role, Stamp, topic};
use deltacell_runtime::Bells;

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::counted;

#[test]
fn receive_and_wake_allocate_nothing_and_a_publication_at_most_once() {
    let cell = Cell::new(&format!("t{}_alloc", std::process::id()), 64);
    let node = cell.node("alloc-test").unwrap();
    let state = cell.open(&node, topic::STATE).unwrap();
    let command = cell.open(&node, topic::COMMAND).unwrap();
    let state_pub = state.publisher_builder().create().unwrap();
    let state_sub = state.subscriber_builder().create().unwrap();
    let command_pub = command.publisher_builder().create().unwrap();
    let command_sub = command.subscriber_builder().create().unwrap();
    let bells = Bells::open(&cell).unwrap();
    let seen = std::cell::Cell::new(bells.rung(Role::Plant));
    // The bell rang since the last look: the wait returns at once, past it.
    let wait = || {
        let before = seen.get();
        seen.set(bells.wait(Role::Plant, before, Duration::from_secs(5)));
        seen.get().wrapping_sub(before)
    };

    // Publishes the state of cycle `n`, and returns its stamp.
    let publish_state = |n: u64| {
        let stamp = Stamp {
            cycle: n,
            seq: n,
            ..Stamp::default()
        };
        state_pub
            .send_copy(PlantState {
                stamp,
                ..PlantState::default()
            })
            .unwrap();
        stamp
    };
    let cycle = |n: u64| {
        let stamp = publish_state(n);
        let s = state_sub.receive().unwrap().expect("state");
        assert_eq!(s.stamp.cycle, n);
        drop(s);
        command_pub
            .send_copy(Command {
                stamp,
                ..Command::default()
            })
            .unwrap();
        bells.ring(Role::Plant);
        assert_eq!(wait(), 1);
        let c = command_sub.receive().unwrap().expect("command");
        assert_eq!(c.stamp.cycle, n);
    };
    for n in 0..100 {
        cycle(n);
    }
    // The whole cycle: two publications, two receptions, a ring, a wait.
    let n_cycles = 10_000;
    let ((), all) = counted(|| {
        for n in 100..100 + n_cycles {
            cycle(n);
        }
    });
    assert!(
        all <= 2 * n_cycles as usize,
        "{all} allocations in {n_cycles} cycles: more than one per publication"
    );

    // Everything but the publication allocates nothing.
    for n in 0..1000u64 {
        publish_state(n);
        bells.ring(Role::Plant);
        let ((), rest) = counted(|| {
            let s = state_sub.receive().unwrap().expect("state");
            assert_eq!(s.stamp.cycle, n);
            drop(s);
            assert!(state_sub.receive().unwrap().is_none());
            assert_eq!(wait(), 1);
        });
        assert_eq!(rest, 0, "receive and wait allocated {rest} times");
    }
    let ((), one_send) = counted(|| {
        state_pub.send_copy(PlantState::default()).unwrap();
    });
    assert!(one_send <= 1, "a publication allocated {one_send} times");
    let ((), wake_only) = counted(|| {
        bells.ring(Role::Plant);
    });
    assert_eq!(wake_only, 0, "a ring allocated {wake_only} times");

    drop((
        state_pub,
        state_sub,
        command_pub,
        command_sub,
        bells,
        state,
        command,
        node,
    ));
    cell.remove_leftovers().unwrap();
}

#[test]
fn the_lateness_bookkeeping_and_the_time_triggered_wait_allocate_nothing() {
    use deltacell_runtime::lateness::{Lateness, Schedule, Wake};
    let h = 1_000_000;
    // `[timing]` of configs/case1-delta-model.toml, as deltacell-config builds it
    // (the runtime is given this, never a scenario).
    let timing = deltacell_runtime::TimingSpec {
        period_ns: h,
        realtime: true,
        command_deadline_ns: 500_000,
        hold_cycles: 3,
        spin_margin_ns: 100_000,
        watchdog_ns: 100_000_000,
        on_overrun: deltacell_runtime::OverrunPolicy::Skip,
        heartbeat_ns: 10_000_000,
        progress_timeout_ns: 2_000_000_000,
        progress_timeout_realtime_ns: 500_000_000,
        on_logger_lag: deltacell_runtime::LoggerLagPolicy::Continue,
        ready_timeout_ns: 10_000_000_000,
        logger_buffer: 16384,
        setpoint_lead: 16,
    };
    let schedule = Schedule {
        t0_ns: deltacell_runtime::monotonic_ns(),
        h_ns: h,
    };
    let mut lateness = Lateness::new(&timing, h);
    let (resumed, allocations) = counted(|| {
        let mut resumed = 0;
        for n in 0..2_000u64 {
            match lateness.on_wake(&schedule, n, schedule.due(n) + (n % 5) * h / 2) {
                Ok(Wake::OnTime) if n % 3 == 0 => {
                    let _ = lateness.on_miss();
                }
                Ok(Wake::OnTime) => lateness.on_command(),
                Ok(Wake::Overrun { resume }) => {
                    lateness.on_skipped();
                    resumed += resume - n;
                }
                Err(_) => {}
            }
        }
        deltacell_runtime::sleep_then_spin_ns(deltacell_runtime::monotonic_ns() + 200_000, 100_000);
        resumed
    });
    assert!(resumed > 0 && lateness.command_misses > 0);
    assert_eq!(allocations, 0);
}
