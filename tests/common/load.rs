//! A loaded machine for the tests: busy loops (`deltacell soak-hog`, nice 0, not
//! pinned) that die with the test process, as a user's other programs would run
//! beside the cell.

use std::process::{Child, Command, Stdio};

use super::exe;

/// Busy loops, killed and reaped when dropped.
pub struct Load(Vec<Child>);

impl Load {
    /// `n` busy loops.
    pub fn start(n: usize) -> Self {
        let parent = std::process::id().to_string();
        Self(
            (0..n)
                .map(|_| {
                    Command::new(exe())
                        .args(["soak-hog", "--parent", &parent])
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("a busy loop starts")
                })
                .collect(),
        )
    }

    /// One busy loop per core this process may use.
    pub fn per_core() -> Self {
        Self::start(std::thread::available_parallelism().map_or(2, |n| n.get()))
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
