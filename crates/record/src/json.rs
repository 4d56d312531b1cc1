//! The cycle topics' payloads as JSON, written field by field: the bytes
//! `serde_json` writes for them (a test holds the two equal over every field's
//! range, NaN and infinities included), at about a third of its cost, for the
//! four messages of every cycle. Case 1 writes 864 000 of them; with
//! `serde_json` their encoding was about half of `run.mcap`'s CPU, which in
//! `sim` adds to the wall time of controllers that already fill both cores.
//!
//! Field order and names are the payload types' own ([`crate::payload`]); a
//! field added there and not here fails the test.

use crate::payload::{AppliedMsg, CommandMsg, SetpointMsg, StateMsg};

/// A payload that writes its own JSON.
pub trait WriteJson {
    /// Appends the payload's JSON (as `serde_json::to_writer` writes it) to `out`.
    fn write_json(&self, out: &mut Vec<u8>);
}

/// Appends values in `serde_json`'s compact form.
struct Json<'a>(&'a mut Vec<u8>);

impl Json<'_> {
    /// A literal: the keys with their quotes, colons, commas and braces.
    #[inline]
    fn raw(&mut self, s: &'static [u8]) -> &mut Self {
        self.0.extend_from_slice(s);
        self
    }

    #[inline]
    fn u(&mut self, v: u64) -> &mut Self {
        self.0
            .extend_from_slice(itoa::Buffer::new().format(v).as_bytes());
        self
    }

    #[inline]
    fn i(&mut self, v: i64) -> &mut Self {
        self.0
            .extend_from_slice(itoa::Buffer::new().format(v).as_bytes());
        self
    }

    /// A float as `serde_json` writes it: the shortest form that reads back to
    /// the same bits, `null` for NaN and the infinities.
    #[inline]
    fn f(&mut self, v: f64) -> &mut Self {
        if v.is_finite() {
            self.0
                .extend_from_slice(zmij::Buffer::new().format_finite(v).as_bytes());
        } else {
            self.0.extend_from_slice(b"null");
        }
        self
    }

    #[inline]
    fn f3(&mut self, v: &[f64; 3]) -> &mut Self {
        self.raw(b"[")
            .f(v[0])
            .raw(b",")
            .f(v[1])
            .raw(b",")
            .f(v[2])
            .raw(b"]")
    }

    /// `,"key":v` if there is a value (a field `serde` skips when `None`).
    #[inline]
    fn opt_u(&mut self, key: &'static [u8], v: Option<u64>) -> &mut Self {
        if let Some(v) = v {
            self.raw(key).u(v);
        }
        self
    }

    /// As [`Self::opt_u`], signed.
    #[inline]
    fn opt_i(&mut self, key: &'static [u8], v: Option<i64>) -> &mut Self {
        if let Some(v) = v {
            self.raw(key).i(v);
        }
        self
    }

    /// The time and joint motion a state and a setpoint carry after their stamp.
    #[inline]
    fn motion(&mut self, t: f64, q: &[f64; 3], qd: &[f64; 3]) -> &mut Self {
        self.raw(b",\"t\":")
            .f(t)
            .raw(b",\"q\":")
            .f3(q)
            .raw(b",\"qd\":")
            .f3(qd)
    }

    /// The stamp's fields every cycle payload begins with.
    #[inline]
    fn stamp(&mut self, run: u32, cycle: u64, seq: u64, iteration: u32, sample: u32) -> &mut Self {
        self.raw(b"{\"run\":")
            .u(u64::from(run))
            .raw(b",\"cycle\":")
            .u(cycle)
            .raw(b",\"seq\":")
            .u(seq)
            .raw(b",\"iteration\":")
            .u(u64::from(iteration))
            .raw(b",\"sample\":")
            .u(u64::from(sample))
    }
}

impl WriteJson for StateMsg {
    fn write_json(&self, out: &mut Vec<u8>) {
        Json(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .motion(self.t, &self.q, &self.qd)
            .raw(b",\"skipped\":")
            .u(u64::from(self.skipped))
            .opt_i(b",\"wake_late_ns\":", self.wake_late_ns)
            .raw(b"}");
    }
}

impl WriteJson for SetpointMsg {
    fn write_json(&self, out: &mut Vec<u8>) {
        Json(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .motion(self.t, &self.q, &self.qd)
            .raw(b",\"qdd\":")
            .f3(&self.qdd)
            .raw(b",\"x\":")
            .f3(&self.x)
            .raw(b"}");
    }
}

impl WriteJson for CommandMsg {
    fn write_json(&self, out: &mut Vec<u8>) {
        Json(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .raw(b",\"tau\":")
            .f3(&self.tau)
            .opt_u(b",\"compute_ns\":", self.compute_ns)
            .raw(b"}");
    }
}

impl WriteJson for AppliedMsg {
    fn write_json(&self, out: &mut Vec<u8>) {
        let mut json = Json(out);
        let j = json
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .raw(b",\"tau\":")
            .f3(&self.tau)
            .raw(b",\"limited\":")
            .u(u64::from(self.limited))
            .raw(b",\"command_missed\":")
            .u(u64::from(self.command_missed))
            .raw(b",\"skipped\":")
            .u(u64::from(self.skipped))
            .raw(b",\"device_lost\":")
            .u(u64::from(self.device_lost))
            .opt_u(b",\"round_trip_ns\":", self.round_trip_ns)
            .opt_u(b",\"command_sent_ns\":", self.command_sent_ns)
            .opt_u(b",\"device_round_trip_ns\":", self.device_round_trip_ns);
        if let Some(l) = self.link {
            j.raw(b",\"link\":[");
            for (n, v) in l.iter().enumerate() {
                if n > 0 {
                    j.raw(b",");
                }
                j.u(u64::from(*v));
            }
            j.raw(b"]");
        }
        j.raw(b"}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    fn same<T: WriteJson + serde::Serialize>(p: &T) {
        let mut ours = Vec::new();
        p.write_json(&mut ours);
        let theirs = serde_json::to_vec(p).unwrap();
        assert_eq!(
            String::from_utf8(ours).unwrap(),
            String::from_utf8(theirs).unwrap()
        );
    }

    #[test]
    fn every_cycle_payload_is_the_json_serde_writes() {
        let mut b = Bits(7);
        for n in 0..20_000 {
            let realtime = n % 2 == 1;
            let s = PlantState {
                stamp: b.stamp(),
                t: b.f(),
                q: b.f3(),
                qd: b.f3(),
                skipped: b.u() as u32,
                wake_late_ns: b.u() as i64,
                ..PlantState::default()
            };
            same(&StateMsg::of(&s, realtime));
            same(&SetpointMsg::of(&Setpoint {
                stamp: b.stamp(),
                t: b.f(),
                q: b.f3(),
                qd: b.f3(),
                qdd: b.f3(),
                x: b.f3(),
            }));
            same(&CommandMsg::of(
                &Command {
                    stamp: b.stamp(),
                    tau: b.f3(),
                    compute_ns: b.u(),
                },
                realtime,
            ));
            let link = LinkEvents {
                crc_failures: b.u() as u32,
                malformed: b.u() as u32,
                wrong_cycle: b.u() as u32,
                stale: b.u() as u32,
                retransmits: b.u() as u32,
                ..LinkEvents::default()
            };
            same(&AppliedMsg::of(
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
            ));
        }
    }
}
