//! Rerun recordings on disk, under `DATA_DIR/recordings/`.
//!
//! - Ids are 128 random bits from the operating system ([`getrandom`]) written as 32
//!   lower-case hex digits, so a recording cannot be guessed from another one's id.
//! - An id is checked against that exact form ([`RecordingId::parse`]) **before** any path is
//!   built from it: nothing a client sends reaches the file system except as one of those
//!   32-digit names, so `../` and friends cannot escape the directory.
//! - Files are written to a temporary name in the same directory and renamed into place
//!   (the rename is atomic on POSIX), so a reader never sees half a recording.
//! - Retention: after every write, the oldest recordings are deleted until at most
//!   [`RetentionLimits::max_count`] files and [`RetentionLimits::max_bytes`] bytes remain
//!   (the newest recording is always kept, even if it alone exceeds the byte limit). The
//!   limits apply to the recordings nobody else owns (those of `POST /api/simulate`): a
//!   recording **owned** by a stored job ([`RecordingStore::own`]) is neither counted nor
//!   deleted here — it lives as long as its job, whose retention is the store's
//!   (`max_finished_jobs`), so a finished job in the history never loses its recording to a
//!   burst of synchronous simulations.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::SystemTime;

/// File extension of every recording.
pub const EXTENSION: &str = "rrd";

/// A validated recording id: 32 lower-case hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RecordingId([u8; 16]);

impl RecordingId {
    /// A fresh random id.
    pub fn random() -> std::io::Result<Self> {
        Ok(RecordingId(random_bytes()?))
    }

    /// Parse `s`; `None` unless it is exactly 32 lower-case hex digits.
    pub fn parse(s: &str) -> Option<Self> {
        parse_hex128(s).map(RecordingId)
    }
}

impl fmt::Display for RecordingId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

/// 16 random bytes from the operating system.
pub fn random_bytes() -> std::io::Result<[u8; 16]> {
    let mut buf = [0u8; 16];
    getrandom::fill(&mut buf).map_err(|e| std::io::Error::other(format!("no randomness from the OS: {e}")))?;
    Ok(buf)
}

/// Parse exactly 32 lower-case hex digits.
pub fn parse_hex128(s: &str) -> Option<[u8; 16]> {
    let bytes = s.as_bytes();
    if bytes.len() != 32 {
        return None;
    }
    let nibble = |c: u8| match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        _ => None,
    };
    let mut out = [0u8; 16];
    for (i, pair) in bytes.chunks_exact(2).enumerate() {
        out[i] = (nibble(pair[0])? << 4) | nibble(pair[1])?;
    }
    Some(out)
}

/// How many recordings to keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RetentionLimits {
    /// Most recordings kept. Default 200.
    pub max_count: usize,
    /// Most bytes kept over all recordings. Default 2 GiB.
    pub max_bytes: u64,
}

impl Default for RetentionLimits {
    fn default() -> Self {
        Self { max_count: 200, max_bytes: 2 << 30 }
    }
}

/// The recording directory.
#[derive(Debug)]
pub struct RecordingStore {
    dir: PathBuf,
    limits: RetentionLimits,
    /// Serialises retention sweeps (writes themselves need no lock: names are unique).
    sweep: Mutex<()>,
    /// Recordings owned by stored jobs: outside the sweep (see the module doc).
    owned: Mutex<HashSet<RecordingId>>,
}

impl RecordingStore {
    /// Open (creating it if needed) `dir` as the recording directory and remove temporary
    /// files a previous process left behind. Nothing is deleted yet: the caller marks the
    /// recordings its store owns ([`RecordingStore::own`]), then calls
    /// [`RecordingStore::enforce_retention`].
    pub fn open_unswept(dir: impl Into<PathBuf>, limits: RetentionLimits) -> std::io::Result<Self> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir)?;
        for entry in std::fs::read_dir(&dir)? {
            let entry = entry?;
            let name = entry.file_name();
            if name.to_str().is_some_and(|n| n.starts_with(".tmp-")) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
        Ok(Self { dir, limits, sweep: Mutex::new(()), owned: Mutex::new(HashSet::new()) })
    }

    /// Mark a recording as owned by a stored job (kept outside the sweep). Ids that are not
    /// of the recording form are ignored.
    pub fn own(&self, raw_id: &str) {
        if let Some(id) = RecordingId::parse(raw_id) {
            self.owned_set().insert(id);
        }
    }

    fn is_owned(&self, id: &RecordingId) -> bool {
        self.owned_set().contains(id)
    }

    fn disown(&self, id: &RecordingId) {
        self.owned_set().remove(id);
    }

    fn owned_set(&self) -> std::sync::MutexGuard<'_, HashSet<RecordingId>> {
        self.owned.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// [`RecordingStore::open_unswept`], then the retention sweep (a directory no store owns
    /// recordings in).
    pub fn open(dir: impl Into<PathBuf>, limits: RetentionLimits) -> std::io::Result<Self> {
        let store = Self::open_unswept(dir, limits)?;
        store.enforce_retention()?;
        Ok(store)
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The retention limits.
    pub fn limits(&self) -> RetentionLimits {
        self.limits
    }

    /// The file of a (validated) id. The file may not exist.
    pub fn path_of(&self, id: RecordingId) -> PathBuf {
        self.dir.join(format!("{id}.{EXTENSION}"))
    }

    /// Look up an id as received from a client: `None` if it is malformed or unknown.
    pub fn find(&self, raw_id: &str) -> Option<PathBuf> {
        let id = RecordingId::parse(raw_id)?;
        let path = self.path_of(id);
        path.is_file().then_some(path)
    }

    /// Delete a recording (history's delete, a job's retention); whether there was one. It is
    /// no longer owned.
    pub fn delete(&self, raw_id: &str) -> bool {
        if let Some(id) = RecordingId::parse(raw_id) {
            self.disown(&id);
        }
        self.find(raw_id).is_some_and(|p| std::fs::remove_file(p).is_ok())
    }

    /// Write a new recording: `write` is given a temporary path in the recording directory
    /// and must create the file there; it is then renamed to its final name and retention is
    /// enforced. Returns the new id.
    pub fn store<E>(&self, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<RecordingId, StoreError<E>> {
        self.store_as(false, write)
    }

    /// [`RecordingStore::store`], the new recording owned (by a job about to be stored) when
    /// `owned`: it is marked before the sweep runs.
    pub fn store_as<E>(
        &self,
        owned: bool,
        write: impl FnOnce(&Path) -> Result<(), E>,
    ) -> Result<RecordingId, StoreError<E>> {
        let id = RecordingId::random().map_err(StoreError::Io)?;
        let tmp = self.dir.join(format!(".tmp-{id}.{EXTENSION}"));
        if let Err(e) = write(&tmp) {
            let _ = std::fs::remove_file(&tmp);
            return Err(StoreError::Write(e));
        }
        let fin = self.path_of(id);
        if owned {
            self.own(&id.to_string());
        }
        if let Err(e) = std::fs::rename(&tmp, &fin) {
            let _ = std::fs::remove_file(&tmp);
            self.disown(&id);
            return Err(StoreError::Io(e));
        }
        if let Err(e) = self.enforce_retention() {
            // The recording is there but its caller sees a failure and will not keep it.
            let _ = std::fs::remove_file(&fin);
            self.disown(&id);
            return Err(StoreError::Io(e));
        }
        Ok(id)
    }

    /// Store `bytes` as a new recording (written to a temporary file, then renamed), owned by
    /// a job when `owned` (see [`RecordingStore::store_as`]).
    pub fn store_bytes(&self, owned: bool, bytes: &[u8]) -> std::io::Result<RecordingId> {
        self.store_as(owned, |p| {
            use std::io::Write;
            let mut f = std::fs::File::create(p)?;
            f.write_all(bytes)?;
            f.sync_all()
        })
        .map_err(|e| match e {
            StoreError::Io(e) | StoreError::Write(e) => e,
        })
    }

    /// Every recording with its size and modification time, oldest first.
    pub fn list(&self) -> std::io::Result<Vec<(RecordingId, u64, SystemTime)>> {
        let mut out = Vec::new();
        for entry in std::fs::read_dir(&self.dir)? {
            let entry = entry?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            let Some(stem) = name.strip_suffix(".rrd") else { continue };
            let Some(id) = RecordingId::parse(stem) else { continue };
            let Ok(meta) = entry.metadata() else { continue };
            if !meta.is_file() {
                continue;
            }
            out.push((id, meta.len(), meta.modified().unwrap_or(SystemTime::UNIX_EPOCH)));
        }
        out.sort_by_key(|&(_, _, t)| t);
        Ok(out)
    }

    /// Delete the oldest recordings nobody owns until the limits hold for them (always keeping
    /// the newest one).
    pub fn enforce_retention(&self) -> std::io::Result<()> {
        let _guard = self.sweep.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let files: Vec<_> = self.list()?.into_iter().filter(|(id, _, _)| !self.is_owned(id)).collect();
        let mut count = files.len();
        let mut bytes: u64 = files.iter().map(|f| f.1).sum();
        for (id, len, _) in &files {
            if count <= 1 || (count <= self.limits.max_count && bytes <= self.limits.max_bytes) {
                break;
            }
            match std::fs::remove_file(self.path_of(*id)) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e),
            }
            count -= 1;
            bytes -= len;
        }
        Ok(())
    }
}

/// Failure to store a recording.
#[derive(Debug, thiserror::Error)]
pub enum StoreError<E> {
    /// The writer failed.
    #[error("writing the recording failed: {0}")]
    Write(E),
    /// The file system failed.
    #[error("storing the recording failed: {0}")]
    Io(std::io::Error),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_reject_everything_else() {
        let id = RecordingId::random().unwrap();
        let s = id.to_string();
        assert_eq!(s.len(), 32);
        assert_eq!(RecordingId::parse(&s), Some(id));
        for bad in [
            "",
            "../etc/passwd",
            "0123456789abcdef0123456789abcdeF",
            "0123456789abcdef0123456789abcde",
            "..%2f",
            "0123456789abcdef0123456789abcdef0",
        ] {
            assert_eq!(RecordingId::parse(bad), None, "{bad}");
        }
        assert_ne!(RecordingId::random().unwrap(), id);
    }

    #[test]
    fn retention_removes_oldest_first() {
        let dir = tempfile::tempdir().unwrap();
        let store = RecordingStore::open(dir.path(), RetentionLimits { max_count: 3, max_bytes: 1 << 20 }).unwrap();
        let mut ids = Vec::new();
        for i in 0..5u8 {
            ids.push(store.store_bytes(false, &[i; 10]).unwrap());
            // distinct modification times
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let left: Vec<_> = store.list().unwrap().into_iter().map(|f| f.0).collect();
        assert_eq!(left, ids[2..].to_vec());
        assert!(store.find(&ids[0].to_string()).is_none());
        assert!(store.find(&ids[4].to_string()).is_some());

        let store = RecordingStore::open(dir.path(), RetentionLimits { max_count: 10, max_bytes: 15 }).unwrap();
        let left: Vec<_> = store.list().unwrap().into_iter().map(|f| f.0).collect();
        assert_eq!(left, vec![ids[4]]);
    }

    /// A recording owned by a job survives any number of later unowned ones, and is counted
    /// against nothing; once deleted (its job gone) it is no longer owned.
    #[test]
    fn owned_recordings_are_outside_the_sweep() {
        let dir = tempfile::tempdir().unwrap();
        let limits = RetentionLimits { max_count: 2, max_bytes: 1 << 20 };
        let store = RecordingStore::open(dir.path(), limits).unwrap();
        let job = store.store_bytes(true, &[7; 10]).unwrap();
        let mut free = Vec::new();
        for i in 0..5u8 {
            std::thread::sleep(std::time::Duration::from_millis(20));
            free.push(store.store_bytes(false, &[i; 10]).unwrap());
        }
        let mut left: Vec<_> = store.list().unwrap().into_iter().map(|f| f.0.to_string()).collect();
        left.sort();
        let mut want = vec![job.to_string(), free[3].to_string(), free[4].to_string()];
        want.sort();
        assert_eq!(left, want, "the job's recording and the 2 newest free ones");
        // Reopened without the store's ownership, the directory is swept like any other;
        // with it (open_unswept + own + sweep, as AppState does) the job's recording stays.
        let again =
            RecordingStore::open_unswept(dir.path(), RetentionLimits { max_count: 1, max_bytes: 1 << 20 }).unwrap();
        again.own(&job.to_string());
        again.enforce_retention().unwrap();
        let mut left: Vec<_> = again.list().unwrap().into_iter().map(|f| f.0.to_string()).collect();
        left.sort();
        let mut want = vec![job.to_string(), free[4].to_string()];
        want.sort();
        assert_eq!(left, want);
        assert!(again.delete(&job.to_string()));
        assert!(!again.is_owned(&job));
    }
}
