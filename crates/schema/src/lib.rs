//! The JSON Schema of a JSON form, derived from its Rust type: one set of rules for
//! every schema the cell publishes (run.mcap's channels, the live view's), so that a
//! form is written once, as a type, and its schema cannot drift from it.
//!
//! A form is a serde struct with `#[derive(Serialize, JsonSchema)]`: its doc
//! comments are the schema's descriptions (so they are written for the person
//! reading the schema in a viewer: no intra-doc links), and
//! `#[schemars(rename = "deltacell.Name")]` gives its title. [`of`] generates the
//! schema as the viewers (Foxglove, Lichtblick, PlotJuggler) read it:
//!
//! - JSON Schema draft 2020-12, describing what is serialised;
//! - every subschema inline: Foxglove does not follow `$ref`;
//! - every field of one type: an optional field (`Option<T>` with
//!   `#[serde(default, skip_serializing_if = "Option::is_none")]`, absent when
//!   `None`) is described by `T`'s schema and left out of `required`, not as
//!   "`T` or null", since viewers build their field lists from single-type
//!   schemas. JSON has no NaN or infinity either: a non-finite `f64` is written as
//!   null, and the schema says `number` all the same;
//! - a description is the doc comment's prose: its lines joined by spaces (the
//!   wrapping of the source is not kept), its paragraphs by a blank line.
//!
//! ```
//! use schemars::JsonSchema;
//! use serde::Serialize;
//!
//! /// A sample.
//! #[derive(Serialize, JsonSchema)]
//! #[schemars(rename = "deltacell.Example")]
//! struct Example {
//!     /// Joint angles (rad).
//!     q: [f64; 3],
//!     /// Realtime only: its lateness (ns).
//!     #[serde(default, skip_serializing_if = "Option::is_none")]
//!     late_ns: Option<i64>,
//! }
//!
//! let s = deltacell_schema::of::<Example>();
//! assert_eq!(s["title"], "deltacell.Example");
//! assert_eq!(s["description"], "A sample.");
//! assert_eq!(s["properties"]["q"]["maxItems"], 3);
//! assert_eq!(s["properties"]["late_ns"]["type"], "integer");
//! assert_eq!(s["required"], serde_json::json!(["q"]));
//! ```

use schemars::generate::SchemaSettings;
use schemars::transform::{RecursiveTransform, Transform};
use schemars::{JsonSchema, Schema};
use serde_json::Value;

/// The JSON Schema of `T`'s serialised form, by the rules above.
#[must_use]
pub fn of<T: JsonSchema>() -> Value {
    let generator = SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let mut schema = generator.into_root_schema_for::<T>();
    RecursiveTransform(single_type).transform(&mut schema);
    RecursiveTransform(prose).transform(&mut schema);
    schema.to_value()
}

/// Where `value` departs from `schema`, `None` if it does not: a check of a form's
/// messages against its schema (run.mcap's, the live view's, in tests) for the
/// part of JSON Schema that [`of`] generates for the cell's forms: `type`,
/// `properties` (a property the schema does not list is a departure: a form's
/// schema lists every field it writes), `required`, `items`, `minItems`,
/// `maxItems` and `minimum`. A `number` may be null (a non-finite value).
#[must_use]
pub fn departure(schema: &Value, value: &Value) -> Option<String> {
    departure_at("", schema, value)
}

fn departure_at(at: &str, schema: &Value, value: &Value) -> Option<String> {
    let ty = schema.get("type").and_then(Value::as_str);
    let fits = match ty {
        None => true,
        Some("integer") => value.is_i64() || value.is_u64(),
        Some("number") => value.is_number() || value.is_null(),
        Some("boolean") => value.is_boolean(),
        Some("string") => value.is_string(),
        Some("array") => value.is_array(),
        Some("object") => value.is_object(),
        Some(_) => false,
    };
    if !fits {
        return Some(format!("{at}: {value} is not of type {}", schema["type"]));
    }
    let minimum = schema.get("minimum").and_then(Value::as_f64);
    if let (Some(min), Some(v)) = (minimum, value.as_f64())
        && v < min
    {
        return Some(format!("{at}: {value} is below the minimum {min}"));
    }
    if let Some(items) = value.as_array() {
        let len = items.len() as u64;
        let min = schema.get("minItems").and_then(Value::as_u64).unwrap_or(0);
        let max = schema
            .get("maxItems")
            .and_then(Value::as_u64)
            .unwrap_or(u64::MAX);
        if !(min..=max).contains(&len) {
            return Some(format!("{at}: {len} items, not {min} to {max}"));
        }
        if let Some(item) = schema.get("items") {
            for (i, v) in items.iter().enumerate() {
                if let Some(d) = departure_at(&format!("{at}[{i}]"), item, v) {
                    return Some(d);
                }
            }
        }
    }
    if let Some(fields) = value.as_object() {
        let properties = schema.get("properties").and_then(Value::as_object);
        for (k, v) in fields {
            let Some(p) = properties.and_then(|p| p.get(k)) else {
                return Some(format!("{at}.{k}: not in the schema"));
            };
            if let Some(d) = departure_at(&format!("{at}.{k}"), p, v) {
                return Some(d);
            }
        }
        for r in schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let r = r.as_str().unwrap_or_default();
            if !fields.contains_key(r) {
                return Some(format!("{at}.{r}: required, absent"));
            }
        }
    }
    None
}

/// `"type": ["T", "null"]` (an `Option<T>`) becomes `"type": "T"`.
fn single_type(schema: &mut Schema) {
    let Some(Value::Array(types)) = schema.get_mut("type") else {
        return;
    };
    types.retain(|t| t != "null");
    if let [one] = types.as_slice() {
        let one = one.clone();
        schema.insert("type".into(), one);
    }
}

/// A description's lines joined into paragraphs.
fn prose(schema: &mut Schema) {
    let Some(Value::String(d)) = schema.get_mut("description") else {
        return;
    };
    *d = d
        .split("\n\n")
        .map(|p| p.split('\n').map(str::trim).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n\n");
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;
    use serde_json::json;

    /// A form with every kind of field the cell's forms have,
    /// described on two lines.
    ///
    /// And a second paragraph.
    #[derive(Serialize, JsonSchema)]
    #[schemars(rename = "deltacell.Test")]
    #[allow(dead_code)]
    struct Form {
        /// A count.
        n: u64,
        /// A signed count.
        d: i32,
        /// A value (s).
        t: f64,
        /// A flag.
        on: bool,
        /// A name.
        name: String,
        /// Three values (m).
        x: [f64; 3],
        /// Counters.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<[u32; 5]>,
        /// Sometimes there.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        late_ns: Option<i64>,
    }

    #[test]
    fn a_form_is_one_object_of_single_type_fields_described_by_its_doc_comments() {
        let s = of::<Form>();
        assert_eq!(s["$schema"], "https://json-schema.org/draft/2020-12/schema");
        assert_eq!(s["title"], "deltacell.Test");
        assert_eq!(
            s["description"],
            "A form with every kind of field the cell's forms have, described on two lines.\n\nAnd a second paragraph."
        );
        assert_eq!(s["type"], "object");
        assert!(s.get("$defs").is_none(), "{s}");
        let p = &s["properties"];
        for (field, ty) in [
            ("n", "integer"),
            ("d", "integer"),
            ("t", "number"),
            ("on", "boolean"),
            ("name", "string"),
            ("x", "array"),
            ("link", "array"),
            ("late_ns", "integer"),
        ] {
            assert_eq!(p[field]["type"], ty, "{field}: {}", p[field]);
        }
        assert_eq!(p["n"]["minimum"], 0);
        assert_eq!(p["t"]["description"], "A value (s).");
        assert_eq!(p["x"]["items"]["type"], "number");
        assert_eq!(
            (&p["x"]["minItems"], &p["x"]["maxItems"]),
            (&json!(3), &json!(3))
        );
        assert_eq!(p["link"]["items"]["type"], "integer");
        assert_eq!(p["link"]["maxItems"], 5);
        assert_eq!(s["required"], json!(["n", "d", "t", "on", "name", "x"]));
    }

    #[test]
    fn a_message_departs_from_its_schema_by_a_field_of_another_type_shape_or_name() {
        let s = of::<Form>();
        let ok = json!({"n": 1, "d": -2, "t": 0.5, "on": true, "name": "a", "x": [1.0, 2.0, 3.0]});
        assert_eq!(departure(&s, &ok), None);
        let mut all = ok.clone();
        all["link"] = json!([0, 1, 2, 3, 4]);
        all["late_ns"] = json!(-7);
        all["t"] = Value::Null;
        assert_eq!(departure(&s, &all), None);
        for (field, bad, why) in [
            ("n", json!(-1), ".n: -1 is below the minimum 0"),
            ("d", json!(0.5), ".d: 0.5 is not of type \"integer\""),
            ("on", json!(1), ".on: 1 is not of type \"boolean\""),
            ("x", json!([1.0, 2.0]), ".x: 2 items, not 3 to 3"),
            (
                "link",
                json!([0, 1, 2, 3, 4.5]),
                ".link[4]: 4.5 is not of type \"integer\"",
            ),
            ("extra", json!(0), ".extra: not in the schema"),
        ] {
            let mut m = ok.clone();
            m[field] = bad;
            assert_eq!(departure(&s, &m).as_deref(), Some(why), "{field}");
        }
        let mut m = ok;
        m.as_object_mut().unwrap().remove("name");
        assert_eq!(
            departure(&s, &m).as_deref(),
            Some(".name: required, absent")
        );
    }
}
