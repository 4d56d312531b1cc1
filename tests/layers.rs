//! The middle of the house points one way: a plant knows no controller, the
//! runtime every role stands on knows no scenario, metrics, plant, controller or
//! trajectory, the fleet's agent does not link the supervisor it reads, and the
//! run folder's format and the ground floor stand on nothing above them.
//! Checked on `Cargo.lock` (every kind of dependency, dev ones included: a test
//! cannot pull a layer back in either).

#[path = "support/cargo_lock.rs"]
mod cargo_lock;

use cargo_lock::closure;

/// `top` links none of `not`, and does link `does` (so that a renamed crate
/// cannot make the check pass by missing it).
fn check(top: &str, does: &[&str], not: &[&str]) {
    let seen = closure(top);
    assert!(seen.contains(top), "{top} is not in Cargo.lock");
    for d in does {
        assert!(seen.contains(*d), "{top} no longer links {d}");
    }
    let back: Vec<&str> = not.iter().copied().filter(|n| seen.contains(*n)).collect();
    assert!(back.is_empty(), "{top} links {back:?}");
}

#[test]
fn the_plant_knows_no_controller() {
    check(
        "deltacell-sim",
        &["deltacell-model"],
        &[
            "deltacell-control",
            "deltacell-trajectory",
            "deltacell-config",
        ],
    );
}

#[test]
fn the_runtime_knows_no_scenario_metrics_plant_controller_or_trajectory() {
    check(
        "deltacell-runtime",
        &["deltacell-msgs", "deltacell-telemetry", "iceoryx2"],
        &[
            "deltacell-config",
            "deltacell-report",
            "deltacell-run-folder",
            "deltacell-sim",
            "deltacell-control",
            "deltacell-trajectory",
        ],
    );
}

#[test]
fn the_fleet_does_not_link_the_supervisor() {
    check(
        "deltacell-fleet",
        &["deltacell-telemetry", "zenoh"],
        &["deltacell-supervisor", "deltacell-roles"],
    );
}

#[test]
fn the_ground_floor_stands_on_nothing_of_the_cell() {
    let ours: Vec<String> = closure("deltacell-telemetry")
        .into_iter()
        .filter(|n| n.starts_with("deltacell-") && n != "deltacell-telemetry")
        .collect();
    assert!(ours.is_empty(), "deltacell-telemetry links {ours:?}");
}

#[test]
fn the_run_folders_format_stands_on_the_ground_floor_only() {
    check(
        "deltacell-run-folder",
        &["deltacell-telemetry"],
        &[
            "deltacell-report",
            "deltacell-model",
            "deltacell-config",
            "deltacell-runtime",
            "iceoryx2",
        ],
    );
}
