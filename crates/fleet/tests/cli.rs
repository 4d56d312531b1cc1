//! `deltacell-fleet`'s own command line: bad input is one line and exit 2, before
//! any session opens. (The fleet with running cells: the workspace's
//! `tests/fleet.rs`.)

use std::process::Command;

fn fleet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_deltacell-fleet"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_bad_endpoint_or_cell_is_refused_in_one_line() {
    for (args, needle) in [
        (
            vec!["--connect", "udp/1.2.3.4:5", "--seconds", "0"],
            "expected a Zenoh TCP endpoint",
        ),
        (
            vec!["stop", "nocell", "--connect", "tcp/127.0.0.1:1"],
            "expected <site>/<cell>",
        ),
        (
            vec!["summary", "a/b*", "--connect", "tcp/127.0.0.1:1"],
            "expected <site>/<cell>",
        ),
    ] {
        let o = fleet(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

#[test]
fn asking_where_no_node_listens_fails_and_says_so() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let o = fleet(&[
        "summary",
        "l/c",
        "--connect",
        &format!("tcp/127.0.0.1:{port}"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("deltacell fleet: error: zenoh session"),
        "{err}"
    );
}
