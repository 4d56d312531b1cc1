//! The UDP bridge in tests: free ports, the shipped `case1-udp.toml` on them, a
//! drive emulator started by hand, and a man-in-the-middle that spoils the wire.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use deltacell_udp_drive::StateFrame;

use super::cell::cell_config_from;
use super::exe;

/// A loopback UDP port nobody holds now (the OS's pick; released at once).
pub fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn words(w: &[&str]) -> String {
    format!(
        "[{}]",
        w.iter()
            .map(|s| format!("{s:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// The shipped config's address of the drive.
const SHIPPED_ADDR: &str = "127.0.0.1:47401";

/// The shipped `[section.name] command` of case1-udp.toml, the drive's address
/// replaced by `addr`.
fn shipped_command(section: &str, name: &str, addr: &str) -> Vec<String> {
    let doc: toml::Table = std::fs::read_to_string(super::config("case1-udp.toml"))
        .unwrap()
        .parse()
        .unwrap();
    doc[section][name]["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap().replace(SHIPPED_ADDR, addr))
        .collect()
}

/// The shipped `case1-udp.toml` (hang timeout stretched for a loaded machine, as
/// every lockstep test does) with the bridge's `--drive` on `bridge_port`, the
/// shipped emulator on `drive_port` with `flags` added (no emulator if `None`:
/// the test starts its own), and `extra` TOML.
pub fn udp_config(
    dir: &Path,
    name: &str,
    bridge_port: u16,
    drive: Option<(u16, &[&str])>,
    extra: &str,
) -> PathBuf {
    let bridge = shipped_command("process", "plant", &format!("127.0.0.1:{bridge_port}"));
    let mut over = format!(
        "[process.plant]\ncommand = {}\n",
        words(&bridge.iter().map(String::as_str).collect::<Vec<_>>())
    );
    if let Some((port, flags)) = drive {
        let mut cmd = shipped_command("auxiliary", "drive", &format!("127.0.0.1:{port}"));
        cmd.extend(flags.iter().map(|f| f.to_string()));
        over.push_str(&format!(
            "[auxiliary.drive]\ncommand = {}\n",
            words(&cmd.iter().map(String::as_str).collect::<Vec<_>>())
        ));
    }
    let cfg = cell_config_from("case1-udp.toml", dir, name, &format!("{over}\n{extra}"));
    if drive.is_none() {
        // No auxiliary table at all: the drive is the test's.
        let text = std::fs::read_to_string(&cfg).unwrap();
        let mut doc: toml::Table = text.parse().unwrap();
        doc.remove("auxiliary");
        std::fs::write(&cfg, toml::to_string(&doc).unwrap()).unwrap();
    }
    cfg
}

/// A drive emulator of `cfg`'s robot on `port`, started by the test.
pub struct Emulator {
    pub child: Child,
}

impl Emulator {
    /// With the placement of the shipped config's drive (cpu 1 above the plant:
    /// a SCHED_OTHER drive is starved by the realtime roles' spinning).
    pub fn start(cfg: &Path, port: u16, flags: &[&str]) -> Self {
        let child = Command::new(exe())
            .args(["drive-emulator", "--listen", &format!("127.0.0.1:{port}")])
            .args(["--cpu", "1", "--priority", "81"])
            .args(flags)
            .arg("--config")
            .arg(cfg)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Self { child }
    }

    /// Stops it (SIGTERM) and returns its stderr.
    pub fn stop(mut self) -> String {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let out = std::mem::replace(&mut self.child, Command::new("true").spawn().unwrap())
            .wait_with_output()
            .unwrap();
        String::from_utf8_lossy(&out.stderr).into_owned()
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// What the man in the middle added to the drive's answers.
#[derive(Debug, Default)]
pub struct Injected {
    pub wrong_cycle: AtomicU64,
    pub stale: AtomicU64,
    pub malformed: AtomicU64,
}

/// A proxy between the bridge (on `listen`) and the drive (on `drive`) that, on
/// every `every`-th answer, sends before it the same frame for another cycle
/// (re-sealed: valid but of the wrong cycle), then a frame of the wrong size and one
/// of another version, and after it the answer again (a stale sequence).
pub struct Spoiler {
    stop: Arc<AtomicBool>,
    pub injected: Arc<Injected>,
    thread: Option<JoinHandle<()>>,
}

impl Spoiler {
    pub fn start(listen: u16, drive: u16, every: u64) -> Self {
        let outer = UdpSocket::bind(("127.0.0.1", listen)).unwrap();
        let inner = UdpSocket::bind("127.0.0.1:0").unwrap();
        inner.connect(("127.0.0.1", drive)).unwrap();
        outer.set_nonblocking(true).unwrap();
        inner.set_nonblocking(true).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let injected = Arc::new(Injected::default());
        let (s, inj) = (Arc::clone(&stop), Arc::clone(&injected));
        let thread = std::thread::spawn(move || {
            let mut bridge: Option<SocketAddr> = None;
            let mut buf = [0u8; 256];
            let mut answers = 0u64;
            while !s.load(Ordering::Relaxed) {
                let mut idle = true;
                if let Ok((n, from)) = outer.recv_from(&mut buf) {
                    bridge = Some(from);
                    let _ = inner.send(&buf[..n]);
                    idle = false;
                }
                if let (Ok(n), Some(to)) = (inner.recv(&mut buf), bridge) {
                    idle = false;
                    let answer = buf[..n].to_vec();
                    answers += 1;
                    // Only answers to a cycle's torque (not to a probe at connect,
                    // a reset or a home: cycles 0, 800, … of the 800-sample path),
                    // so that every spoilt frame falls within a run.
                    let spoil = answers.is_multiple_of(every)
                        && StateFrame::decode(&answer).is_ok_and(|f| f.cycle % 800 != 0);
                    if spoil {
                        let mut other = StateFrame::decode(&answer).unwrap();
                        other.cycle += 5;
                        let _ = outer.send_to(&other.encode(), to);
                        inj.wrong_cycle.fetch_add(1, Ordering::Relaxed);
                        let _ = outer.send_to(&answer[..n - 8], to);
                        let mut v = other.encode();
                        v[0] = 9;
                        deltacell_udp_drive::frame::seal(&mut v);
                        let _ = outer.send_to(&v, to);
                        inj.malformed.fetch_add(2, Ordering::Relaxed);
                    }
                    let _ = outer.send_to(&answer, to);
                    if spoil {
                        let _ = outer.send_to(&answer, to);
                        inj.stale.fetch_add(1, Ordering::Relaxed);
                    }
                }
                if idle {
                    std::thread::sleep(Duration::from_micros(20));
                }
            }
        });
        Self {
            stop,
            injected,
            thread: Some(thread),
        }
    }
}

impl Drop for Spoiler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
