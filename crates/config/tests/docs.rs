//! The documentation stays honest: every key of every `configs/*.toml` is in the
//! configuration reference (`docs/configuration.md`) under its own section, and
//! every relative link of `README.md` and `docs/**/*.md` resolves to a file or a
//! folder of the repository.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

/// The repository: two levels above this crate (`crates/config`).
fn repo_root() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    root.canonicalize()
        .unwrap_or_else(|e| panic!("repository root {}: {e}", root.display()))
}

fn read(path: &Path) -> String {
    fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `path` relative to the repository, for messages.
fn shown(root: &Path, path: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string()
}

// ---------------------------------------------------------------------------
// Configuration keys

/// Every key of a parsed TOML file: (its section, e.g. `["process", "plant"]`, and
/// the key). A key inside an array of tables (`[[controller]]`) has the array's
/// name as its section; a table value is walked, never listed as a key.
fn keys_of(table: &toml::Table, section: &[String], out: &mut Vec<(Vec<String>, String)>) {
    for (key, value) in table {
        let mut inner = section.to_vec();
        inner.push(key.clone());
        match value {
            toml::Value::Table(t) => keys_of(t, &inner, out),
            toml::Value::Array(items)
                if !items.is_empty() && items.iter().all(toml::Value::is_table) =>
            {
                for item in items {
                    if let toml::Value::Table(t) = item {
                        keys_of(t, &inner, out);
                    }
                }
            }
            _ => out.push((section.to_vec(), key.clone())),
        }
    }
}

/// A section of the reference: the bracketed name of its heading (`[timing]`,
/// `[[controller]]`, `[process.<role>]`) split at the dots, and its text up to the
/// next heading of the same or a higher level.
struct DocSection {
    name: Vec<String>,
    body: String,
}

/// The bracketed name in a heading line, if any: `## `[process.<role>]``
/// gives `["process", "<role>"]`.
fn bracketed_name(heading: &str) -> Option<Vec<String>> {
    let open = heading.find('[')?;
    let rest = heading[open..].trim_start_matches('[');
    let close = rest.find(']')?;
    let name = rest[..close].trim();
    (!name.is_empty()).then(|| name.split('.').map(|s| s.trim().to_string()).collect())
}

/// The heading level of a line (`## x` is 2), outside code blocks.
fn heading_level(line: &str) -> Option<usize> {
    let hashes = line.chars().take_while(|c| *c == '#').count();
    (hashes > 0 && line[hashes..].starts_with(' ')).then_some(hashes)
}

fn doc_sections(text: &str) -> Vec<DocSection> {
    let mut headings = Vec::new(); // (line index, level, name)
    let lines: Vec<&str> = text.lines().collect();
    let mut fenced = false;
    for (n, line) in lines.iter().enumerate() {
        if is_fence(line) {
            fenced = !fenced;
            continue;
        }
        if !fenced && let Some(level) = heading_level(line) {
            headings.push((n, level, bracketed_name(line)));
        }
    }
    let mut sections = Vec::new();
    for (i, (start, level, name)) in headings.iter().enumerate() {
        let Some(name) = name else { continue };
        let end = headings[i + 1..]
            .iter()
            .find(|(_, l, _)| l <= level)
            .map_or(lines.len(), |(n, _, _)| *n);
        sections.push(DocSection {
            name: name.clone(),
            body: lines[*start..end].join("\n"),
        });
    }
    sections
}

/// Whether a heading's name stands for a config section: the same parts, where a
/// part written `<role>` or `<name>` stands for any.
fn section_matches(doc: &[String], section: &[String]) -> bool {
    doc.len() == section.len()
        && doc
            .iter()
            .zip(section)
            .all(|(d, s)| d == s || (d.starts_with('<') && d.ends_with('>')))
}

#[test]
fn every_config_key_is_in_the_configuration_reference() {
    let root = repo_root();
    let reference_path = root.join("docs/configuration.md");
    let reference = read(&reference_path);
    let sections = doc_sections(&reference);

    let mut configs: Vec<PathBuf> = fs::read_dir(root.join("configs"))
        .expect("configs/")
        .map(|e| e.expect("configs/ entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    configs.sort();
    assert!(!configs.is_empty(), "no configs/*.toml found");

    // "[section] key" -> the files that have it.
    let mut missing: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut checked = 0;
    for file in &configs {
        let table: toml::Table = toml::from_str(&read(file))
            .unwrap_or_else(|e| panic!("{}: not valid TOML: {e}", file.display()));
        let mut keys = Vec::new();
        keys_of(&table, &[], &mut keys);
        for (section, key) in keys {
            checked += 1;
            let token = format!("`{key}`");
            let documented = if section.is_empty() {
                reference.contains(&token)
            } else {
                sections
                    .iter()
                    .filter(|s| section_matches(&s.name, &section))
                    .any(|s| s.body.contains(&token))
            };
            if !documented {
                let what = if section.is_empty() {
                    key
                } else {
                    format!("[{}] {key}", section.join("."))
                };
                missing.entry(what).or_default().push(shown(&root, file));
            }
        }
    }
    assert!(checked > 0, "no keys found in configs/*.toml");
    if !missing.is_empty() {
        let list: Vec<String> = missing
            .iter()
            .map(|(key, files)| format!("  {key}  (in {})", files.join(", ")))
            .collect();
        panic!(
            "{} config keys are not documented in {} (each must appear as `key` under a heading naming its section, e.g. ## `[timing]` or ## `[process.<role>]`):\n{}",
            missing.len(),
            shown(&root, &reference_path),
            list.join("\n")
        );
    }
}

// ---------------------------------------------------------------------------
// Links

/// A fence line: ``` or ~~~ (with an optional info string).
fn is_fence(line: &str) -> bool {
    let t = line.trim_start();
    t.starts_with("```") || t.starts_with("~~~")
}

/// The targets of the markdown links and images of `text`: `[text](target)`,
/// `![alt](target)` and reference definitions `[ref]: target`; not inside fenced
/// code blocks or inline code spans.
fn link_targets(text: &str) -> Vec<String> {
    // The text outside fenced blocks (fences and their contents become blank
    // lines, so that nothing joins across them).
    let mut prose = String::with_capacity(text.len());
    let mut fenced = false;
    let mut targets = Vec::new();
    for line in text.lines() {
        if is_fence(line) {
            fenced = !fenced;
        } else if !fenced {
            // A reference definition: `[ref]: target`.
            let t = line.trim_start();
            if t.starts_with('[')
                && let Some(close) = t.find("]:")
                && !t[1..close].contains(']')
                && let Some(target) = t[close + 2..].split_whitespace().next()
            {
                targets.push(target.trim_matches(['<', '>']).to_string());
            }
            prose.push_str(line);
        }
        prose.push('\n');
    }
    let chars: Vec<char> = prose.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        match chars[i] {
            // An inline code span: a run of n backticks up to the next run of
            // exactly n; an unmatched run is literal.
            '`' => {
                let n = chars[i..].iter().take_while(|c| **c == '`').count();
                let mut j = i + n;
                let mut end = None;
                while j < chars.len() {
                    if chars[j] == '`' {
                        let m = chars[j..].iter().take_while(|c| **c == '`').count();
                        if m == n {
                            end = Some(j + m);
                            break;
                        }
                        j += m;
                    } else {
                        j += 1;
                    }
                }
                i = end.unwrap_or(i + n);
            }
            ']' if chars.get(i + 1) == Some(&'(') => {
                let (target, next) = inline_target(&chars, i + 2);
                targets.push(target);
                i = next;
            }
            _ => i += 1,
        }
    }
    targets
}

/// The target of an inline link whose `(` ends just before `start`: up to the
/// matching `)`, without an optional title; `<…>` brackets removed. Returns it
/// and the index after the `)`.
fn inline_target(chars: &[char], start: usize) -> (String, usize) {
    let mut depth = 0usize;
    let mut j = start;
    while j < chars.len() {
        match chars[j] {
            '(' => depth += 1,
            ')' if depth == 0 => break,
            ')' => depth -= 1,
            '\n' if chars.get(j + 1) == Some(&'\n') => break,
            _ => {}
        }
        j += 1;
    }
    let inside: String = chars[start..j.min(chars.len())].iter().collect();
    let inside = inside.trim();
    let target = if let Some(rest) = inside.strip_prefix('<') {
        rest.split('>').next().unwrap_or_default()
    } else {
        inside.split_whitespace().next().unwrap_or_default()
    };
    (target.to_string(), j + 1)
}

/// `%20` and the like, decoded (a link to `a b.md` is written `a%20b.md`).
fn percent_decoded(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && let Some(hex) = s.get(i + 1..i + 3)
            && let Ok(b) = u8::from_str_radix(hex, 16)
        {
            out.push(b);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Whether a target leaves the repository (or stays on the page): not checked.
fn is_external(target: &str) -> bool {
    target.starts_with('#')
        || target.starts_with("mailto:")
        || target.starts_with("http://")
        || target.starts_with("https://")
        || target.contains("://")
}

/// Every markdown file the check covers: README.md and docs/**/*.md (not an
/// mdBook build folder, `docs/book/`).
fn markdown_files(root: &Path) -> Vec<PathBuf> {
    fn walk(dir: &Path, skip: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = fs::read_dir(dir) else {
            return;
        };
        for entry in entries {
            let path = entry.expect("docs/ entry").path();
            if path.is_dir() {
                if path != skip {
                    walk(&path, skip, out);
                }
            } else if path.extension().is_some_and(|x| x == "md") {
                out.push(path);
            }
        }
    }
    let mut files = vec![root.join("README.md")];
    walk(&root.join("docs"), &root.join("docs/book"), &mut files);
    files.sort();
    files
}

#[test]
fn every_relative_link_resolves() {
    let root = repo_root();
    let files = markdown_files(&root);
    assert!(
        files.len() > 1,
        "no markdown files found under {}",
        root.join("docs").display()
    );
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in &files {
        let dir = file.parent().expect("a file has a folder");
        for target in link_targets(&read(file)) {
            if is_external(&target) {
                continue;
            }
            checked += 1;
            let path = target.split(['#', '?']).next().unwrap_or_default();
            let path = percent_decoded(path);
            let why = if path.is_empty() {
                Some("empty target")
            } else if path.starts_with('/') {
                Some("absolute path: link relative to the file instead")
            } else if !dir.join(&path).exists() {
                Some("no such file or folder")
            } else {
                None
            };
            if let Some(why) = why {
                broken.push(format!("  {}: ({target}): {why}", shown(&root, file)));
            }
        }
    }
    assert!(
        checked > 0,
        "no relative links found: is the extractor broken?"
    );
    assert!(
        broken.is_empty(),
        "{} broken links (relative to the folder of the file that has them):\n{}",
        broken.len(),
        broken.join("\n")
    );
}

// ---------------------------------------------------------------------------
// The helpers themselves

#[test]
fn the_link_extractor_skips_code_and_finds_links_and_images() {
    let text = "See [a](a.md) and ![fig](figures/x.svg \"title\").\n\
                `[not](code.md)` and ``[nor](this.md)``\n\
                ```sh\n[inside](fence.md)\n```\n\
                [ref]: <def.md>\n\
                [paren](dir/f(1).md#frag) [angle](<with space.md>)\n";
    assert_eq!(
        link_targets(text),
        [
            "def.md",
            "a.md",
            "figures/x.svg",
            "dir/f(1).md#frag",
            "with space.md"
        ]
    );
    assert_eq!(percent_decoded("a%20b.md"), "a b.md");
    assert_eq!(percent_decoded("100%"), "100%");
    assert!(is_external("https://x") && is_external("#top") && is_external("mailto:a@b"));
    assert!(!is_external("docs/a.md#top"));

    let reference =
        "# T\n## `[timing]`\n| `mode` |\n### sub\n`hold_cycles`\n## `[process.<role>]`\n`cpu`\n";
    let sections = doc_sections(reference);
    let timing = sections
        .iter()
        .find(|s| s.name == ["timing"])
        .expect("[timing]");
    assert!(timing.body.contains("`mode`") && timing.body.contains("`hold_cycles`"));
    assert!(!timing.body.contains("`cpu`"));
    let process = sections
        .iter()
        .find(|s| section_matches(&s.name, &["process".into(), "plant".into()]))
        .expect("[process.<role>]");
    assert!(process.body.contains("`cpu`"));
    assert!(!section_matches(&process.name, &["process".into()]));
}
