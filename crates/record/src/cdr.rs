//! The cycle topics' payloads in CDR, as ROS 2 writes them (little-endian,
//! XCDR1: each primitive aligned to its size from the end of the 4-byte
//! encapsulation header), each described by a `ros2msg` definition derived from
//! the payload's type ([`definition`]): what Foxglove and PlotJuggler decode a
//! ROS 2 channel of an MCAP file by, and Python's `mcap-ros2-support` (which read
//! every message of a Case 1 file by it, 2026-12-21).
//!
//! Why not JSON, which the cycle topics were until 2026-12: Case 1 writes 864 000
//! of these payloads, and in `deltacell sim` (whose controllers already fill both
//! cores) their text (keys and shortest-form digits) and its compression cost 0.91
//! CPU-s of 3.94, against 0.36 as CDR, whose messages are half the bytes (107 MB
//! against 208; medians of 5 rounds, docs/benchmarks.md).
//!
//! [`Layout`] reads a payload back by its definition, as a viewer does, so a test
//! that round-trips payloads through it also holds the definition to the bytes.

use std::sync::Arc;

use serde::de::value::{Error as DeError, MapDeserializer, SeqDeserializer};
use serde::de::{DeserializeOwned, IntoDeserializer, Visitor};
use serde::forward_to_deserialize_any;
use serde_json::Value;

use crate::CdrError;

/// The channels' message encoding.
pub const MESSAGE_ENCODING: &str = "cdr";

/// The channels' schema encoding.
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// The encapsulation header: plain CDR, little-endian.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A payload that writes its own CDR.
pub trait WriteCdr {
    /// Appends the payload to `out`: its encapsulation header, then its fields
    /// aligned from the header's end.
    fn write_cdr(&self, out: &mut Vec<u8>);
}

/// Appends primitives, each aligned to its size from the end of the header: what
/// a payload's [`WriteCdr`] writes with.
pub(crate) struct Cdr<'a> {
    out: &'a mut Vec<u8>,
    base: usize,
}

impl<'a> Cdr<'a> {
    pub(crate) fn begin(out: &'a mut Vec<u8>) -> Self {
        out.extend_from_slice(&CDR_LE);
        let base = out.len();
        Self { out, base }
    }

    #[inline]
    fn put<const N: usize>(&mut self, bytes: [u8; N]) -> &mut Self {
        let pad = (N - (self.out.len() - self.base) % N) % N;
        self.out.extend_from_slice(&[0; 8][..pad]);
        self.out.extend_from_slice(&bytes);
        self
    }

    #[inline]
    pub(crate) fn u32(&mut self, v: u32) -> &mut Self {
        self.put(v.to_le_bytes())
    }

    #[inline]
    pub(crate) fn u64(&mut self, v: u64) -> &mut Self {
        self.put(v.to_le_bytes())
    }

    #[inline]
    pub(crate) fn f64(&mut self, v: f64) -> &mut Self {
        self.put(v.to_le_bytes())
    }

    #[inline]
    pub(crate) fn f3(&mut self, v: &[f64; 3]) -> &mut Self {
        self.f64(v[0]).f64(v[1]).f64(v[2])
    }

    /// A field the definition has only when there is a value (realtime).
    #[inline]
    pub(crate) fn opt<const N: usize>(&mut self, v: Option<[u8; N]>) -> &mut Self {
        if let Some(b) = v {
            self.put(b);
        }
        self
    }

    /// The time and joint motion a state and a setpoint carry after their stamp.
    #[inline]
    pub(crate) fn motion(&mut self, t: f64, q: &[f64; 3], qd: &[f64; 3]) -> &mut Self {
        self.f64(t).f3(q).f3(qd)
    }

    /// The stamp's fields every cycle payload begins with.
    #[inline]
    pub(crate) fn stamp(
        &mut self,
        run: u32,
        cycle: u64,
        seq: u64,
        iteration: u32,
        sample: u32,
    ) -> &mut Self {
        self.u32(run).u64(cycle).u64(seq).u32(iteration).u32(sample)
    }
}

/// A primitive of a definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Primitive {
    U32,
    U64,
    I32,
    I64,
    F64,
}

impl Primitive {
    const NAMES: [(&str, Self); 5] = [
        ("uint32", Self::U32),
        ("uint64", Self::U64),
        ("int32", Self::I32),
        ("int64", Self::I64),
        ("float64", Self::F64),
    ];

    fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, p)| *p == self)
            .expect("listed")
            .0
    }

    fn size(self) -> usize {
        match self {
            Self::U32 | Self::I32 => 4,
            Self::U64 | Self::I64 | Self::F64 => 8,
        }
    }

    /// The primitive of a JSON Schema `format` (schemars' names for Rust's).
    fn of_format(format: &str) -> Option<Self> {
        Some(match format {
            "uint32" => Self::U32,
            "uint64" => Self::U64,
            "int32" => Self::I32,
            "int64" => Self::I64,
            "double" => Self::F64,
            _ => return None,
        })
    }

    fn read(self, b: &[u8]) -> Field {
        let mut w = [0; 8];
        w[..b.len()].copy_from_slice(b);
        let x = u64::from_le_bytes(w);
        match self {
            Self::U32 | Self::U64 => Field::U(x),
            Self::I32 => Field::I(i64::from(x as u32 as i32)),
            Self::I64 => Field::I(x as i64),
            Self::F64 => Field::F(f64::from_bits(x)),
        }
    }
}

/// The `ros2msg` definition of a payload: a comment with the type's description,
/// then each field in serialisation order (`fields`), its description as a
/// comment above it, its type from the JSON Schema's (`schema`, as
/// [`deltacell_schema::of`] writes it). A field the schema does not require
/// (realtime timing) is in it only if `optional`.
///
/// # Panics
/// A field whose type has no CDR form here (a test covers every payload's).
#[must_use]
pub fn definition(schema: &Value, fields: &[String], optional: bool) -> String {
    let mut text = String::new();
    let comment = |text: &mut String, s: &Value| {
        for line in s.as_str().unwrap_or_default().lines() {
            text.push_str(if line.is_empty() { "#" } else { "# " });
            text.push_str(line);
            text.push('\n');
        }
    };
    comment(&mut text, &schema["description"]);
    let required = schema["required"].as_array().cloned().unwrap_or_default();
    for name in fields {
        if !optional && !required.contains(&Value::from(name.as_str())) {
            continue;
        }
        let p = &schema["properties"][name];
        let (item, count) = match p["type"].as_str() {
            Some("array") => (&p["items"], p["maxItems"].as_u64()),
            _ => (p, None),
        };
        let primitive = item["format"]
            .as_str()
            .and_then(Primitive::of_format)
            .unwrap_or_else(|| panic!("{name}: no CDR form for {p}"));
        assert!(
            count.is_none() || p["minItems"] == p["maxItems"],
            "{name}: only fixed-size arrays"
        );
        comment(&mut text, &p["description"]);
        let suffix = count.map_or_else(String::new, |n| format!("[{n}]"));
        text.push_str(&format!("{}{suffix} {name}\n", primitive.name()));
    }
    text
}

/// A decoded field.
#[derive(Debug, Clone, PartialEq)]
pub enum Field {
    /// An unsigned integer.
    U(u64),
    /// A signed integer.
    I(i64),
    /// A float.
    F(f64),
    /// A fixed-size array.
    Array(Vec<Field>),
}

impl Field {
    /// As JSON (a NaN or an infinity as null, which JSON has no word for).
    #[must_use]
    pub fn to_json(&self) -> Value {
        match self {
            Self::U(x) => Value::from(*x),
            Self::I(x) => Value::from(*x),
            Self::F(x) => serde_json::Number::from_f64(*x).map_or(Value::Null, Value::Number),
            Self::Array(xs) => Value::Array(xs.iter().map(Self::to_json).collect()),
        }
    }
}

impl<'de> serde::Deserializer<'de> for Field {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, DeError> {
        match self {
            Self::U(x) => v.visit_u64(x),
            Self::I(x) => v.visit_i64(x),
            Self::F(x) => v.visit_f64(x),
            Self::Array(xs) => v.visit_seq(SeqDeserializer::new(xs.into_iter())),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value, DeError> {
        v.visit_some(self)
    }

    forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
        byte_buf unit unit_struct newtype_struct seq tuple tuple_struct map struct
        enum identifier ignored_any
    }
}

impl IntoDeserializer<'_, DeError> for Field {
    type Deserializer = Self;

    fn into_deserializer(self) -> Self {
        self
    }
}

/// A `ros2msg` definition of primitives and fixed-size arrays of them, read: what
/// a viewer does with a channel's schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    fields: Arc<[(String, Primitive, Option<usize>)]>,
}

impl Layout {
    /// Reads a definition (comments and blank lines skipped).
    ///
    /// # Errors
    /// [`CdrError::UnsupportedLine`]: a line that is not `<primitive>[<n>] <name>`
    /// with a primitive of [`definition`]'s (what this reader needs; a viewer
    /// reads any).
    pub fn parse(text: &str) -> Result<Self, CdrError> {
        let mut fields = Vec::new();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or_default().trim();
            if line.is_empty() {
                continue;
            }
            let bad = || CdrError::UnsupportedLine {
                line: line.to_string(),
            };
            let (ty, name) = line.split_once(' ').ok_or_else(bad)?;
            let (base, count) = match ty.split_once('[') {
                Some((base, n)) => {
                    let n = n.strip_suffix(']').and_then(|n| n.parse().ok());
                    (base, Some(n.ok_or_else(bad)?))
                }
                None => (ty, None),
            };
            let primitive = Primitive::NAMES
                .iter()
                .find(|(n, _)| *n == base)
                .ok_or_else(bad)?
                .1;
            fields.push((name.trim().to_string(), primitive, count));
        }
        Ok(Self {
            fields: fields.into(),
        })
    }

    /// The fields of `payload`, in order.
    ///
    /// # Errors
    /// Not a little-endian CDR payload of this layout: [`CdrError::NotLittleEndian`],
    /// [`CdrError::Truncated`] or [`CdrError::TrailingBytes`].
    pub fn decode(&self, payload: &[u8]) -> Result<Vec<(String, Field)>, CdrError> {
        let body = match payload.split_at_checked(4) {
            Some((head, body)) if head == CDR_LE => body,
            _ => return Err(CdrError::NotLittleEndian),
        };
        let mut at = 0;
        let mut out = Vec::with_capacity(self.fields.len());
        for (name, p, count) in self.fields.iter() {
            let size = p.size();
            let mut one = || {
                at += (size - at % size) % size;
                let b = body.get(at..at + size).ok_or_else(|| CdrError::Truncated {
                    field: name.clone(),
                })?;
                at += size;
                Ok::<_, CdrError>(p.read(b))
            };
            let field = match count {
                None => one()?,
                Some(n) => Field::Array((0..*n).map(|_| one()).collect::<Result<_, _>>()?),
            };
            out.push((name.clone(), field));
        }
        if body.len() > at {
            return Err(CdrError::TrailingBytes {
                extra: body.len() - at,
            });
        }
        Ok(out)
    }

    /// `payload` decoded into `T` (a payload type of [`crate::payload`]).
    ///
    /// # Errors
    /// As [`Layout::decode`], or fields not of `T`'s shape ([`CdrError::Shape`]).
    pub fn decode_into<T: DeserializeOwned>(&self, payload: &[u8]) -> Result<T, CdrError> {
        let fields = self.decode(payload)?;
        Ok(T::deserialize(MapDeserializer::<_, DeError>::new(
            fields.into_iter(),
        ))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Topic;
    use crate::payload::{AppliedMsg, CommandMsg, SetpointMsg, StateMsg, channel_schemas};
    use deltacell_msgs::{Applied, Command, LinkEvents, PlantState, Setpoint, Stamp};

    /// A deterministic stream of bits (splitmix64).
    struct Bits(u64);

    impl Bits {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        /// Any float: special values, integers, the edges, and random bits (every
        /// exponent, subnormals included).
        fn f(&mut self) -> f64 {
            const EDGES: [f64; 12] = [
                0.0,
                -0.0,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MIN_POSITIVE,
                f64::MAX,
                f64::MIN,
                f64::EPSILON,
                1.0,
                -3.0,
                1e16,
            ];
            match self.next() % 4 {
                0 => EDGES[(self.next() % EDGES.len() as u64) as usize],
                1 => (self.next() % 100_000) as f64 / 1000.0 - 50.0,
                _ => f64::from_bits(self.next()),
            }
        }

        fn f3(&mut self) -> [f64; 3] {
            [self.f(), self.f(), self.f()]
        }

        /// Any integer: small ones mostly, and the type's whole range.
        fn u(&mut self) -> u64 {
            if self.next().is_multiple_of(2) {
                self.next() % 1000
            } else {
                self.next()
            }
        }

        fn stamp(&mut self) -> Stamp {
            Stamp {
                cycle: self.u(),
                seq: self.u(),
                time_ns: self.u(),
                iteration: self.u() as u32,
                sample: self.u() as u32,
                run: self.u() as u32,
                reserved: 0,
            }
        }
    }

    /// `p` written, read back by its channel's definition (as a viewer reads it)
    /// and written again: the same bytes, so every field survived to the bit
    /// (NaN included) and the definition names the fields the bytes hold.
    fn same<T: WriteCdr + serde::de::DeserializeOwned>(p: &T, layout: &(String, Layout)) {
        let mut ours = Vec::new();
        p.write_cdr(&mut ours);
        let back: T = layout
            .1
            .decode_into(&ours)
            .unwrap_or_else(|e| panic!("{}: {e}", layout.0));
        let mut again = Vec::new();
        back.write_cdr(&mut again);
        assert_eq!(ours, again, "{}", layout.0);
    }

    /// Each topic's layout, from its channel's definition, without (0) and with
    /// (1) the realtime timing.
    fn layouts() -> [Vec<(String, Layout)>; 2] {
        [false, true].map(|realtime| {
            channel_schemas(realtime)
                .into_iter()
                .take(4)
                .map(|c| {
                    let text = String::from_utf8(c.data).unwrap();
                    (c.name, Layout::parse(&text).unwrap())
                })
                .collect()
        })
    }

    #[test]
    fn every_cycle_payload_reads_back_to_the_bit_by_its_definition() {
        let layouts = layouts();
        let mut b = Bits(7);
        for n in 0..20_000 {
            let realtime = n % 2 == 1;
            let l = &layouts[usize::from(realtime)];
            let s = PlantState {
                stamp: b.stamp(),
                t: b.f(),
                q: b.f3(),
                qd: b.f3(),
                skipped: b.u() as u32,
                wake_late_ns: b.u() as i64,
                ..PlantState::default()
            };
            same(&StateMsg::of(&s, realtime), &l[Topic::State as usize]);
            same(
                &SetpointMsg::of(&Setpoint {
                    stamp: b.stamp(),
                    t: b.f(),
                    q: b.f3(),
                    qd: b.f3(),
                    qdd: b.f3(),
                    x: b.f3(),
                }),
                &l[Topic::Setpoint as usize],
            );
            same(
                &CommandMsg::of(
                    &Command {
                        stamp: b.stamp(),
                        tau: b.f3(),
                        compute_ns: b.u(),
                    },
                    realtime,
                ),
                &l[Topic::Command as usize],
            );
            let link = LinkEvents {
                crc_failures: b.u() as u32,
                malformed: b.u() as u32,
                wrong_cycle: b.u() as u32,
                stale: b.u() as u32,
                retransmits: b.u() as u32,
                ..LinkEvents::default()
            };
            same(
                &AppliedMsg::of(
                    &Applied {
                        stamp: b.stamp(),
                        tau: b.f3(),
                        limited: b.u() as u32,
                        command_missed: b.u() as u32,
                        skipped: b.u() as u32,
                        device_lost: b.u() as u32,
                        round_trip_ns: b.u(),
                        command_sent_ns: b.u(),
                        device_round_trip_ns: b.u(),
                        link,
                    },
                    realtime,
                ),
                &l[Topic::Applied as usize],
            );
        }
    }

    #[test]
    fn a_payload_that_is_not_its_definitions_is_refused_with_the_reason() {
        let [state, ..] = &layouts()[0][..] else {
            panic!("four layouts");
        };
        let mut ok = Vec::new();
        StateMsg::of(&PlantState::default(), false).write_cdr(&mut ok);
        assert!(state.1.decode(&ok).is_ok());
        let cut = state.1.decode(&ok[..ok.len() - 1]).unwrap_err();
        assert_eq!(cut.to_string(), "the payload ends in skipped");
        let mut long = ok.clone();
        long.extend_from_slice(&[0; 8]);
        assert_eq!(
            state.1.decode(&long).unwrap_err().to_string(),
            "8 bytes beyond the last field"
        );
        let mut big_endian = ok.clone();
        big_endian[1] = 0x00;
        assert_eq!(
            state.1.decode(&big_endian).unwrap_err().to_string(),
            "not a little-endian CDR payload"
        );
        // A field of another type in the same bytes: the payload type refuses it.
        let wrong = Layout::parse("float64 run\nuint64 cycle").unwrap();
        assert!(wrong.decode_into::<StateMsg>(&ok[..20]).is_err());
        assert!(
            Layout::parse("string name")
                .unwrap_err()
                .to_string()
                .contains("string name")
        );
        assert!(Layout::parse("float64[x] q").is_err());
    }
}
