//! The bench ping's payloads: each a fresh buffer of the asked size whose first 8
//! bytes are its round trip's sequence number (u64, little-endian), from the heap
//! or, for the shared-memory rows, from a POSIX shared-memory provider of Zenoh's
//! (so that Zenoh passes a reference to the buffer, not its bytes).

use zenoh::Wait as _;
use zenoh::bytes::ZBytes;
use zenoh::shm::{GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder};

use crate::FleetError;

/// The sequence number's bytes at the head of each payload.
pub const SEQ_BYTES: usize = 8;

/// Buffers the provider's pool holds: many round trips' worth, though only the
/// one in flight is in use (a buffer is collected once both sides dropped it).
const SHM_BUFFERS: usize = 32;

/// Where the payloads come from.
pub enum Payloads {
    /// The heap: Zenoh copies the bytes onto the link.
    Heap {
        /// The payload size (bytes).
        size: usize,
    },
    /// A shared-memory provider's pool (POSIX shared memory).
    Shm {
        /// The provider.
        provider: ShmProvider<PosixShmProviderBackend>,
        /// The payload size (bytes).
        size: usize,
    },
}

impl Payloads {
    /// Payloads of `size` bytes, from shared memory if `shm`.
    ///
    /// # Errors
    /// The shared-memory pool cannot be created (no `/dev/shm`, too large).
    pub fn new(size: usize, shm: bool) -> Result<Self, FleetError> {
        if !shm {
            return Ok(Self::Heap { size });
        }
        let provider = ShmProviderBuilder::default_backend(size.max(64) * SHM_BUFFERS)
            .wait()
            .map_err(|e| FleetError::zenoh("shared-memory provider", e))?;
        Ok(Self::Shm { provider, size })
    }

    /// The next payload, carrying `seq`.
    ///
    /// # Errors
    /// A shared-memory buffer that cannot be allocated.
    pub fn next(&mut self, seq: u64) -> Result<ZBytes, FleetError> {
        match self {
            Self::Heap { size } => {
                let mut v = vec![0u8; *size];
                v[..SEQ_BYTES].copy_from_slice(&seq.to_le_bytes());
                Ok(v.into())
            }
            Self::Shm { provider, size } => {
                let mut buf = provider
                    .alloc(*size)
                    .with_policy::<GarbageCollect>()
                    .wait()
                    .map_err(|e| {
                        FleetError::Input(format!("shared-memory buffer of round trip {seq}: {e}"))
                    })?;
                buf[..SEQ_BYTES].copy_from_slice(&seq.to_le_bytes());
                Ok(buf.into())
            }
        }
    }

    /// Whether a received payload is a shared-memory buffer (not a copy).
    #[must_use]
    pub fn in_shared_memory(payload: &ZBytes) -> bool {
        payload.as_shm().is_some()
    }
}
