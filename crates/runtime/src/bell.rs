//! The cell's wake-ups: one futex word per role in a small shared memory
//! segment, `/dev/shm/<prefix>bells`.
//!
//! iceoryx2's default event is a Unix datagram socket: every notification is a
//! `sendto`, every wait an `fcntl`, a `setsockopt` and a `recvfrom`, and its
//! timeout counts in jiffies. A bell is an event count: ringing adds one to the
//! role's word and calls `FUTEX_WAKE` only if the role sleeps on it; waiting is
//! one `FUTEX_WAIT` with a high-resolution timeout, skipped when the word moved
//! since the last wait. No ring is lost: a role that rang after the last wait
//! returned finds the word moved and does not sleep.

use std::ffi::CString;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use deltacell_msgs::{Cell, Role};
use nix::errno::Errno;

use crate::spec::role_index;

/// Slots in the segment: one per role, and spares for a bridge's helpers.
const SLOTS: usize = 8;

/// One role's bell, alone on its cache line.
#[repr(C, align(64))]
struct Slot {
    /// Rings so far (wraps).
    rung: AtomicU32,
    /// Waiters asleep on `rung` now.
    sleepers: AtomicU32,
}

const SEGMENT_BYTES: usize = SLOTS * std::mem::size_of::<Slot>();

/// The cell's bells, mapped into this process.
pub struct Bells {
    base: NonNull<Slot>,
}

// SAFETY: the mapping is shared memory of atomics only; it lives as long as the
// value, and every access goes through `&AtomicU32`.
#[allow(unsafe_code)]
unsafe impl Send for Bells {}
// SAFETY: as above.
#[allow(unsafe_code)]
unsafe impl Sync for Bells {}

impl std::fmt::Debug for Bells {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bells").finish_non_exhaustive()
    }
}

/// Why the bells could not be opened: the segment's name and the OS's answer.
#[derive(Debug, thiserror::Error)]
#[error("opening the cell's wake-up segment /dev/shm/{name}: {errno}")]
pub struct BellsError {
    /// The segment's name in `/dev/shm`.
    pub name: String,
    /// What the OS said.
    pub errno: Errno,
}

impl Bells {
    /// Opens the cell's segment, creating it (mode `0600`) if it is not there.
    ///
    /// # Errors
    /// `shm_open`, `ftruncate` or `mmap` refused (another user's segment, say).
    #[allow(unsafe_code)]
    pub fn open(cell: &Cell) -> Result<Self, BellsError> {
        let name = cell.bells_name();
        let fail = |errno| BellsError {
            name: name.clone(),
            errno,
        };
        let c_name = CString::new(format!("/{name}")).map_err(|_| fail(Errno::EINVAL))?;
        // SAFETY: a valid NUL-terminated name; the descriptor is closed below.
        let fd = unsafe {
            libc::shm_open(
                c_name.as_ptr(),
                libc::O_CREAT | libc::O_RDWR | libc::O_CLOEXEC,
                0o600,
            )
        };
        if fd < 0 {
            return Err(fail(Errno::last()));
        }
        let mapped = (|| {
            // SAFETY: `st` is written by fstat before it is read.
            let mut st: libc::stat = unsafe { std::mem::zeroed() };
            // SAFETY: a valid descriptor and a valid stat buffer.
            if unsafe { libc::fstat(fd, &mut st) } != 0 {
                return Err(Errno::last());
            }
            // Whoever comes first sizes it; new pages read as zero.
            if (st.st_size as usize) < SEGMENT_BYTES
                // SAFETY: a valid descriptor.
                && unsafe { libc::ftruncate(fd, SEGMENT_BYTES as libc::off_t) } != 0
            {
                return Err(Errno::last());
            }
            // SAFETY: a fresh shared mapping of the segment's first bytes.
            let p = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    SEGMENT_BYTES,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    fd,
                    0,
                )
            };
            if p == libc::MAP_FAILED {
                return Err(Errno::last());
            }
            Ok(p)
        })();
        // SAFETY: `fd` is ours; the mapping outlives it.
        unsafe { libc::close(fd) };
        let p = mapped.map_err(fail)?;
        Ok(Self {
            base: NonNull::new(p.cast::<Slot>()).ok_or_else(|| fail(Errno::EFAULT))?,
        })
    }

    #[allow(unsafe_code)]
    fn slot(&self, role: Role) -> &Slot {
        // SAFETY: `role_index` < 4 < SLOTS; the mapping is SEGMENT_BYTES long,
        // aligned to a page, and lives as long as `self`.
        unsafe { &*self.base.as_ptr().add(role_index(role)) }
    }

    /// Rings `role`'s bell: wakes it if it sleeps, and keeps it from falling
    /// asleep if it is about to. A syscall only when it sleeps.
    pub fn ring(&self, role: Role) {
        let s = self.slot(role);
        s.rung.fetch_add(1, Ordering::SeqCst);
        if s.sleepers.load(Ordering::SeqCst) != 0 {
            futex_wake(&s.rung);
        }
    }

    /// The rings of `role` so far: what a waiter last saw.
    #[must_use]
    pub fn rung(&self, role: Role) -> u32 {
        self.slot(role).rung.load(Ordering::SeqCst)
    }

    /// Sleeps until `role`'s bell rings after `seen` (at once if it already has)
    /// or `d` has passed, and returns the count to wait from next.
    pub fn wait(&self, role: Role, seen: u32, d: Duration) -> u32 {
        let s = self.slot(role);
        let now = s.rung.load(Ordering::SeqCst);
        if now != seen {
            return now;
        }
        s.sleepers.fetch_add(1, Ordering::SeqCst);
        futex_wait(&s.rung, seen, d);
        s.sleepers.fetch_sub(1, Ordering::SeqCst);
        s.rung.load(Ordering::SeqCst)
    }
}

impl Drop for Bells {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`, unmapped once.
        unsafe { libc::munmap(self.base.as_ptr().cast(), SEGMENT_BYTES) };
    }
}

#[allow(unsafe_code)]
fn futex_wake(word: &AtomicU32) {
    // SAFETY: a shared (not private) futex on a live, aligned u32.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            i32::MAX,
            std::ptr::null::<libc::timespec>(),
        );
    }
}

#[allow(unsafe_code)]
fn futex_wait(word: &AtomicU32, expected: u32, d: Duration) {
    let ts = libc::timespec {
        tv_sec: d.as_secs() as libc::time_t,
        tv_nsec: libc::c_long::from(d.subsec_nanos() as i32),
    };
    // SAFETY: a live, aligned u32 and a valid relative timeout (CLOCK_MONOTONIC).
    // EAGAIN (the word moved), EINTR and ETIMEDOUT all end the wait; the caller
    // looks again.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn cell(tag: &str) -> Cell {
        Cell::with_ipc_dir(&format!("bell-{tag}-{}", std::process::id()), 16, None)
    }

    #[test]
    fn a_ring_before_the_wait_is_not_lost_and_a_quiet_bell_times_out() {
        let c = cell("lost");
        let bells = Bells::open(&c).unwrap();
        let seen = bells.rung(Role::Plant);
        // Nobody rings: the wait lasts its timeout, to the timer's precision.
        let t = Instant::now();
        assert_eq!(
            bells.wait(Role::Plant, seen, Duration::from_millis(3)),
            seen
        );
        let waited = t.elapsed();
        assert!(waited >= Duration::from_millis(3), "{waited:?}");
        // A ring between two waits: the next wait returns at once.
        bells.ring(Role::Plant);
        let t = Instant::now();
        let next = bells.wait(Role::Plant, seen, Duration::from_secs(5));
        assert_eq!(next, seen.wrapping_add(1));
        assert!(t.elapsed() < Duration::from_secs(5));
        // Another role's ring does not wake this one.
        bells.ring(Role::Logger);
        assert_eq!(
            bells.wait(Role::Plant, next, Duration::from_millis(1)),
            next
        );
        c.remove_bells().unwrap();
    }

    #[test]
    fn one_ring_wakes_a_sleeper_of_another_mapping() {
        let c = cell("wake");
        let a = Bells::open(&c).unwrap();
        let b = Bells::open(&c).unwrap();
        let seen = a.rung(Role::Controller);
        std::thread::scope(|s| {
            let sleeper = s.spawn(|| {
                let t = Instant::now();
                let next = a.wait(Role::Controller, seen, Duration::from_secs(10));
                (next, t.elapsed())
            });
            // Asleep by then (or about to be: the ring is kept either way).
            std::thread::sleep(Duration::from_millis(50));
            b.ring(Role::Controller);
            let (next, took) = sleeper.join().unwrap();
            assert_eq!(next, seen.wrapping_add(1));
            // Lost, the wait would have lasted its 10 s.
            assert!(took < Duration::from_secs(5), "{took:?}");
        });
        c.remove_bells().unwrap();
        assert!(!std::path::Path::new(&format!("/dev/shm/{}", c.bells_name())).exists());
    }
}
