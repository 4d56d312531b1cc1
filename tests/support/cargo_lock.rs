//! What a workspace package links, read from `Cargo.lock`: its dependency lists
//! hold every kind (normal, build and dev) and every optional dependency, so a
//! crate absent from the closure there is absent from any build of the package.

use std::collections::{BTreeMap, BTreeSet};

/// Every package `top` depends on, as `Cargo.lock` lists them.
pub fn closure(top: &str) -> BTreeSet<String> {
    let root = workspace_root();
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

/// The workspace's root, from the manifest folder of whichever package's test
/// includes this (`crates/<name>` or `bins/<name>`: two levels down).
fn workspace_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}
