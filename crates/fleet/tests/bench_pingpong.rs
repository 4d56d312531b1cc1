//! `deltacell-fleet bench-pong` and `bench-ping`, the two processes of
//! `deltacell bench`'s Zenoh rows, as the bench runs them: a pong on a free
//! loopback port, a ping through it, its one JSON line. Each test has its own
//! port and key, so they run in parallel.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Output, Stdio};
use std::time::{Duration, Instant};

use deltacell_telemetry::Quantiles;

const FLEET: &str = env!("CARGO_BIN_EXE_deltacell-fleet");

/// A loopback port nothing listens on (as the OS hands out).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn unique_key(test: &str) -> String {
    format!("test/bench/{test}/{}", std::process::id())
}

/// A running pong, killed and reaped when dropped.
struct Pong {
    child: Child,
    _stdout: BufReader<ChildStdout>,
}

impl Pong {
    /// Starts a pong and waits for its `ready` line.
    fn start(port: u16, key: &str, extra: &[&str]) -> Self {
        let mut child = Command::new(FLEET)
            .args(["bench-pong", "--listen", &format!("tcp/127.0.0.1:{port}")])
            .args(["--key", key])
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        assert_eq!(line, "ready\n", "the pong's first line");
        Self {
            child,
            _stdout: stdout,
        }
    }
}

impl Drop for Pong {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn ping(port: u16, key: &str, extra: &[&str]) -> Output {
    Command::new(FLEET)
        .args(["bench-ping", "--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--key", key, "--count", "200", "--size", "104"])
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

/// The ping's stdout: one JSON line of 200 ordered, positive percentiles.
fn quantiles_of(o: &Output) -> Quantiles {
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "ping failed: {:?}: {err}", o.status);
    assert_eq!(out.lines().count(), 1, "one line: {out:?}");
    let q: Quantiles = serde_json::from_str(out.trim_end()).unwrap();
    assert_eq!(q.count, 200, "{q:?}");
    assert!(
        0 < q.p50_ns && q.p50_ns <= q.p99_ns && q.p99_ns <= q.p999_ns && q.p999_ns <= q.max_ns,
        "{q:?}"
    );
    q
}

fn round_trips(test: &str, extra: &[&str]) -> Quantiles {
    let (port, key) = (free_port(), unique_key(test));
    let pong = Pong::start(port, &key, extra);
    let q = quantiles_of(&ping(port, &key, extra));
    drop(pong);
    q
}

#[test]
fn round_trips_over_tcp_give_one_json_line_of_percentiles() {
    let q = round_trips("tcp", &[]);
    // A loopback round trip is over a microsecond and well under a second.
    assert!(q.p50_ns > 1_000 && q.p50_ns < 1_000_000_000, "{q:?}");
}

#[test]
fn round_trips_through_shared_memory_give_one_json_line_of_percentiles() {
    // The ping refuses an echo that is not a shared-memory buffer.
    round_trips("shm", &["--shm"]);
}

#[test]
fn a_shared_memory_ping_refuses_a_pong_without_it() {
    let (port, key) = (free_port(), unique_key("shm-one-side"));
    let _pong = Pong::start(port, &key, &[]);
    let o = ping(port, &key, &["--shm"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("not in shared memory"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn a_pinned_pong_has_every_thread_on_its_cpu() {
    let (port, key) = (free_port(), unique_key("pinned"));
    let pong = Pong::start(port, &key, &["--cpu", "0"]);
    let tasks = format!("/proc/{}/task", pong.child.id());
    let mut threads = 0;
    for t in std::fs::read_dir(&tasks).unwrap() {
        let status = std::fs::read_to_string(t.unwrap().path().join("status")).unwrap();
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .to_string();
        assert_eq!(cpus, "0", "{status}");
        threads += 1;
    }
    // Zenoh's runtime threads are there, not only main.
    assert!(threads > 1, "{threads} threads");
    quantiles_of(&ping(port, &key, &["--cpu", "0"]));
}

#[test]
fn a_pong_ends_with_its_stdin() {
    let mut pong = Pong::start(free_port(), &unique_key("stdin-ends"), &[]);
    drop(pong.child.stdin.take());
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(s) = pong.child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the pong outlived its stdin");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
}

#[test]
fn a_ping_with_no_pong_fails_in_one_line_after_its_wait() {
    let start = Instant::now();
    let o = ping(free_port(), &unique_key("no-pong"), &[]);
    let took = start.elapsed();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no pong answered"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(o.stdout.is_empty());
    assert!(
        took >= Duration::from_secs(9) && took < Duration::from_secs(12),
        "{took:?}"
    );
}

#[test]
fn bad_settings_are_refused_in_one_line_before_any_session() {
    let port = free_port().to_string();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    for (args, needle) in [
        (
            vec![
                "bench-ping",
                "--connect",
                &endpoint,
                "--key",
                "k",
                "--count",
                "1",
                "--size",
                "4",
            ],
            "at least its 8-byte",
        ),
        (
            vec![
                "bench-ping",
                "--connect",
                &endpoint,
                "--key",
                "a/*",
                "--count",
                "1",
                "--size",
                "8",
            ],
            "without wildcards",
        ),
        (
            vec!["bench-pong", "--listen", "udp/127.0.0.1:1", "--key", "k"],
            "expected a Zenoh TCP endpoint",
        ),
    ] {
        let o = Command::new(FLEET)
            .args(&args)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}
