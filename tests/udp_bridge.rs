//! The reference hardware bridge end to end: the real binary as the cell's plant
//! (`deltacell bridge-udp`) and as the drive (`deltacell drive-emulator`) over a
//! loopback UDP wire, from the shipped `configs/case1-udp.toml` on ports of each
//! test's own. Every wire fault is provoked on purpose and its count checked.

mod common;

use std::net::UdpSocket;
use std::path::Path;
use std::time::Duration;

use common::cell::{start_run, unique, wait_first_iteration};
use common::udp::{Emulator, Spoiler, free_port, udp_config};
use common::{latency, run, run_config, run_in, stderr};
use deltacell_udp_drive::frame::status;
use deltacell_udp_drive::frame::{COMMAND_LEN, CommandFrame, STATE_LEN, StateFrame, control};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// Realtime cells pin SCHED_FIFO roles that spin on both cores: two at once
/// would starve each other's drive. One at a time.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Sum of a `device` counter over the runs of a latency.json.
fn device_sum(l: &serde_json::Value, key: &str) -> u64 {
    l["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["device"][key].as_u64().unwrap())
        .sum()
}

/// The number after `label` in the emulator's closing line ("…, 12 corrupted, …").
fn emulator_count(text: &str, label: &str) -> u64 {
    let line = text
        .lines()
        .find(|l| l.contains("drive-emulator: stopped:"))
        .unwrap_or_else(|| panic!("no closing line of the emulator in:\n{text}"));
    line.split(", ")
        .find(|part| part.ends_with(label))
        .and_then(|part| part.rsplit(':').next())
        .and_then(|part| part.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `{label}` in {line:?}"))
}

fn run_lockstep(dir: &Path, cfg: &Path) -> (std::process::Output, std::path::PathBuf) {
    run_config(dir, "run", cfg, 3, "run")
}

fn assert_same_as_sim(dir: &Path, cfg: &Path, ro: &Path) {
    common::assert_same_as_sim(dir, cfg, 3, ro);
}

#[test]
fn lockstep_over_the_wire_is_bit_identical_to_sim() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("udp_bits"), port, Some((port, &[])), "");
    let (r, ro) = run_lockstep(dir.path(), &cfg);
    let text = stderr(&r);
    assert!(r.status.success(), "{text}");
    assert!(text.contains("started drive (pid"), "{text}");
    assert_same_as_sim(dir.path(), &cfg, &ro);
    // Every cycle crossed the wire, once, and nothing was spoilt.
    let l = latency(&ro);
    for run in l["runs"].as_array().unwrap() {
        assert_eq!(run["device"]["round_trip"]["count"], 3 * 800);
        for key in [
            "answers_lost",
            "crc_failures",
            "malformed",
            "wrong_cycle",
            "stale",
            "retransmits",
        ] {
            assert_eq!(run["device"][key], 0, "{key}");
        }
    }
    assert_eq!(emulator_count(&text, "cycles"), 3 * 3 * 800);
}

#[test]
fn lockstep_resends_what_the_wire_drops_or_spoils_and_stays_exact() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let flags = ["--drop-every", "97", "--corrupt-every", "89"];
    let cfg = udp_config(
        dir.path(),
        &unique("udp_lossy"),
        port,
        Some((port, &flags)),
        "",
    );
    let (r, ro) = run_lockstep(dir.path(), &cfg);
    let text = stderr(&r);
    assert!(r.status.success(), "{text}");
    assert_same_as_sim(dir.path(), &cfg, &ro);
    let l = latency(&ro);
    let (dropped, corrupted) = (
        emulator_count(&text, "answers dropped"),
        emulator_count(&text, "corrupted"),
    );
    assert!(dropped > 0 && corrupted > 0, "{text}");
    assert_eq!(device_sum(&l, "crc_failures"), corrupted);
    // Each spoilt answer was asked for again, and answered again unchanged.
    // (A slow answer on a loaded machine is asked for again too.)
    let resent = device_sum(&l, "retransmits");
    assert!(
        resent >= dropped + corrupted,
        "{resent} < {dropped} + {corrupted}"
    );
    assert_eq!(emulator_count(&text, "resends"), resent);
    assert_eq!(device_sum(&l, "answers_lost"), 0);
}

#[test]
fn frames_of_the_wrong_cycle_size_version_or_sequence_are_ignored_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let (outer, inner) = (free_port(), free_port());
    let cfg = udp_config(dir.path(), &unique("udp_mitm"), outer, None, "");
    let emu = Emulator::start(&cfg, inner, &[]);
    let spoiler = Spoiler::start(outer, inner, 50);
    let (r, ro) = run_lockstep(dir.path(), &cfg);
    assert!(r.status.success(), "{}", stderr(&r));
    drop(emu);
    let injected = &spoiler.injected;
    let l = latency(&ro);
    let n = |a: &std::sync::atomic::AtomicU64| a.load(std::sync::atomic::Ordering::Relaxed);
    assert!(n(&injected.wrong_cycle) > 0);
    // A resend (an answer slower than 10 ms on a loaded machine) is answered
    // twice: the second answer is a late one (a wrong cycle), unless it comes
    // after the bridge stopped listening (a resend of the run's last exchanges;
    // seen once: 145 of 146 with the host stalling a vCPU for 100 ms). If the
    // spoiler picked such a late answer, its stale copy is a copy of an ignored
    // frame, so a wrong cycle too: at most one per resend moves from stale to
    // wrong (seen: 152 wrong for 144 spoilt and 7 resent).
    let wrong = device_sum(&l, "wrong_cycle");
    let stale = device_sum(&l, "stale");
    let (spoilt, copied, resent) = (
        n(&injected.wrong_cycle),
        n(&injected.stale),
        device_sum(&l, "retransmits"),
    );
    assert!(
        stale <= copied && stale + resent >= copied,
        "{stale} stale frames counted, {copied} injected, {resent} resent"
    );
    assert!(
        (spoilt + copied..=spoilt + copied + resent).contains(&(wrong + stale)),
        "{wrong} wrong-cycle and {stale} stale frames counted, {spoilt} and {copied} injected, {resent} resent"
    );
    assert_eq!(device_sum(&l, "malformed"), n(&injected.malformed));
    assert_eq!(device_sum(&l, "crc_failures"), 0);
    assert_same_as_sim(dir.path(), &cfg, &ro);
}

#[test]
fn realtime_over_the_wire_holds_the_command_for_each_lost_answer() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let flags = ["--drop-every", "50", "--corrupt-every", "70"];
    let cfg = udp_config(
        dir.path(),
        &unique("udp_rt"),
        port,
        Some((port, &flags)),
        "",
    );
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 3);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let text = sup.text();
    let l = latency(&out);
    let (dropped, corrupted) = (
        emulator_count(&text, "answers dropped"),
        emulator_count(&text, "corrupted"),
    );
    assert!(dropped > 0 && corrupted > 0, "{text}");
    // In realtime a frame has one chance: every spoilt answer is a lost one
    // (a late answer of a stalled machine is one more), none is sent again.
    let lost = device_sum(&l, "answers_lost");
    assert!(
        lost >= dropped + corrupted,
        "{lost} < {dropped} + {corrupted}"
    );
    assert_eq!(device_sum(&l, "retransmits"), 0);
    let crc = device_sum(&l, "crc_failures");
    assert!(
        crc <= corrupted && crc + 3 >= corrupted,
        "{crc} vs {corrupted}"
    );
    // The cycle after each loss had no state: published as such, no command.
    let iterations = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let header: Vec<&str> = iterations.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "skipped").unwrap();
    let skipped: u64 = iterations
        .lines()
        .skip(1)
        .map(|row| row.split(',').nth(col).unwrap().parse::<u64>().unwrap())
        .sum();
    // (A loss at the last sample of an iteration is followed by a home, whose
    // state is known: at most one per iteration of the 3 runs.)
    assert!(
        skipped + 3 * 3 >= lost,
        "{skipped} skipped samples for {lost} lost answers"
    );
    for run in l["runs"].as_array().unwrap() {
        assert_eq!(run["cycles_recorded"], 3 * 800);
        assert!(run["device"]["round_trip"]["count"].as_u64().unwrap() > 0);
    }
}

#[test]
fn answers_lost_past_hold_cycles_stop_the_cell_naming_the_drive() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let flags = ["--drop-every", "1"];
    let cfg = udp_config(
        dir.path(),
        &unique("udp_hold"),
        port,
        Some((port, &flags)),
        "[timing]\nhold_cycles = 5\n",
    );
    let (mut sup, _out) = start_run(dir.path(), &cfg, true, 3);
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    assert!(
        text.contains("plant (pid")
            && text.contains("safe stop")
            && text.contains(&format!("drive 127.0.0.1:{port}: 6 answers lost in a row"))
            && text.contains("hold_cycles = 5"),
        "{text}"
    );
}

#[test]
fn a_killed_drive_is_lost_within_the_bridges_limit_and_stops_the_cell() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("udp_kill"), port, None, "");
    let emu = Emulator::start(&cfg, port, &[]);
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 30);
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(emu.child.id() as i32), Signal::SIGKILL).unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    assert!(
        text.contains("plant (pid")
            && text.contains("safe stop")
            && text.contains(&format!(
                "drive 127.0.0.1:{port}: drive lost: no valid answer for"
            ))
            && text.contains("(limit 20.0 ms)"),
        "{text}"
    );
}

#[test]
fn a_killed_auxiliary_drive_is_a_fault_of_the_cell() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("udp_aux"), port, Some((port, &[])), "");
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 30);
    let drive = sup.pid_of("drive");
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(drive as i32), Signal::SIGKILL).unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    // Whoever notices first names it: the supervisor (the child died) or the
    // bridge (its answers stopped).
    assert!(
        text.contains(&format!("drive (pid {drive}) was killed by signal 9"))
            || text.contains("drive lost"),
        "{text}"
    );
}

/// A frame the test sends to an emulator, and its answer.
fn ask(sock: &UdpSocket, c: CommandFrame) -> StateFrame {
    sock.send(&c.encode()).unwrap();
    let mut buf = [0u8; STATE_LEN];
    let n = sock.recv(&mut buf).expect("an answer");
    StateFrame::decode(&buf[..n]).unwrap()
}

#[test]
fn the_emulators_watchdog_takes_the_torque_off_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("udp_wd"), port, None, "");
    let emu = Emulator::start(&cfg, port, &["--watchdog-ms", "30"]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    // Wait until it listens.
    let probe = CommandFrame {
        control: control::PROBE,
        ..CommandFrame::default()
    };
    let mut up = false;
    for _ in 0..100 {
        sock.send(&probe.encode()).unwrap();
        let mut buf = [0u8; STATE_LEN];
        if sock.recv(&mut buf).is_ok() {
            up = true;
            break;
        }
        // Refused (not bound yet) returns at once: give it time to start.
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(up, "the emulator never answered");
    let on = control::ENABLE; // realtime: no LOCKSTEP bit, the watchdog is armed
    let a = ask(
        &sock,
        CommandFrame {
            control: on | control::RESET,
            seq: 1,
            ..CommandFrame::default()
        },
    );
    assert_ne!(a.status & status::ENABLED, 0);
    let home = ask(
        &sock,
        CommandFrame {
            control: on | control::HOME,
            seq: 2,
            iteration: 1,
            ..CommandFrame::default()
        },
    );
    assert_eq!(home.cycle, 0);
    let step = ask(
        &sock,
        CommandFrame {
            control: on,
            seq: 3,
            cycle: 0,
            iteration: 1,
            torque: [0.1, 0.1, 0.1],
            ..CommandFrame::default()
        },
    );
    assert_eq!((step.cycle, step.status & status::FAULTS), (1, 0));
    assert_ne!(step.q, home.q, "one period moved the robot");
    // Silence longer than its watchdog, then the next command: refused.
    std::thread::sleep(Duration::from_millis(150));
    let after = ask(
        &sock,
        CommandFrame {
            control: on,
            seq: 4,
            cycle: 1,
            iteration: 1,
            torque: [0.1, 0.1, 0.1],
            ..CommandFrame::default()
        },
    );
    assert_ne!(
        after.status & status::WATCHDOG,
        0,
        "status {:#x}",
        after.status
    );
    assert_eq!(after.status & status::ENABLED, 0);
    assert_eq!(after.q, step.q, "torque off: nothing integrated");
    // A datagram that is no frame is ignored and counted.
    sock.send(&[0u8; COMMAND_LEN - 1]).unwrap();
    // A reset clears the fault.
    let again = ask(
        &sock,
        CommandFrame {
            control: on | control::RESET,
            seq: 5,
            ..CommandFrame::default()
        },
    );
    assert_eq!(again.status & status::FAULTS, 0);
    let text = emu.stop();
    assert!(text.contains("watchdog: no valid frame for"), "{text}");
    assert_eq!(emulator_count(&text, "watchdog trips"), 1);
    assert_eq!(emulator_count(&text, "invalid"), 1);
}

#[test]
fn bad_addresses_are_refused_with_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("udp_bad"), port, None, "");
    let c = cfg.to_str().unwrap();
    let limit = Duration::from_secs(60);
    // Malformed.
    let r = run_in(
        dir.path(),
        &["bridge-udp", "--drive", "localhost", "--config", c],
        limit,
    );
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("localhost"), "{}", stderr(&r));
    // Nobody answers there.
    let addr = format!("127.0.0.1:{port}");
    let r = run_in(
        dir.path(),
        &[
            "bridge-udp",
            "--drive",
            &addr,
            "--connect-timeout-ms",
            "300",
            "--config",
            c,
        ],
        limit,
    );
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    let e = stderr(&r);
    assert!(
        e.contains(&addr) && e.contains("no drive answers within 0.3 s"),
        "{e}"
    );
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // An address in use.
    let held = UdpSocket::bind(("127.0.0.1", port)).unwrap();
    let r = run_in(
        dir.path(),
        &["drive-emulator", "--listen", &addr, "--config", c],
        limit,
    );
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    let e = stderr(&r);
    assert!(e.contains(&addr) && e.contains("cannot listen"), "{e}");
    drop(held);
}

#[test]
fn a_bridge_of_a_few_dozen_lines_runs_the_cell() {
    // examples/minimal_bridge.rs: the kit's example, a test double of the device
    // that aborts if the library breaks a promise (gaps, unchecked torque).
    let example = common::exe()
        .parent()
        .unwrap()
        .join("examples")
        .join("minimal_bridge");
    assert!(example.exists(), "{} not built", example.display());
    let dir = tempfile::tempdir().unwrap();
    let extra = format!(
        "[process.plant]\ncommand = [{:?}]\n[process.controller]\ncommand = [{:?}, \"controller\", \"--inject\", \"nan@2000\"]\n",
        example.display().to_string(),
        common::exe().display().to_string()
    );
    let cfg = common::cell::cell_config(dir.path(), &unique("kit"), &extra);
    let out = dir.path().join("out");
    let r = run(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            "--iterations",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let text = stderr(&r);
    // The NaN of cycle 2000 is refused by the library, not by the device (the
    // double would have aborted): safe stop, exit 1, two iterations kept.
    assert_eq!(r.status.code(), Some(1), "{text}");
    assert!(
        text.contains("safe stop at cycle 2000")
            && text.contains("minimal bridge: non-finite torque command"),
        "{text}"
    );
    assert!(
        text.contains("minimal_bridge: run ended after 2000 exchanges"),
        "{text}"
    );
    assert!(!text.contains("panicked"), "{text}");
}
