use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// CLOCK_MONOTONIC in nanoseconds: the time base of every timestamp on the wire
/// (the same clock in every process of the machine).
#[must_use]
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC cannot fail on Linux with a valid clock id.
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns`
/// (`clock_nanosleep` with TIMER_ABSTIME): a loop paced this way does not drift,
/// whatever each wake-up costs. Returns at once if the deadline has passed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as libc::time_t,
        (deadline_ns % 1_000_000_000) as libc::c_long,
    );
    // EINTR: a signal arrived; the caller's loop re-checks the clock.
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    );
}

/// Busy-polls the clock until `deadline_ns`: exact to the clock read (~25 ns), at
/// the price of the CPU. Returns at once if the deadline has passed.
pub fn spin_until_ns(deadline_ns: u64) {
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// The time-triggered wake-up: sleeps until `margin_ns` before `deadline_ns`, then
/// spins to it. The sleep absorbs the timer's lateness (tens of µs on a VM), the
/// spin makes the wake-up exact whenever the timer was less late than the margin.
pub fn sleep_then_spin_ns(deadline_ns: u64, margin_ns: u64) {
    sleep_until_ns(deadline_ns.saturating_sub(margin_ns));
    spin_until_ns(deadline_ns);
}
