//! The learning kept across restarts: a learning controller's memory (u_k, q̃_k,
//! q̃̇_k, z_k per sample) and the iteration k it ends at, in a file written
//! atomically (a temp file in the same folder, fsync, rename), with what the
//! memory was learned on (kind, period, samples, path) checked when it is loaded.
//!
//! The format (little-endian): magic `DCILCMEM`, version, k, the kind, the
//! period, the sample count, the samples recorded in iteration k, the path's
//! named parameters, a hash of the joint references, then every sample's 12
//! floats, and a CRC-32 of everything before it: a torn or foreign file is
//! refused, never half-read.

use std::fs::{self, File};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::learning::{LearningMemory, Slot};

const MAGIC: &[u8; 8] = b"DCILCMEM";
const VERSION: u32 = 1;

/// What a memory was learned on: it applies only where all of it is the same.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryIdentity {
    /// The controller's kind (`mbilc`, `pdilc`).
    pub kind: String,
    /// The control period h (s).
    pub period: f64,
    /// Samples per iteration.
    pub samples: u64,
    /// The path's parameters by their config key (e.g. `trajectory.end_m[0]`).
    pub path: Vec<(String, f64)>,
    /// A hash of the joint references of one iteration (the path through the
    /// robot's geometry).
    pub references: u64,
}

impl MemoryIdentity {
    /// The first difference between `self` (the file's) and `here`, in words.
    #[must_use]
    pub fn difference(&self, here: &Self) -> Option<String> {
        if self.kind != here.kind {
            return Some(format!(
                "controller kind is {} in the file, {} here",
                self.kind, here.kind
            ));
        }
        if self.period.to_bits() != here.period.to_bits() {
            return Some(format!(
                "cell.period_s is {} in the file, {} here",
                self.period, here.period
            ));
        }
        if self.samples != here.samples {
            return Some(format!(
                "samples per iteration: {} in the file, {} here",
                self.samples, here.samples
            ));
        }
        for (name, v) in &here.path {
            let theirs = self.path.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
            match theirs {
                Some(t) if t.to_bits() == v.to_bits() => {}
                Some(t) => return Some(format!("{name} is {t} in the file, {v} here")),
                None => return Some(format!("{name} is not in the file")),
            }
        }
        if self.path.len() != here.path.len() {
            return Some("the path's parameters differ".into());
        }
        (self.references != here.references)
            .then(|| "the joint references differ (the [robot] geometry)".into())
    }
}

/// FNV-1a over the bits of `values`: the joint references' hash.
#[must_use]
pub fn hash_values(values: impl IntoIterator<Item = f64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// A memory as stored: the identity, the iteration it ends at and the slots.
#[derive(Debug, Clone)]
pub struct StoredMemory {
    /// What it was learned on.
    pub identity: MemoryIdentity,
    /// The iteration it ends at: a run from it starts at k + 1.
    pub k: u32,
    /// Samples recorded in iteration k.
    pub(crate) recorded: usize,
    /// Every sample's (u, q̃, q̃̇, z).
    pub(crate) slots: Vec<Slot>,
}

/// Why a memory file could not be read or written.
#[derive(Debug, Error)]
pub enum MemoryError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// Not a memory file, of another version, or torn.
    #[error(
        "{path}: not a learning memory file of this version ({why}); delete it to start from zero"
    )]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: &'static str,
    },
    /// Learned on something else.
    #[error("{path}: learned on another path, period or samples: {what}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What differs.
        what: String,
    },
}

/// Appends `memory`'s file image (iteration `k`, learned on `identity`) to
/// `out`, cleared first. With `out`'s capacity reserved, it allocates nothing.
pub(crate) fn encode(
    identity: &MemoryIdentity,
    k: u32,
    memory: &LearningMemory,
    out: &mut Vec<u8>,
) {
    out.clear();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&k.to_le_bytes());
    put_str(out, &identity.kind);
    out.extend_from_slice(&identity.period.to_bits().to_le_bytes());
    out.extend_from_slice(&identity.samples.to_le_bytes());
    out.extend_from_slice(&(memory.recorded() as u64).to_le_bytes());
    out.extend_from_slice(&(identity.path.len() as u32).to_le_bytes());
    for (name, v) in &identity.path {
        put_str(out, name);
        out.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    out.extend_from_slice(&identity.references.to_le_bytes());
    out.extend_from_slice(&(memory.slots().len() as u64).to_le_bytes());
    for s in memory.slots() {
        for v in [s.u, s.e, s.ed, s.z] {
            for x in v.iter() {
                out.extend_from_slice(&x.to_bits().to_le_bytes());
            }
        }
    }
    let crc = crc32(out);
    out.extend_from_slice(&crc.to_le_bytes());
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    let len = u8::try_from(s.len()).unwrap_or(u8::MAX);
    out.push(len);
    out.extend_from_slice(&s.as_bytes()[..usize::from(len)]);
}

fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Reads the bytes of a memory file.
///
/// # Errors
/// [`MemoryError::Malformed`] for anything but a whole file of this version.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<StoredMemory, MemoryError> {
    let bad = |why| MemoryError::Malformed {
        path: path.to_path_buf(),
        why,
    };
    if bytes.len() < MAGIC.len() + 4 || &bytes[..MAGIC.len()] != MAGIC {
        return Err(bad("no DCILCMEM header"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    if crc32(body) != u32::from_le_bytes(tail.try_into().map_err(|_| bad("short"))?) {
        return Err(bad("checksum mismatch: torn or altered"));
    }
    let mut r = Reader {
        bytes: body,
        at: MAGIC.len(),
    };
    let short = || bad("truncated");
    if r.u32().ok_or_else(short)? != VERSION {
        return Err(bad("another format version"));
    }
    let k = r.u32().ok_or_else(short)?;
    let kind = r.string().ok_or_else(short)?;
    let period = f64::from_bits(r.u64().ok_or_else(short)?);
    let samples = r.u64().ok_or_else(short)?;
    let recorded = usize::try_from(r.u64().ok_or_else(short)?).map_err(|_| short())?;
    let n_path = r.u32().ok_or_else(short)?;
    let mut path_params = Vec::new();
    for _ in 0..n_path {
        let name = r.string().ok_or_else(short)?;
        path_params.push((name, f64::from_bits(r.u64().ok_or_else(short)?)));
    }
    let references = r.u64().ok_or_else(short)?;
    let n_slots = usize::try_from(r.u64().ok_or_else(short)?).map_err(|_| short())?;
    if n_slots.checked_mul(96) != Some(body.len() - r.at) || recorded > n_slots {
        return Err(bad("slot count does not match the file's length"));
    }
    let mut slots = Vec::with_capacity(n_slots);
    for _ in 0..n_slots {
        let mut v = || Vector3::new(r.f64(), r.f64(), r.f64());
        let (u, e, ed, z) = (v(), v(), v(), v());
        slots.push(Slot { u, e, ed, z });
    }
    Ok(StoredMemory {
        identity: MemoryIdentity {
            kind,
            period,
            samples,
            path: path_params,
            references,
        },
        k,
        recorded,
        slots,
    })
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.bytes.get(self.at..self.at + n)?;
        self.at += n;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    /// A float of the slots, whose length was checked.
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64().unwrap_or(0))
    }
    fn string(&mut self) -> Option<String> {
        let n = usize::from(*self.take(1)?.first()?);
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
}

/// Reads the memory file at `path` and checks it against `here`: `Ok(None)`
/// where there is no file (a first run).
///
/// # Errors
/// [`MemoryError`]: unreadable, malformed, or learned on something else.
pub fn load(path: &Path, here: &MemoryIdentity) -> Result<Option<StoredMemory>, MemoryError> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(MemoryError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let stored = decode(path, &bytes)?;
    if let Some(what) = stored.identity.difference(here) {
        return Err(MemoryError::Mismatch {
            path: path.to_path_buf(),
            what,
        });
    }
    Ok(Some(stored))
}

/// The temp file a write of `path` goes through: `.<name>.tmp` beside it (a
/// left-over one, from a crash mid-write, is never read and is overwritten).
#[must_use]
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "memory".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.tmp"))
}

/// Writes `bytes` to `path` atomically: into `temp` (same folder), fsync,
/// rename over `path`, fsync of the folder. A crash leaves the old file whole.
///
/// # Errors
/// [`MemoryError::Io`].
pub fn write_atomic(path: &Path, temp: &Path, bytes: &[u8]) -> Result<(), MemoryError> {
    let io = |source| MemoryError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = File::create(temp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    fs::rename(temp, path).map_err(io)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
        && let Ok(d) = File::open(dir)
    {
        // The rename itself made durable (best effort: not every filesystem
        // lets a folder be synced).
        let _ = d.sync_all();
    }
    Ok(())
}

/// Writes a learning controller's memory file at each iteration's end, through
/// one buffer reserved up front (encoding allocates nothing).
#[derive(Debug)]
pub struct MemoryKeeper {
    identity: MemoryIdentity,
    path: PathBuf,
    temp: PathBuf,
    buffer: Vec<u8>,
}

impl MemoryKeeper {
    /// A keeper of the memory learned on `identity`, in `path`.
    #[must_use]
    pub fn new(identity: MemoryIdentity, path: &Path) -> Self {
        let names: usize = identity.path.iter().map(|(n, _)| n.len() + 9).sum();
        let size = 128 + identity.kind.len() + names + 96 * identity.samples as usize;
        Self {
            identity,
            path: path.to_path_buf(),
            temp: temp_path(path),
            buffer: Vec::with_capacity(size),
        }
    }

    /// The file it writes.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `controller`'s memory at the end of iteration `k`, written atomically
    /// (nothing for a controller that does not learn).
    ///
    /// # Errors
    /// [`MemoryError::Io`].
    pub fn keep(&mut self, controller: &crate::AnyController, k: u32) -> Result<(), MemoryError> {
        if controller.encode_memory(&self.identity, k, &mut self.buffer) {
            write_atomic(&self.path, &self.temp, &self.buffer)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity() -> MemoryIdentity {
        MemoryIdentity {
            kind: "mbilc".into(),
            period: 1e-3,
            samples: 5,
            path: vec![("trajectory.end_m[0]".into(), 0.15)],
            references: 42,
        }
    }

    fn learned() -> LearningMemory {
        let mut m = LearningMemory::new(5);
        let l = Vector3::new(0.3, 0.2, 0.1);
        for k in 0..3 {
            m.begin_iteration();
            for i in 0..5 {
                let x = f64::from(k * 5 + i) * 0.1 + 1.0 / 3.0;
                let v = Vector3::new(x, -x, x * x);
                m.learn(i as usize, &l, &l, v, v * 2.0, v * 3.0, |_| v)
                    .unwrap();
            }
        }
        m
    }

    #[test]
    fn a_memory_round_trips_to_the_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mbilc.mem");
        let m = learned();
        let mut buf = Vec::new();
        encode(&identity(), 3, &m, &mut buf);
        write_atomic(&path, &temp_path(&path), &buf).unwrap();
        let stored = load(&path, &identity()).unwrap().unwrap();
        assert_eq!(stored.k, 3);
        assert_eq!(stored.recorded, 5);
        let bits = |s: &[Slot]| -> Vec<u64> {
            s.iter()
                .flat_map(|s| [s.u, s.e, s.ed, s.z])
                .flat_map(|v| [v.x, v.y, v.z])
                .map(f64::to_bits)
                .collect()
        };
        assert_eq!(bits(&stored.slots), bits(m.slots()));
        let mut restored = LearningMemory::new(5);
        restored.restore(&stored.slots, stored.recorded);
        let mut again = Vec::new();
        encode(&identity(), 3, &restored, &mut again);
        assert_eq!(again, buf);
    }

    #[test]
    fn a_left_over_temp_file_is_ignored_and_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mbilc.mem");
        let temp = temp_path(&path);
        assert_eq!(temp.parent(), path.parent());
        let mut buf = Vec::new();
        encode(&identity(), 3, &learned(), &mut buf);
        write_atomic(&path, &temp, &buf).unwrap();
        // A crash mid-write of the next iteration: a torn temp file.
        fs::write(&temp, &buf[..buf.len() / 2]).unwrap();
        assert_eq!(load(&path, &identity()).unwrap().unwrap().k, 3);
        encode(&identity(), 4, &learned(), &mut buf);
        write_atomic(&path, &temp, &buf).unwrap();
        assert!(!temp.exists());
        assert_eq!(load(&path, &identity()).unwrap().unwrap().k, 4);
    }

    #[test]
    fn torn_garbage_and_foreign_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.mem");
        let mut buf = Vec::new();
        encode(&identity(), 3, &learned(), &mut buf);
        for bytes in [&buf[..buf.len() - 9], b"garbage".as_slice(), &[]] {
            fs::write(&path, bytes).unwrap();
            let e = load(&path, &identity()).unwrap_err();
            assert!(matches!(e, MemoryError::Malformed { .. }), "{e}");
            assert!(!e.to_string().contains('\n'));
        }
        fs::write(&path, &buf).unwrap();
        let mut other = identity();
        other.path[0].1 = 0.1;
        let e = load(&path, &other).unwrap_err().to_string();
        assert!(
            e.contains("trajectory.end_m[0] is 0.15 in the file, 0.1 here"),
            "{e}"
        );
        other = MemoryIdentity {
            samples: 6,
            ..identity()
        };
        assert!(
            load(&path, &other)
                .unwrap_err()
                .to_string()
                .contains("samples")
        );
        assert!(
            load(&dir.path().join("none"), &identity())
                .unwrap()
                .is_none()
        );
    }
}
