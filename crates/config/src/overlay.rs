//! `--set KEY=VALUE`: a typed overlay on a parsed config. Each setting replaces
//! one value of the file's TOML table before it is validated, so a setting is
//! checked exactly as the file's own key is (type, range, the path's reach) and
//! refused in the same one line, naming the setting.
//!
//! Keys are dotted paths of the file: `trajectory.leg_duration_s`,
//! `cell.seed`, `process.plant.cpu`. A `[[controller]]` is named by its `name`
//! (`controller.pid.kp`), or `*` for every controller whose kind has that key
//! (`controller.*.gain_unit`); a `[[payload]]` by its index (`payload.0.mass_kg`).
//! A value is TOML (`0.6`, `[1, 2, 3]`, `true`, `"sat"`); a bare word that is not
//! TOML is a string (`robust=sat`).

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

use crate::raw::Kind;

/// One `KEY=VALUE` of `--set`.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// The dotted key as given.
    pub key: String,
    /// The value, as TOML.
    pub value: toml::Value,
    /// `KEY=VALUE` as given (how errors and records name it).
    text: String,
}

/// A `--set` argument that is not `KEY=VALUE`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{why}")]
pub struct SettingError {
    /// The argument.
    pub text: String,
    /// What is wrong with it.
    pub why: String,
}

impl FromStr for Setting {
    type Err = SettingError;

    fn from_str(text: &str) -> Result<Self, SettingError> {
        let fail = |why: &str| SettingError {
            text: text.to_string(),
            why: why.to_string(),
        };
        let (key, raw) = text
            .split_once('=')
            .ok_or_else(|| fail("expected KEY=VALUE, e.g. trajectory.leg_duration_s=0.6"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(fail(
                "expected a dotted key of the config, e.g. controller.pid.kp",
            ));
        }
        let raw = raw.trim();
        if raw.is_empty() {
            return Err(fail("expected a value after '='"));
        }
        let value = format!("v = {raw}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.to_string()));
        Ok(Self {
            key: key.to_string(),
            value,
            text: format!("{key}={raw}"),
        })
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl Setting {
    /// A setting of `key` to `value` (what a search over readings makes).
    #[must_use]
    pub fn new(key: &str, value: toml::Value) -> Self {
        let text = format!("{key}={value}");
        Self {
            key: key.to_string(),
            value,
            text,
        }
    }
}

/// Where a setting landed: the keys the validation names it by
/// (`controller[2].kp` for `controller.pid.kp`).
#[derive(Debug, Clone)]
pub(crate) struct Landed {
    pub setting: Setting,
    pub keys: Vec<String>,
}

impl Landed {
    /// Whether an error at `key` (with `message`) is this setting's.
    pub(crate) fn owns(&self, key: &str, message: &str) -> bool {
        let last = self.setting.key.rsplit('.').next().unwrap_or_default();
        self.keys.iter().any(|k| {
            k == key
                || key.starts_with(&format!("{k}."))
                || key.starts_with(&format!("{k}["))
                // At a table above it: it made that table, or is the unknown key.
                || k.starts_with(&format!("{key}."))
                || (k.starts_with(key) && message.contains(&format!("`{last}`")))
        })
    }
}

/// Applies `settings` in order to the config table `doc`, as `--set` does, for
/// a tool that writes the result as a file of its own (it is validated when
/// that file is read).
///
/// # Errors
/// The first setting that cannot land (a controller or payload that is not
/// there, a key through a value that is not a table).
pub fn apply_settings(doc: &mut toml::Table, settings: &[Setting]) -> Result<(), SettingError> {
    apply(doc, settings).map(|_| ())
}

/// Applies `settings` in order to `doc`, the file's table.
///
/// # Errors
/// One line naming the setting: a controller or payload that is not there, a
/// key that runs through a value that is not a table.
pub(crate) fn apply(
    doc: &mut toml::Table,
    settings: &[Setting],
) -> Result<Vec<Landed>, SettingError> {
    settings
        .iter()
        .map(|s| {
            let keys = apply_one(doc, s).map_err(|why| SettingError {
                text: s.to_string(),
                why,
            })?;
            Ok(Landed {
                setting: s.clone(),
                keys,
            })
        })
        .collect()
}

fn apply_one(doc: &mut toml::Table, s: &Setting) -> Result<Vec<String>, String> {
    let parts: Vec<&str> = s.key.split('.').collect();
    match parts.as_slice() {
        ["controller", who, field] => controller(doc, who, field, &s.value),
        ["controller", ..] => {
            Err("expected controller.<name>.<key> or controller.*.<key>".to_string())
        }
        ["payload", n, field] => {
            let n: usize = n
                .parse()
                .map_err(|_| "expected payload.<index>.<key>".to_string())?;
            let entries = doc
                .get_mut("payload")
                .and_then(toml::Value::as_array_mut)
                .map_or(0, |a| a.len());
            let entry = doc
                .get_mut("payload")
                .and_then(toml::Value::as_array_mut)
                .and_then(|a| a.get_mut(n))
                .and_then(toml::Value::as_table_mut)
                .ok_or_else(|| {
                    format!("the config has {entries} [[payload]] entries: expected an index below")
                })?;
            entry.insert((*field).to_string(), s.value.clone());
            Ok(vec![format!("payload[{n}].{field}")])
        }
        _ => {
            let (last, path) = parts.split_last().expect("a key has a part");
            let mut table = doc;
            for (depth, part) in path.iter().enumerate() {
                let entry = table
                    .entry((*part).to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                table = entry.as_table_mut().ok_or_else(|| {
                    format!(
                        "`{}` is not a table of the config",
                        parts[..=depth].join(".")
                    )
                })?;
            }
            table.insert((*last).to_string(), s.value.clone());
            Ok(vec![s.key.clone()])
        }
    }
}

/// `controller.<name>.<field>` or `controller.*.<field>`.
fn controller(
    doc: &mut toml::Table,
    who: &str,
    field: &str,
    value: &toml::Value,
) -> Result<Vec<String>, String> {
    let Some(all) = doc
        .get_mut("controller")
        .and_then(toml::Value::as_array_mut)
    else {
        return Err("the config has no [[controller]]".to_string());
    };
    let names: Vec<String> = all
        .iter()
        .filter_map(|c| c.get("name").and_then(toml::Value::as_str))
        .map(str::to_string)
        .collect();
    let mut keys = Vec::new();
    for (n, c) in all.iter_mut().enumerate() {
        let Some(t) = c.as_table_mut() else { continue };
        let name = t.get("name").and_then(toml::Value::as_str).unwrap_or("");
        let kind = t
            .get("kind")
            .and_then(toml::Value::as_str)
            .and_then(Kind::from_name);
        let chosen = if who == "*" {
            field == "name" || kind.is_some_and(|k| k.accepted().contains(&field))
        } else {
            name == who
        };
        if chosen {
            t.insert(field.to_string(), value.clone());
            keys.push(format!("controller[{n}].{field}"));
        }
    }
    if keys.is_empty() {
        return Err(if who == "*" {
            format!("no [[controller]] of the config has the key `{field}`")
        } else {
            format!(
                "no [[controller]] named {who:?}: expected one of {} or *",
                names.join(", ")
            )
        });
    }
    Ok(keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_is_toml_and_a_bare_word_a_string() {
        let s: Setting = "trajectory.leg_duration_s=0.6".parse().unwrap();
        assert_eq!(s.value, toml::Value::Float(0.6));
        let s: Setting = "controller.pid.kp=[1, 2, 3]".parse().unwrap();
        assert!(s.value.is_array());
        let s: Setting = "controller.mbilc.robust=sat".parse().unwrap();
        assert_eq!(s.value, toml::Value::String("sat".into()));
        let s: Setting = "output.mcap=false".parse().unwrap();
        assert_eq!(s.value, toml::Value::Boolean(false));
        assert_eq!(s.to_string(), "output.mcap=false");
        for bad in ["x", "=1", "a..b=1", "a.b="] {
            let e = bad.parse::<Setting>().unwrap_err();
            assert_eq!(e.text, bad);
            assert!(e.to_string().starts_with("expected"), "{e}");
        }
    }

    #[test]
    fn controllers_are_named_by_name_or_star_and_payloads_by_index() {
        let mut doc: toml::Table = "[[controller]]\nname = \"a\"\nkind = \"mbilc\"\n\
             [[controller]]\nname = \"b\"\nkind = \"pid\"\n\
             [[controller]]\nname = \"c\"\nkind = \"pdilc\"\n\
             [[payload]]\nfrom_iteration = 3\nto_iteration = 4\nmass_kg = 0.2\n"
            .parse()
            .unwrap();
        let set = |k: &str| k.parse::<Setting>().unwrap();
        let landed = apply(
            &mut doc,
            &[
                set("controller.b.kp=12"),
                set("controller.*.gain_unit=deg"),
                set("payload.0.mass_kg=0.3"),
                set("trajectory.transit=bump"),
            ],
        )
        .unwrap();
        assert_eq!(landed[0].keys, ["controller[1].kp"]);
        assert_eq!(
            landed[1].keys,
            ["controller[1].gain_unit", "controller[2].gain_unit"]
        );
        assert_eq!(doc["payload"][0]["mass_kg"].as_float(), Some(0.3));
        assert_eq!(doc["trajectory"]["transit"].as_str(), Some("bump"));
        let e = apply(&mut doc, &[set("controller.zz.kp=1")]).unwrap_err();
        assert_eq!(e.text, "controller.zz.kp=1");
        assert_eq!(
            e.to_string(),
            "no [[controller]] named \"zz\": expected one of a, b, c or *"
        );
        let e = apply(&mut doc, &[set("payload.5.mass_kg=1")]).unwrap_err();
        assert!(e.to_string().contains("1 [[payload]] entries"), "{e}");
        let e = apply(&mut doc, &[set("trajectory.transit.x=1")]).unwrap_err();
        assert!(
            e.to_string()
                .contains("`trajectory.transit` is not a table"),
            "{e}"
        );
    }
}
