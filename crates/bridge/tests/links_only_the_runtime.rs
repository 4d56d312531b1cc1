//! A hardware bridge links this crate: it must not carry the logger's WebSocket
//! server, MCAP writer or plotting. Checked on `Cargo.lock`, whose dependency
//! lists hold every kind and every optional dependency: a crate absent from the
//! closure there is absent from any build of the bridge.

#[path = "../../../tests/support/cargo_lock.rs"]
mod cargo_lock;

use cargo_lock::closure;

/// What only the logger, the figures or the binary may link (and Zenoh: only
/// the fleet's own executable).
const FORBIDDEN: [&str; 7] = [
    "tokio",
    "foxglove",
    "mcap",
    "zstd",
    "plotters",
    "tungstenite",
    "zenoh",
];

#[test]
fn the_bridge_kit_links_no_websocket_server_record_writer_plotting_or_zenoh() {
    let seen = closure("deltacell-bridge");
    assert!(seen.contains("iceoryx2") && seen.contains("deltacell-runtime"));
    let linked: Vec<&str> = FORBIDDEN
        .iter()
        .copied()
        .filter(|f| seen.contains(*f))
        .collect();
    assert!(linked.is_empty(), "deltacell-bridge links {linked:?}");
    for own in [
        "deltacell-roles",
        "deltacell-record",
        "deltacell-live",
        "deltacell-supervisor",
    ] {
        assert!(!seen.contains(own), "deltacell-bridge links {own}");
    }
}

/// The cell's binary (what `cargo run --release` builds) links no Zenoh: the
/// fleet is a process of its own, and the build of the main job does not grow
/// with it.
#[test]
fn the_cells_binary_links_no_zenoh() {
    let seen = closure("deltacell");
    assert!(seen.contains("deltacell-supervisor"));
    let zenoh: Vec<&String> = seen.iter().filter(|n| n.starts_with("zenoh")).collect();
    assert!(zenoh.is_empty(), "deltacell links {zenoh:?}");
    assert!(!seen.contains("deltacell-fleet"));
    assert!(closure("deltacell-fleet").contains("zenoh"));
}
