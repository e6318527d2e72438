//! The studio's store: one SQLite file, `DATA_DIR/studio.db`, holding every job (request,
//! state, progress, result, recording id, times) and every design a request asked to keep
//! (issue "Keep, view and share").
//!
//! - **Durability.** WAL journal, `synchronous = NORMAL`: a committed write survives the
//!   process being killed (`kill -9`) at any moment — the WAL is in the OS's page cache — so a
//!   crash loses at most the running job's progress. Every write is one transaction.
//! - **Recovery.** At open, jobs still `queued` or `running` (the previous process died with
//!   them) become `failed` with the problem "interrupted by a restart"; each can be run again
//!   with one call (`POST /api/jobs/{id}/restart`, which resubmits its stored request).
//! - **Identity and migrations.** The file carries `PRAGMA application_id` = [`APPLICATION_ID`]
//!   and a `migrations` table of applied schema versions; a file that is not SQLite, or a
//!   SQLite file of another application, is refused at start with its path — never
//!   overwritten.
//! - **Concurrency.** One connection behind a mutex: a reader sees a row as one transaction
//!   wrote it, never half of it.
//!
//! This module knows nothing of HTTP: it stores JSON texts and the few columns history lists.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use rusqlite::{Connection, OptionalExtension, params};

/// `PRAGMA application_id` of a studio store ("FTSC").
pub const APPLICATION_ID: i32 = 0x4654_5343;

/// The schema, one entry per version (applied in order, recorded in `migrations`).
const MIGRATIONS: &[&str] = &["CREATE TABLE items (
        id TEXT PRIMARY KEY,
        kind TEXT NOT NULL CHECK (kind IN ('job', 'design')),
        name TEXT,
        created_at REAL NOT NULL,
        finished_at REAL,
        state TEXT NOT NULL,
        valid INTEGER,
        summary TEXT,
        request TEXT NOT NULL,
        result TEXT,
        error TEXT,
        recording_id TEXT,
        total_runs INTEGER NOT NULL DEFAULT 0,
        done_runs INTEGER NOT NULL DEFAULT 0
    );
    CREATE INDEX items_by_time ON items (created_at DESC, id DESC);"];

/// Kept designs retained (the oldest deleted first). The page keeps every design it makes.
pub const MAX_KEPT_DESIGNS: usize = 1000;

/// The problem a job gets when the process died while it was queued or running.
pub const INTERRUPTED: &str = "interrupted by a restart";

/// Why the store cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file exists but is not a studio store (not SQLite, another application's, corrupt).
    #[error(
        "{path} is not a studio store ({why}); it was left untouched: move it away or start with another --data-dir"
    )]
    Foreign {
        /// The file.
        path: PathBuf,
        /// What was found.
        why: String,
    },
    /// A newer studio wrote this store.
    #[error("{path} has schema version {found}, newer than this studio's {known}: use the newer studio")]
    TooNew {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: i64,
        /// Ours.
        known: i64,
    },
    /// SQLite failed.
    #[error("the store {path} failed: {source}")]
    Sqlite {
        /// The file.
        path: PathBuf,
        /// SQLite's error.
        source: rusqlite::Error,
    },
}

/// One row as history lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HistoryItem {
    /// Job id or design id.
    pub id: String,
    /// `job` or `design`.
    pub kind: String,
    /// The request's name, if any.
    pub name: Option<String>,
    /// Seconds since the Unix epoch.
    pub created_at: f64,
    /// The job's state (`queued`, `running`, `succeeded`, `failed`) or `kept` for a design.
    pub state: String,
    /// The design's verdict, or the job's design verdict (`null` until known).
    pub valid: Option<bool>,
    /// A small JSON object (runs, outside-theory count, gains…), `null` until known.
    pub summary: Option<serde_json::Value>,
}

/// One row in full.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredItem {
    /// The listing columns.
    pub item: HistoryItem,
    /// The request (JSON text).
    pub request: String,
    /// The result (JSON text), once there is one.
    pub result: Option<String>,
    /// The problem (JSON text), once failed.
    pub error: Option<String>,
    /// The recording's id, if any.
    pub recording_id: Option<String>,
    /// Runs in the batch (jobs).
    pub total_runs: usize,
    /// Runs finished as last written.
    pub done_runs: usize,
    /// When it finished (s since the epoch).
    pub finished_at: Option<f64>,
}

/// The store (module doc).
#[derive(Debug)]
pub struct Store {
    path: PathBuf,
    conn: Mutex<Connection>,
}

impl Store {
    /// Open (or create) the store at `path`, check that it is one, migrate it, and fail the
    /// jobs the previous process left unfinished. Returns the store and those jobs' ids.
    pub fn open(path: &Path) -> Result<(Store, Vec<String>), StoreError> {
        let sql = |source| StoreError::Sqlite { path: path.to_path_buf(), source };
        let foreign = |why: String| StoreError::Foreign { path: path.to_path_buf(), why };
        // Decide from the file's own header, before SQLite opens it read-write (which could
        // roll back another database's journal or checkpoint its WAL): an existing non-empty
        // file must start with SQLite's magic and carry this application_id (offset 68,
        // big-endian); an empty file is a new database.
        if path.exists() {
            let mut head = Vec::with_capacity(100);
            std::fs::File::open(path)
                .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, 100), &mut head))
                .map_err(|e| foreign(format!("cannot read it: {e}")))?;
            if !head.is_empty() {
                if head.len() < 100 || &head[..16] != b"SQLite format 3\0" {
                    return Err(foreign("it is not an SQLite database".into()));
                }
                let app = i32::from_be_bytes([head[68], head[69], head[70], head[71]]);
                if app != APPLICATION_ID {
                    return Err(foreign(format!(
                        "an SQLite database of another application (application_id {app:#x})"
                    )));
                }
            }
        }
        let conn = Connection::open(path).map_err(sql)?;
        // A store written by a newer studio is refused before anything is written to it.
        let has_migrations = conn
            .query_row("SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'migrations'", [], |r| {
                r.get::<_, i64>(0)
            })
            .map_err(|e| foreign(format!("SQLite cannot read it: {e}")))?
            > 0;
        let known = MIGRATIONS.len() as i64;
        let have: i64 = if has_migrations {
            conn.query_row("SELECT coalesce(max(version), 0) FROM migrations", [], |r| r.get(0)).map_err(sql)?
        } else {
            0
        };
        if have > known {
            return Err(StoreError::TooNew { path: path.to_path_buf(), found: have, known });
        }
        // The identity first: a new file is marked as a studio store by its first write.
        let app: i32 = conn.query_row("PRAGMA application_id", [], |r| r.get(0)).map_err(sql)?;
        if app != APPLICATION_ID {
            conn.pragma_update(None, "application_id", APPLICATION_ID).map_err(sql)?;
        }
        conn.pragma_update(None, "journal_mode", "WAL").map_err(sql)?;
        conn.pragma_update(None, "synchronous", "NORMAL").map_err(sql)?;
        conn.busy_timeout(std::time::Duration::from_secs(5)).map_err(sql)?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS migrations (version INTEGER PRIMARY KEY, applied_at REAL NOT NULL)",
        )
        .map_err(sql)?;
        for (i, m) in MIGRATIONS.iter().enumerate().skip(have as usize) {
            let tx = conn.unchecked_transaction().map_err(sql)?;
            tx.execute_batch(m).map_err(sql)?;
            tx.execute("INSERT INTO migrations (version, applied_at) VALUES (?1, ?2)", params![i as i64 + 1, now()])
                .map_err(sql)?;
            tx.commit().map_err(sql)?;
        }
        let interrupted: Vec<String> = {
            let mut st = conn
                .prepare(
                    "SELECT id FROM items WHERE kind = 'job' AND state IN ('queued', 'running') ORDER BY created_at",
                )
                .map_err(sql)?;
            st.query_map([], |r| r.get(0)).map_err(sql)?.collect::<Result<_, _>>().map_err(sql)?
        };
        if !interrupted.is_empty() {
            let problem = serde_json::json!({
                "type": "urn:ftsmc-studio:problem:interrupted",
                "title": "Interrupted",
                "status": 500,
                "detail": INTERRUPTED,
            })
            .to_string();
            conn.execute(
                "UPDATE items SET state = 'failed', error = ?1, finished_at = ?2
                 WHERE kind = 'job' AND state IN ('queued', 'running')",
                params![problem, now()],
            )
            .map_err(sql)?;
        }
        Ok((Store { path: path.to_path_buf(), conn: Mutex::new(conn) }, interrupted))
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn with<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        let conn = self.conn.lock().unwrap_or_else(PoisonError::into_inner);
        f(&conn).map_err(|source| StoreError::Sqlite { path: self.path.clone(), source })
    }

    /// A new job, queued.
    pub fn insert_job(
        &self,
        id: &str,
        name: Option<&str>,
        request: &str,
        total_runs: usize,
        created_at: f64,
    ) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "INSERT INTO items (id, kind, name, created_at, state, request, total_runs) VALUES (?1, 'job', ?2, ?3, 'queued', ?4, ?5)",
                params![id, name, created_at, request, total_runs as i64],
            )
            .map(drop)
        })
    }

    /// A job started running.
    pub fn set_running(&self, id: &str) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute("UPDATE items SET state = 'running' WHERE id = ?1 AND kind = 'job'", params![id]).map(drop)
        })
    }

    /// A job succeeded: its result, recording, verdict and summary, in one transaction.
    pub fn finish_job(
        &self,
        id: &str,
        result: &str,
        recording_id: Option<&str>,
        valid: Option<bool>,
        summary: &serde_json::Value,
    ) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE items SET state = 'succeeded', result = ?2, recording_id = ?3, valid = ?4, summary = ?5,
                 finished_at = ?6, done_runs = total_runs WHERE id = ?1 AND kind = 'job' AND state IN ('queued', 'running')",
                params![id, result, recording_id, valid, summary.to_string(), now()],
            )
            .map(drop)
        })
    }

    /// A job failed with `problem` (JSON text).
    pub fn fail_job(&self, id: &str, problem: &str) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE items SET state = 'failed', error = ?2, finished_at = ?3 WHERE id = ?1 AND kind = 'job' AND state IN ('queued', 'running')",
                params![id, problem, now()],
            )
            .map(drop)
        })
    }

    /// Keep a design: its request and report.
    pub fn insert_design(
        &self,
        id: &str,
        name: Option<&str>,
        request: &str,
        report: &str,
        valid: bool,
        summary: &serde_json::Value,
    ) -> Result<(), StoreError> {
        let t = now();
        self.with(|c| {
            c.execute(
                "INSERT INTO items (id, kind, name, created_at, finished_at, state, valid, summary, request, result)
                 VALUES (?1, 'design', ?2, ?3, ?3, 'kept', ?4, ?5, ?6, ?7)",
                params![id, name, t, valid, summary.to_string(), request, report],
            )?;
            // Retention: the newest MAX_KEPT_DESIGNS kept designs.
            c.execute(
                "DELETE FROM items WHERE kind = 'design' AND id IN
                 (SELECT id FROM items WHERE kind = 'design' ORDER BY created_at DESC, id DESC LIMIT -1 OFFSET ?1)",
                params![MAX_KEPT_DESIGNS as i64],
            )
            .map(drop)
        })
    }

    /// Newest first: up to `limit` items of `kind` (any when `None`) created before `before`
    /// (all when `None`), and whether more follow.
    pub fn history(
        &self,
        kind: Option<&str>,
        limit: usize,
        before: Option<f64>,
    ) -> Result<(Vec<HistoryItem>, bool), StoreError> {
        let mut items = self.with(|c| {
            let mut st = c.prepare(
                "SELECT id, kind, name, created_at, state, valid, summary FROM items
                 WHERE (?1 IS NULL OR kind = ?1) AND (?2 IS NULL OR created_at < ?2)
                 ORDER BY created_at DESC, id DESC LIMIT ?3",
            )?;
            st.query_map(params![kind, before, limit as i64 + 1], row_item)?.collect::<rusqlite::Result<Vec<_>>>()
        })?;
        let more = items.len() > limit;
        items.truncate(limit);
        Ok((items, more))
    }

    /// One item in full.
    pub fn get(&self, id: &str) -> Result<Option<StoredItem>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT id, kind, name, created_at, state, valid, summary, request, result, error, recording_id,
                        total_runs, done_runs, finished_at FROM items WHERE id = ?1",
                params![id],
                |r| {
                    Ok(StoredItem {
                        item: row_item(r)?,
                        request: r.get(7)?,
                        result: r.get(8)?,
                        error: r.get(9)?,
                        recording_id: r.get(10)?,
                        total_runs: r.get::<_, i64>(11)?.max(0) as usize,
                        done_runs: r.get::<_, i64>(12)?.max(0) as usize,
                        finished_at: r.get(13)?,
                    })
                },
            )
            .optional()
        })
    }

    /// Every recording id a stored item holds (the recordings the store owns: they go with
    /// their job, not with the recording directory's own retention).
    pub fn recording_ids(&self) -> Result<Vec<String>, StoreError> {
        self.with(|c| {
            let mut st = c.prepare("SELECT recording_id FROM items WHERE recording_id IS NOT NULL")?;
            let ids = st.query_map([], |r| r.get(0))?.collect::<rusqlite::Result<_>>()?;
            Ok(ids)
        })
    }

    /// Delete an item; its recording id (for the caller to delete the file), `None` if unknown.
    pub fn delete(&self, id: &str) -> Result<Option<Option<String>>, StoreError> {
        self.with(|c| {
            let rec: Option<Option<String>> =
                c.query_row("SELECT recording_id FROM items WHERE id = ?1", params![id], |r| r.get(0)).optional()?;
            if rec.is_some() {
                c.execute("DELETE FROM items WHERE id = ?1", params![id])?;
            }
            Ok(rec)
        })
    }

    /// Forget the oldest finished jobs beyond `keep` (the retention of finished jobs); their
    /// recording ids, for the caller to delete.
    pub fn retain_finished_jobs(&self, keep: usize) -> Result<Vec<Option<String>>, StoreError> {
        self.with(|c| {
            let tx = c.unchecked_transaction()?;
            let old: Vec<(String, Option<String>)> = {
                let mut st = tx.prepare(
                    "SELECT id, recording_id FROM items WHERE kind = 'job' AND state IN ('succeeded', 'failed')
                     ORDER BY finished_at DESC, id DESC LIMIT -1 OFFSET ?1",
                )?;
                st.query_map(params![keep as i64], |r| Ok((r.get(0)?, r.get(1)?)))?.collect::<rusqlite::Result<_>>()?
            };
            for (id, _) in &old {
                tx.execute("DELETE FROM items WHERE id = ?1", params![id])?;
            }
            tx.commit()?;
            Ok(old.into_iter().map(|(_, r)| r).collect())
        })
    }
}

fn row_item(r: &rusqlite::Row<'_>) -> rusqlite::Result<HistoryItem> {
    let summary: Option<String> = r.get(6)?;
    Ok(HistoryItem {
        id: r.get(0)?,
        kind: r.get(1)?,
        name: r.get(2)?,
        created_at: r.get(3)?,
        state: r.get(4)?,
        valid: r.get(5)?,
        summary: summary.and_then(|s| serde_json::from_str(&s).ok()),
    })
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_survive_reopen_and_unfinished_ones_fail() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("studio.db");
        let (s, interrupted) = Store::open(&p).unwrap();
        assert!(interrupted.is_empty());
        s.insert_job("a", Some("first"), "{\"r\":1}", 3, 1.0).unwrap();
        s.finish_job("a", "{\"ok\":true}", Some("rec"), Some(true), &serde_json::json!({"runs": 3})).unwrap();
        s.insert_job("b", None, "{}", 2, 2.0).unwrap();
        s.set_running("b").unwrap();
        drop(s);
        let (s, interrupted) = Store::open(&p).unwrap();
        assert_eq!(interrupted, vec!["b".to_owned()]);
        let a = s.get("a").unwrap().unwrap();
        assert_eq!(
            (a.item.state.as_str(), a.result.as_deref(), a.recording_id.as_deref()),
            ("succeeded", Some("{\"ok\":true}"), Some("rec"))
        );
        let b = s.get("b").unwrap().unwrap();
        assert_eq!(b.item.state, "failed");
        assert!(b.error.unwrap().contains(INTERRUPTED));
    }

    #[test]
    fn history_pages_newest_first_and_deletes() {
        let dir = tempfile::tempdir().unwrap();
        let (s, _) = Store::open(&dir.path().join("studio.db")).unwrap();
        for i in 0..5 {
            s.insert_job(&format!("j{i}"), None, "{}", 1, f64::from(i)).unwrap();
        }
        let (page, more) = s.history(Some("job"), 2, None).unwrap();
        assert_eq!(page.iter().map(|x| x.id.as_str()).collect::<Vec<_>>(), ["j4", "j3"]);
        assert!(more);
        let (page, more) = s.history(None, 10, Some(page[1].created_at)).unwrap();
        assert_eq!(page.iter().map(|x| x.id.as_str()).collect::<Vec<_>>(), ["j2", "j1", "j0"]);
        assert!(!more);
        assert_eq!(s.delete("j2").unwrap(), Some(None));
        assert_eq!(s.delete("j2").unwrap(), None);
        assert!(s.history(Some("design"), 10, None).unwrap().0.is_empty());
    }

    #[test]
    fn a_foreign_file_is_refused_and_left_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("studio.db");
        std::fs::write(&p, b"not a database, a user's notes").unwrap();
        let e = Store::open(&p).unwrap_err();
        assert!(matches!(e, StoreError::Foreign { .. }) && e.to_string().contains("studio.db"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"not a database, a user's notes");
        // Another application's SQLite database.
        let q = dir.path().join("other.db");
        let c = Connection::open(&q).unwrap();
        c.execute_batch("CREATE TABLE notes (x TEXT)").unwrap();
        drop(c);
        let before = std::fs::read(&q).unwrap();
        assert!(matches!(Store::open(&q), Err(StoreError::Foreign { .. })));
        assert_eq!(std::fs::read(&q).unwrap(), before);
    }
}
