//! A hardware bridge links this crate: it must not carry the logger's WebSocket
//! server, MCAP writer or plotting. Checked on `Cargo.lock`, whose dependency
//! lists hold every kind and every optional dependency: a crate absent from the
//! closure there is absent from any build of the bridge.

use std::collections::{BTreeMap, BTreeSet};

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

/// Every package `top` depends on, as `Cargo.lock` lists them.
fn closure(top: &str) -> BTreeSet<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let lock: toml::Table = std::fs::read_to_string(root.join("Cargo.lock"))
        .unwrap()
        .parse()
        .unwrap();
    // name -> the names it depends on ("name version" entries keep the name).
    let mut deps: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for p in lock["package"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap().to_string();
        let of = p
            .get("dependencies")
            .and_then(|d| d.as_array())
            .map(|d| {
                d.iter()
                    .map(|s| s.as_str().unwrap().split(' ').next().unwrap().to_string())
                    .collect()
            })
            .unwrap_or_default();
        deps.entry(name).or_default().extend::<Vec<String>>(of);
    }
    let mut seen = BTreeSet::new();
    let mut todo = vec![top.to_string()];
    while let Some(n) = todo.pop() {
        if seen.insert(n.clone()) {
            todo.extend(deps.get(&n).cloned().unwrap_or_default());
        }
    }
    seen
}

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
