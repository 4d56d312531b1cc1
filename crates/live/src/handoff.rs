//! The one thing the logger's loop does for the live view: a bounded, non-blocking
//! hand-off that drops (and counts) rather than waits.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

/// The sending side: `offer` is a `try_send` into a queue allocated up front.
#[derive(Debug)]
pub(crate) struct Handoff<T> {
    tx: SyncSender<T>,
    offered: AtomicU64,
    dropped: Arc<AtomicU64>,
}

/// A hand-off of `capacity` items and its receiving side.
pub(crate) fn bounded<T>(capacity: usize) -> (Handoff<T>, Receiver<T>) {
    let (tx, rx) = sync_channel(capacity);
    let h = Handoff {
        tx,
        offered: AtomicU64::new(0),
        dropped: Arc::new(AtomicU64::new(0)),
    };
    (h, rx)
}

impl<T> Handoff<T> {
    /// Queues `item` if there is room; else drops it and counts it. Returns whether
    /// it was queued. Never blocks: a full queue, or a receiver gone, is a drop.
    pub(crate) fn offer(&self, item: T) -> bool {
        self.offered.fetch_add(1, Ordering::Relaxed);
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(_) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub(crate) fn offered(&self) -> u64 {
        self.offered.load(Ordering::Relaxed)
    }

    pub(crate) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The drop count, for the receiving side to report.
    pub(crate) fn dropped_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.dropped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_waiting() {
        let (h, rx) = bounded::<u64>(4);
        let t = std::time::Instant::now();
        let queued = (0..1000).filter(|&i| h.offer(i)).count();
        assert!(t.elapsed() < std::time::Duration::from_millis(100));
        assert_eq!(queued, 4);
        assert_eq!((h.offered(), h.dropped()), (1000, 996));
        // What was queued is the oldest, in order.
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3]);
        // Room again.
        assert!(h.offer(7));
        drop(rx);
        // The receiver gone: a drop, not an error or a wait.
        assert!(!h.offer(8));
        assert_eq!(h.dropped(), 997);
    }
}
