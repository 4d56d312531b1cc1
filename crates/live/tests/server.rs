//! The live view against a real WebSocket client: the handshake's subprotocol, the
//! channels advertised, message data after a subscribe, the tracking error, a bind
//! error that names the address, and the logger's side of it: a hand-off that
//! allocates nothing and never waits.

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use deltacell_live::{Live, LiveError};
use deltacell_model::{Delta, DeltaParams};
use deltacell_msgs::{Applied, PlantState, Setpoint, Stamp};
use nalgebra::Vector3;
use serde_json::{Value, json};
use tungstenite::client::ClientRequestBuilder;
use tungstenite::{Message, WebSocket};

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// A joined cycle `n` of iteration 1, the platform near the workspace centre.
fn cycle(n: u64) -> (PlantState, Setpoint, Applied) {
    let stamp = Stamp {
        cycle: n,
        seq: n,
        time_ns: 1_000_000 * (n + 1),
        iteration: 1,
        sample: n as u32,
        ..Stamp::default()
    };
    let x_d = [0.05, 0.0, -0.37];
    let q_d: [f64; 3] = Delta::new(DeltaParams::default())
        .igm(&Vector3::from(x_d))
        .expect("a reachable reference")
        .into();
    let q = [q_d[0] + 0.01, q_d[1] - 0.005, q_d[2]];
    (
        PlantState {
            stamp,
            t: n as f64 * 1e-3,
            q,
            qd: [0.1, 0.2, 0.3],
            ..PlantState::default()
        },
        Setpoint {
            stamp,
            t: n as f64 * 1e-3,
            q: q_d,
            x: x_d,
            ..Setpoint::default()
        },
        Applied {
            stamp,
            tau: [1.0, -2.0, 3.0],
            ..Applied::default()
        },
    )
}

/// A viewer as Foxglove is one, with a read timeout.
struct Viewer {
    ws: WebSocket<TcpStream>,
    /// Advertised channels: (id, topic).
    channels: Vec<(u64, String)>,
}

impl Viewer {
    fn connect(addr: SocketAddr, subprotocols: &[&str]) -> Result<Self, tungstenite::Error> {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let mut req = ClientRequestBuilder::new(format!("ws://{addr}/").parse().unwrap());
        for p in subprotocols {
            req = req.with_sub_protocol(*p);
        }
        let (ws, response) = tungstenite::client::client(req, stream).map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => e,
            tungstenite::HandshakeError::Interrupted(_) => panic!("handshake timed out"),
        })?;
        assert_eq!(
            response.headers()["sec-websocket-protocol"],
            "foxglove.sdk.v1"
        );
        Ok(Self {
            ws,
            channels: Vec::new(),
        })
    }

    /// The next message, or None after the read timeout.
    fn read(&mut self) -> Option<Message> {
        match self.ws.read() {
            Ok(m) => Some(m),
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                None
            }
            Err(e) => panic!("viewer: {e}"),
        }
    }

    /// Handles a text message (advertise); returns a message data frame's
    /// (subscription, log time, payload).
    fn data(&mut self, m: Message) -> Option<(u32, u64, Value)> {
        match m {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        assert_eq!(c["encoding"], "json");
                        assert_eq!(c["schemaEncoding"], "jsonschema");
                        let schema: Value =
                            serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
                        assert_eq!(schema["type"], "object");
                        self.channels.push((
                            c["id"].as_u64().unwrap(),
                            c["topic"].as_str().unwrap().to_string(),
                        ));
                    }
                }
                None
            }
            Message::Binary(b) if b.first() == Some(&0x01) => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let ts = u64::from_le_bytes(b[5..13].try_into().unwrap());
                Some((sub, ts, serde_json::from_slice(&b[13..]).unwrap()))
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

#[test]
fn a_viewer_gets_the_channels_and_the_cycles_it_subscribed_to() {
    let live = Live::start_with(loopback(), "cellA", DeltaParams::default(), 0, 1024).unwrap();
    // Offering the old subprotocol name too, as a Lichtblick that knows both does.
    let mut v =
        Viewer::connect(live.addr(), &["foxglove.websocket.v1", "foxglove.sdk.v1"]).unwrap();
    let topics = ["state", "setpoint", "applied", "error", "iteration"]
        .map(|t| format!("/deltacell/cellA/{t}"));
    let deadline = Instant::now() + Duration::from_secs(20);
    while topics.iter().any(|t| v.id_of(t).is_none()) {
        assert!(Instant::now() < deadline, "advertised: {:?}", v.channels);
        if let Some(m) = v.read() {
            v.data(m);
        }
    }
    assert_eq!(v.channels.len(), 5, "{:?}", v.channels);
    let id = |t: &str| v.id_of(&format!("/deltacell/cellA/{t}")).unwrap();
    let subs = [
        (1, id("state")),
        (2, id("error")),
        (3, id("iteration")),
        (4, id("applied")),
    ];
    v.subscribe(&subs);

    let (mut state, mut error, mut iteration, mut applied) = (None, None, None, None);
    let mut n = 0;
    while state.is_none() || error.is_none() || iteration.is_none() || applied.is_none() {
        assert!(
            Instant::now() < deadline,
            "no data: {state:?} {error:?} {iteration:?}"
        );
        let (st, sp, ap) = cycle(n);
        live.cycle(&st, &sp, &ap);
        live.iteration(0, "mbilc", 1, 0.25, 0.5);
        n += 1;
        while let Some(m) = v.read() {
            if let Some((sub, ts, payload)) = v.data(m) {
                assert!(
                    ts > 1_600_000_000_000_000_000,
                    "log time {ts} ns since the epoch"
                );
                let slot = match sub {
                    1 => &mut state,
                    2 => &mut error,
                    3 => &mut iteration,
                    4 => &mut applied,
                    s => panic!("subscription {s}"),
                };
                slot.get_or_insert(payload);
            }
        }
    }
    let state = state.unwrap();
    let k = state["cycle"].as_u64().unwrap();
    let (st, sp, _) = cycle(k);
    assert_eq!(state["q"], json!(st.q));
    assert_eq!(state["qd"], json!(st.qd));
    assert_eq!(state["k"], 1);
    assert_eq!(state["skipped"], false);
    // The tracking error: DGM of the measured joints minus the reference, in mm.
    let error = error.unwrap();
    let (_, sp_e, _) = cycle(error["cycle"].as_u64().unwrap());
    assert_eq!(sp_e.x, sp.x);
    let x = Delta::new(DeltaParams::default())
        .dgm(&Vector3::from(st.q))
        .unwrap();
    let e = (x - Vector3::from(sp.x)) * 1e3;
    for (field, want) in [("e_x_mm", e.x), ("e_y_mm", e.y), ("e_z_mm", e.z)] {
        let got = error[field].as_f64().unwrap();
        assert!((got - want).abs() < 1e-9, "{field}: {got} vs {want}");
    }
    assert!(
        e.x.abs() > 0.1 || e.z.abs() > 0.1,
        "the test's error is not zero"
    );
    assert_eq!(applied.unwrap()["tau"], json!([1.0, -2.0, 3.0]));
    let it = iteration.unwrap();
    assert_eq!(it["controller"], "mbilc");
    assert_eq!(
        (it["rmse_x_mm"].as_f64(), it["rmse_z_mm"].as_f64()),
        (Some(0.25), Some(0.5))
    );
    assert_eq!(live.counts().1, 0, "nothing dropped");
}

#[test]
fn the_old_subprotocol_name_alone_is_refused_by_the_server() {
    // foxglove 0.30 negotiates foxglove.sdk.v1(.1) only: a viewer that offers only
    // foxglove.websocket.v1 (a Lichtblick before its sdk.v1 support) gets HTTP 400.
    let live = Live::start(loopback(), "cellB", DeltaParams::default()).unwrap();
    match Viewer::connect(live.addr(), &["foxglove.websocket.v1"]) {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status(), 400),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("connected"),
    }
}

#[test]
fn an_address_in_use_is_a_bind_error_naming_it() {
    let held = TcpListener::bind(loopback()).unwrap();
    let addr = held.local_addr().unwrap();
    let e = Live::start(addr, "cellC", DeltaParams::default()).unwrap_err();
    assert!(
        matches!(e, LiveError::Bind { addr: a, .. } if a == addr),
        "{e:?}"
    );
    let line = e.to_string();
    assert!(
        line.starts_with(&format!("live view: cannot listen on {addr}: ")),
        "{line}"
    );
    assert!(!line.contains('\n'));
}

#[test]
fn handing_off_allocates_nothing_and_never_waits() {
    // A small queue: a tight loop outruns the display thread, which drains every
    // millisecond; the hand-off drops rather than waits.
    let live =
        Live::start_with(loopback(), "cellD", DeltaParams::default(), 1_000_000, 64).unwrap();
    let samples: Vec<_> = (0..100_000).map(cycle).collect();
    let t = Instant::now();
    let ((), allocations) = counting_alloc::counted(|| {
        for (st, sp, ap) in &samples {
            live.cycle(st, sp, ap);
        }
    });
    let took = t.elapsed();
    assert_eq!(allocations, 0);
    let (offered, dropped) = live.counts();
    assert_eq!(offered, 100_000);
    assert!(dropped > 0, "the queue never filled ({took:?})");
    assert!(
        took < Duration::from_secs(2),
        "{took:?} for 100 000 hand-offs"
    );
}
