//! The workspace stays readable as it grows: no non-test function over 100 lines,
//! no library file over 1 000 non-test lines, and no file that imports a file
//! that imports it back (`use crate::b` in a.rs and `use crate::a` in b.rs,
//! directly or through an item defined there). Read as text: a file's tests
//! (from its `#[cfg(test)]` on) and its comments do not count.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const MAX_FN_LINES: usize = 100;
const MAX_FILE_LINES: usize = 1000;

/// One source file of a crate: its path under `src/`, its module path and its
/// non-test, comment-free lines.
struct Source {
    rel: String,
    module: Vec<String>,
    lines: Vec<String>,
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Every package's `src/` folder, crates and binaries.
fn src_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    for group in ["crates", "bins"] {
        for e in std::fs::read_dir(root().join(group)).unwrap() {
            let src = e.unwrap().path().join("src");
            if src.is_dir() {
                dirs.push(src);
            }
        }
    }
    dirs.sort();
    dirs
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn sources(src: &Path) -> Vec<Source> {
    let mut files = Vec::new();
    rs_files(src, &mut files);
    files.sort();
    files
        .iter()
        .map(|p| {
            let rel = p.strip_prefix(src).unwrap().to_str().unwrap().to_string();
            let stem = rel.trim_end_matches(".rs");
            let stem = stem.strip_suffix("/mod").unwrap_or(stem);
            let module = match stem {
                "lib" | "main" => Vec::new(),
                s => s.split('/').map(str::to_string).collect(),
            };
            let text = std::fs::read_to_string(p).unwrap();
            let lines = text
                .lines()
                .take_while(|l| !l.starts_with("#[cfg(test)]"))
                .map(|l| l.find("//").map_or(l, |i| &l[..i]).to_string())
                .collect();
            Source { rel, module, lines }
        })
        .collect()
}

/// `(name, first line, lines)` of every function longer than the bound.
fn long_functions(s: &Source) -> Vec<(String, usize, usize)> {
    let mut long = Vec::new();
    for (i, line) in s.lines.iter().enumerate() {
        let body = line.trim_start();
        let indent = &line[..line.len() - body.len()];
        let mut rest = body;
        for prefix in [
            "pub(crate) ",
            "pub(super) ",
            "pub ",
            "const ",
            "async ",
            "unsafe ",
        ] {
            rest = rest.strip_prefix(prefix).unwrap_or(rest);
        }
        let Some(name) = rest.strip_prefix("fn ") else {
            continue;
        };
        let name: String = name
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        // Its body opens at the first line ending in `{` (a `;` first: no body).
        let Some(open) = (i..s.lines.len()).find(|&j| {
            let t = s.lines[j].trim_end();
            t.ends_with('{') || t.ends_with(';')
        }) else {
            continue;
        };
        if s.lines[open].trim_end().ends_with(';') {
            continue;
        }
        let close = format!("{indent}}}");
        if let Some(end) = (open + 1..s.lines.len()).find(|&k| s.lines[k].trim_end() == close)
            && end - i + 1 > MAX_FN_LINES
        {
            long.push((name, i + 1, end - i + 1));
        }
    }
    long
}

/// The first path segments after `crate::` or `super::` in `text`, with which
/// of the two: `crate::{a::B, c}` gives `a` and `c`.
fn imported_segments(text: &str) -> Vec<(bool, String)> {
    let mut out = Vec::new();
    for (base, is_super) in [("crate::", false), ("super::", true)] {
        let mut from = 0;
        while let Some(at) = text[from..].find(base) {
            let start = from + at + base.len();
            from = start;
            let before = text[..start - base.len()].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue;
            }
            let rest = &text[start..];
            if let Some(group) = rest.strip_prefix('{') {
                let mut depth = 1;
                let mut part = String::new();
                for c in group.chars() {
                    match c {
                        '{' => depth += 1,
                        '}' => depth -= 1,
                        _ => {}
                    }
                    if depth == 0 || (c == ',' && depth == 1) {
                        let seg = first_segment(&part);
                        if !seg.is_empty() {
                            out.push((is_super, seg));
                        }
                        part.clear();
                        if depth == 0 {
                            break;
                        }
                    } else {
                        part.push(c);
                    }
                }
            } else {
                out.push((is_super, first_segment(rest)));
            }
        }
    }
    out
}

fn first_segment(s: &str) -> String {
    s.trim()
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

/// The pairs of files of one crate that import each other.
fn circles(files: &[Source]) -> Vec<(String, String)> {
    let by_module: BTreeMap<Vec<String>, usize> = files
        .iter()
        .enumerate()
        .map(|(i, s)| (s.module.clone(), i))
        .collect();
    // Items defined at a file's top level, by name (the first file wins).
    let mut items: BTreeMap<String, usize> = BTreeMap::new();
    for (i, s) in files.iter().enumerate() {
        for line in &s.lines {
            let Some(rest) = line.strip_prefix("pub") else {
                continue;
            };
            let rest = rest.strip_prefix("(crate)").unwrap_or(rest).trim_start();
            for kind in [
                "struct ", "enum ", "fn ", "trait ", "const ", "type ", "static ",
            ] {
                if let Some(name) = rest.strip_prefix(kind) {
                    items.entry(first_segment(name)).or_insert(i);
                }
            }
        }
    }
    let mut edges: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); files.len()];
    for (i, s) in files.iter().enumerate() {
        let text = s.lines.join("\n");
        for (is_super, seg) in imported_segments(&text) {
            let mut module = if is_super {
                s.module[..s.module.len().saturating_sub(1)].to_vec()
            } else {
                Vec::new()
            };
            module.push(seg.clone());
            let target = by_module.get(&module).or_else(|| items.get(&seg));
            if let Some(&t) = target
                && t != i
            {
                edges[i].insert(t);
            }
        }
    }
    let mut pairs = Vec::new();
    for a in 0..files.len() {
        for &b in &edges[a] {
            if a < b && edges[b].contains(&a) {
                pairs.push((files[a].rel.clone(), files[b].rel.clone()));
            }
        }
    }
    pairs
}

#[test]
fn no_function_over_100_lines_and_no_library_file_over_1000() {
    let mut found = Vec::new();
    for src in src_dirs() {
        for s in sources(&src) {
            let at = src.join(&s.rel);
            let at = at.strip_prefix(root()).unwrap_or(&at).display().to_string();
            if s.lines.len() > MAX_FILE_LINES {
                found.push(format!("{at}: {} non-test lines", s.lines.len()));
            }
            for (name, line, n) in long_functions(&s) {
                found.push(format!("{at}:{line}: fn {name}, {n} lines"));
            }
        }
    }
    assert!(found.is_empty(), "over the bounds:\n{}", found.join("\n"));
}

#[test]
fn no_file_imports_a_file_that_imports_it_back() {
    let mut found = Vec::new();
    for src in src_dirs() {
        let at = src
            .strip_prefix(root())
            .unwrap_or(&src)
            .display()
            .to_string();
        for (a, b) in circles(&sources(&src)) {
            found.push(format!("{at}: {a} <-> {b}"));
        }
    }
    assert!(
        found.is_empty(),
        "files that import each other:\n{}",
        found.join("\n")
    );
}

/// The checks see what they look for: a long function, and a circle.
#[test]
fn the_checks_find_a_long_function_and_a_circle() {
    let long = Source {
        rel: "a.rs".into(),
        module: vec!["a".into()],
        lines: std::iter::once("pub fn long() {".to_string())
            .chain((0..100).map(|_| "    step();".to_string()))
            .chain(std::iter::once("}".to_string()))
            .collect(),
    };
    assert_eq!(long_functions(&long), vec![("long".to_string(), 1, 102)]);
    let file = |name: &str, lines: &[&str]| Source {
        rel: format!("{name}.rs"),
        module: vec![name.to_string()],
        lines: lines.iter().map(|l| (*l).to_string()).collect(),
    };
    let files = [
        file("a", &["use crate::b::Thing;", "pub struct Other;"]),
        file("b", &["use crate::{Other, c};", "pub struct Thing;"]),
        file("c", &["use super::a;"]),
    ];
    assert_eq!(
        circles(&files),
        vec![("a.rs".to_string(), "b.rs".to_string())]
    );
}
