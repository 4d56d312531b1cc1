//! The controller role's learning memory, written off its cycle: at an
//! iteration's end the role encodes the memory into a buffer reserved up front
//! (no allocation) and hands it to a writer thread, which writes it atomically
//! (temp file, fsync, rename) while the next iteration runs. The fsync (ms on a
//! loaded disk) never sits on a realtime command's path.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use deltacell_control::memory_file::{temp_path, write_atomic};
use deltacell_control::{AnyController, MemoryError, MemoryIdentity};

type Written = (Vec<u8>, Result<(), MemoryError>);

/// One controller run's memory file and its writer thread.
pub(crate) struct MemoryWriter {
    identity: MemoryIdentity,
    /// The buffer the next iteration's memory is encoded into.
    spare: Option<Vec<u8>>,
    to_writer: Option<SyncSender<Vec<u8>>>,
    written: Receiver<Written>,
    thread: Option<JoinHandle<()>>,
}

impl MemoryWriter {
    /// A writer of the memory learned on `identity` into `path`: two buffers of
    /// the file's size and the thread, made before the run's first cycle.
    ///
    /// # Errors
    /// The thread could not be started.
    pub(crate) fn start(identity: MemoryIdentity, path: &Path) -> std::io::Result<Self> {
        let names: usize = identity.path.iter().map(|(n, _)| n.len() + 9).sum();
        let size = 128 + identity.kind.len() + names + 96 * identity.samples as usize;
        let (to_writer, inbox) = sync_channel::<Vec<u8>>(1);
        let (done, written) = sync_channel::<Written>(2);
        let (path, temp): (PathBuf, PathBuf) = (path.to_path_buf(), temp_path(path));
        done.send((Vec::with_capacity(size), Ok(())))
            .expect("its receiver is here");
        let thread = std::thread::Builder::new()
            .name("memory-writer".into())
            .spawn(move || {
                for bytes in inbox {
                    let result = write_atomic(&path, &temp, &bytes);
                    if done.send((bytes, result)).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self {
            identity,
            spare: Some(Vec::with_capacity(size)),
            to_writer: Some(to_writer),
            written,
            thread: Some(thread),
        })
    }

    /// Hands `controller`'s memory at the end of iteration `k` to the writer.
    ///
    /// # Errors
    /// The previous write's failure (one line).
    pub(crate) fn keep(&mut self, controller: &AnyController, k: u32) -> Result<(), String> {
        let mut buffer = match self.spare.take() {
            Some(b) => b,
            // The other buffer comes back when its write is done: an iteration
            // (seconds) after it was handed over, a write takes milliseconds.
            None => self.take_written()?,
        };
        if !controller.encode_memory(&self.identity, k, &mut buffer) {
            self.spare = Some(buffer);
            return Ok(());
        }
        if let Some(tx) = &self.to_writer {
            tx.send(buffer)
                .map_err(|_| "the memory writer stopped".to_string())?;
        }
        // The buffer of the write before, if it is back already.
        if let Ok((b, result)) = self.written.try_recv() {
            self.spare = Some(b);
            result.map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn take_written(&mut self) -> Result<Vec<u8>, String> {
        let (b, result) = self
            .written
            .recv()
            .map_err(|_| "the memory writer stopped".to_string())?;
        result.map_err(|e| e.to_string())?;
        Ok(b)
    }

    /// Waits for every handed-over write: the file then holds the last
    /// iteration kept.
    ///
    /// # Errors
    /// A write's failure.
    pub(crate) fn finish(&mut self) -> Result<(), String> {
        self.to_writer = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        while let Ok((_, result)) = self.written.try_recv() {
            result.map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

impl Drop for MemoryWriter {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}
