//! A hardware bridge links this crate: it must not carry the logger's WebSocket
//! server, MCAP writer or plotting. Checked on `Cargo.lock`, whose dependency
//! lists hold every kind and every optional dependency: a crate absent from the
//! closure there is absent from any build of the bridge.

use std::collections::{BTreeMap, BTreeSet};

/// What only the logger, the figures or the binary may link.
const FORBIDDEN: [&str; 6] = [
    "tokio",
    "foxglove",
    "mcap",
    "zstd",
    "plotters",
    "tungstenite",
];

#[test]
fn the_bridge_kit_links_no_websocket_server_record_writer_or_plotting() {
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
    let mut todo = vec!["deltacell-bridge".to_string()];
    while let Some(n) = todo.pop() {
        if seen.insert(n.clone()) {
            todo.extend(deps.get(&n).cloned().unwrap_or_default());
        }
    }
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
