//! The live view of a running cell (`deltacell run … --live ADDR`): a WebSocket
//! client speaking the Foxglove protocol connects to the logger, gets its channels
//! advertised, subscribes and receives the cell's state, tracking error and
//! iterations as the cell runs, while the files stay whole. An address in use is
//! bad input before anything starts (and the logger's own bind failing is its
//! setup error, exit 2).

mod common;

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use common::cell::{Supervisor, cell_config, shm_files_of, unique};
use common::{latency, run, stderr, summary};
use serde_json::{Value, json};
use tungstenite::client::ClientRequestBuilder;
use tungstenite::{Message, WebSocket};

/// A loopback TCP port nobody holds now (the OS's pick; released at once).
fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A viewer as Foxglove is one (subprotocol `foxglove.sdk.v1`, which the
/// `foxglove` crate's server negotiates).
struct Viewer {
    ws: WebSocket<TcpStream>,
    /// Advertised channels: (id, topic).
    channels: Vec<(u64, String)>,
}

impl Viewer {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let req = ClientRequestBuilder::new(format!("ws://{addr}/").parse().unwrap())
            .with_sub_protocol("foxglove.sdk.v1");
        let (ws, response) = tungstenite::client::client(req, stream)
            .unwrap_or_else(|e| panic!("handshake with {addr}: {e}"));
        assert_eq!(
            response.headers()["sec-websocket-protocol"],
            "foxglove.sdk.v1"
        );
        Self {
            ws,
            channels: Vec::new(),
        }
    }

    /// The next message data frame's (subscription, payload), if one comes within
    /// the read timeout; an `advertise` read on the way is noted.
    fn next(&mut self) -> Option<(u32, Value)> {
        let m = match self.ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return None;
            }
            Err(e) => panic!("viewer: {e}"),
        };
        match m {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        assert_eq!(c["encoding"], "json", "{c}");
                        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
                        self.channels.push((
                            c["id"].as_u64().unwrap(),
                            c["topic"].as_str().unwrap().to_string(),
                        ));
                    }
                }
                None
            }
            // Message data: opcode 0x01, subscription id (u32 LE), log time
            // (u64 LE), payload.
            Message::Binary(b) if b.first() == Some(&0x01) => {
                assert!(b.len() > 13, "a message data frame of {} bytes", b.len());
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let payload = serde_json::from_slice(&b[13..])
                    .unwrap_or_else(|e| panic!("payload: {e}: {:?}", &b[13..]));
                Some((sub, payload))
            }
            _ => None,
        }
    }

    fn id_of(&self, topic: &str) -> Option<u64> {
        self.channels
            .iter()
            .find(|(_, t)| t == topic)
            .map(|(id, _)| *id)
    }

    fn subscribe(&mut self, subs: &[(u32, u64)]) {
        let subs: Vec<Value> = subs
            .iter()
            .map(|(id, ch)| json!({"id": id, "channelId": ch}))
            .collect();
        let msg = json!({"op": "subscribe", "subscriptions": subs}).to_string();
        self.ws.send(Message::text(msg)).unwrap();
    }
}

fn finite3(v: &Value) -> bool {
    v.as_array()
        .is_some_and(|a| a.len() == 3 && a.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)))
}

#[test]
fn a_viewer_sees_the_running_cell_over_the_foxglove_websocket_protocol() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("live");
    let cfg = cell_config(dir.path(), &name, "");
    let addr: SocketAddr = format!("127.0.0.1:{}", free_tcp_port()).parse().unwrap();
    let out = dir.path().join("out");
    let mut sup = Supervisor::start(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--mode",
            "realtime",
            "--controller",
            "mbilc",
            "--iterations",
            "5",
            "--out",
            out.to_str().unwrap(),
            "--live",
            &addr.to_string(),
        ],
    );
    // The logger says where it listens once it does.
    sup.wait_for(|t| t.contains(&format!("live view on ws://{addr}")));
    let mut v = Viewer::connect(addr);
    let topic = |t: &str| format!("/deltacell/{name}/{t}");
    let topics = ["state", "setpoint", "applied", "error", "iteration"].map(topic);
    let deadline = Instant::now() + Duration::from_secs(60);
    while topics.iter().any(|t| v.id_of(t).is_none()) {
        sup.still_running();
        assert!(Instant::now() < deadline, "advertised: {:?}", v.channels);
        v.next();
    }
    let id = |t: &str| v.id_of(&topic(t)).unwrap();
    let (state_id, error_id, iteration_id) = (id("state"), id("error"), id("iteration"));
    v.subscribe(&[(1, state_id), (2, error_id), (3, iteration_id)]);

    let (mut states, mut error, mut iteration) = (Vec::new(), None, None);
    while states.len() < 100 || error.is_none() || iteration.is_none() {
        sup.still_running();
        assert!(
            Instant::now() < deadline,
            "{} states, error {error:?}, iteration {iteration:?}; stderr:\n{}",
            states.len(),
            sup.text()
        );
        match v.next() {
            Some((1, s)) => states.push(s),
            Some((2, e)) => error = Some(e),
            Some((3, i)) => iteration = Some(i),
            Some((s, p)) => panic!("subscription {s}: {p}"),
            None => {}
        }
    }
    for s in &states {
        assert!(finite3(&s["q"]) && finite3(&s["qd"]), "{s}");
        assert!(s["t"].as_f64().is_some_and(f64::is_finite), "{s}");
    }
    // At 1 kHz every cycle is shown: the ones received follow each other.
    let cycles: Vec<u64> = states
        .iter()
        .map(|s| s["cycle"].as_u64().unwrap())
        .collect();
    assert!(cycles.windows(2).all(|w| w[1] > w[0]), "{cycles:?}");
    let e = error.unwrap();
    for f in ["e_x_mm", "e_y_mm", "e_z_mm"] {
        assert!(e[f].as_f64().is_some_and(f64::is_finite), "{e}");
    }
    assert!(finite3(&e["x"]) && finite3(&e["x_d"]), "{e}");
    let it = iteration.unwrap();
    assert_eq!(it["controller"], "mbilc");
    assert!(
        it["k"].as_u64().is_some_and(|k| (1..=5).contains(&k)),
        "{it}"
    );
    assert!(it["rmse_x_mm"].as_f64().is_some_and(f64::is_finite), "{it}");
    assert!(it["rmse_z_mm"].as_f64().is_some_and(f64::is_finite), "{it}");
    drop(v);

    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    // The recording is whole: every iteration, nothing lost.
    let s = summary(&out);
    assert_eq!(
        s["controllers"][0]["iterations"].as_array().unwrap().len(),
        5
    );
    let l = latency(&out);
    assert_eq!(
        l["runs"][0]["cycles_recorded"],
        l["runs"][0]["cycles_expected"]
    );
}

#[test]
fn live_on_an_address_in_use_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("livebusy");
    let cfg = cell_config(dir.path(), &name, "");
    let held = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = held.local_addr().unwrap().to_string();
    let out = dir.path().join("out");
    let o = run(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--iterations",
            "1",
            "--out",
            out.to_str().unwrap(),
            "--live",
            &addr,
        ],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with(&format!(
            "deltacell: error: --live {addr}: cannot listen there: "
        )),
        "{err}"
    );
    assert!(!err.contains("started"), "{err}");
    assert!(shm_files_of(&name).is_empty());
    assert!(!out.join("summary.json").exists());
}

#[test]
fn the_logger_s_own_bind_failing_is_a_setup_error_naming_the_address() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("livelog");
    let cfg = cell_config(dir.path(), &name, "");
    let held = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = held.local_addr().unwrap().to_string();
    let o = run(
        dir.path(),
        &[
            "logger",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().join("out").to_str().unwrap(),
            "--live",
            &addr,
        ],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(
        err.trim_end(),
        format!(
            "deltacell: error: logger: live view: cannot listen on {addr}: Address already in use (os error 98)"
        )
    );
    // A role started by hand leaves the cell's files to whoever starts it.
    deltacell_msgs::Cell::new(&name, 16)
        .remove_leftovers()
        .unwrap();
}

#[test]
fn live_without_an_address_means_the_default_one() {
    // With --attach the address is refused before anything (the logger was started
    // by hand), naming the one `--live` alone stands for.
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("livedef"), "");
    let o = run(
        dir.path(),
        &["run", cfg.to_str().unwrap(), "--live", "--attach"],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--live 127.0.0.1:8765 with --attach"), "{err}");
}
