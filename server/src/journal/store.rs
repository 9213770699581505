//! The journal's SQLite schema and every statement run on it: opening (the
//! checks that refuse a file rather than replace it), the recovery after a
//! restart, the writer's batches, pruning, and the reads.
//!
//! One table per kind of record. `goals` holds each goal's latest object
//! (every field of `GET /api/goals/{id}`, as JSON) and `goal_events` each
//! status change; `meta` the schema's counters that must never go back.

use std::path::Path;

use rusqlite::{params, Connection, OpenFlags, OptionalExtension, Transaction};
use serde_json::Value;

use super::{AuditRecord, Msg, Retention};

/// `PRAGMA application_id` of a cabletwin journal ("CTJ1").
pub const APPLICATION_ID: i64 = 0x43544A31;

/// The schema this server writes and reads (`PRAGMA user_version`). A
/// journal of version 1 is brought to 2 at open (the audit's `count`).
pub const SCHEMA_VERSION: i64 = 2;

/// Statuses of a goal that is not finished.
const OPEN: &str = "('queued', 'active', 'canceling')";

const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE goals (id INTEGER PRIMARY KEY, status TEXT NOT NULL, body TEXT NOT NULL);
CREATE INDEX goals_open ON goals (status) WHERE status IN ('queued', 'active', 'canceling');
CREATE TABLE goal_events (seq INTEGER PRIMARY KEY AUTOINCREMENT, goal INTEGER NOT NULL,
    status TEXT NOT NULL, time REAL, wall TEXT NOT NULL, reason TEXT);
CREATE INDEX goal_events_goal ON goal_events (goal);
CREATE TABLE idempotency (key TEXT PRIMARY KEY, goal INTEGER NOT NULL, wall_ms INTEGER NOT NULL);
CREATE TABLE faults (id INTEGER PRIMARY KEY, wall TEXT NOT NULL, body TEXT NOT NULL);
CREATE TABLE gains (seq INTEGER PRIMARY KEY AUTOINCREMENT, wall TEXT NOT NULL, body TEXT NOT NULL);
CREATE TABLE calibrations (id INTEGER PRIMARY KEY, body TEXT NOT NULL);
CREATE TABLE audit (id INTEGER PRIMARY KEY AUTOINCREMENT, time TEXT NOT NULL, role TEXT NOT NULL,
    remote TEXT NOT NULL, method TEXT NOT NULL, path TEXT NOT NULL, status INTEGER NOT NULL,
    summary TEXT NOT NULL, count INTEGER);
";

/// From schema version 1 to 2: refusals counted in one audit record.
const MIGRATE_1_TO_2: &str = "ALTER TABLE audit ADD COLUMN count INTEGER;";

/// Why a file is not opened as the journal; the caller adds the file's
/// name and what to do.
#[derive(Debug)]
pub enum Refusal {
    /// SQLite could not open or write it.
    Open(String),
    /// It is not a cabletwin journal (another SQLite file, or no database).
    NotJournal(String),
    /// A cabletwin journal of another schema version.
    Version(i64),
    /// `PRAGMA quick_check` found damage.
    Damaged(String),
}

impl From<rusqlite::Error> for Refusal {
    fn from(e: rusqlite::Error) -> Self {
        match e.sqlite_error_code() {
            Some(rusqlite::ErrorCode::NotADatabase) => Refusal::NotJournal(e.to_string()),
            Some(rusqlite::ErrorCode::DatabaseCorrupt) => Refusal::Damaged(e.to_string()),
            _ => Refusal::Open(e.to_string()),
        }
    }
}

/// Opens (or creates, where no file is) the journal at `path` and checks
/// it: a cabletwin journal of [`SCHEMA_VERSION`] that passes SQLite's
/// quick integrity check. WAL mode, `synchronous = FULL`: a commit is on
/// disk (fsync'd) when it returns.
pub fn open(path: &Path) -> Result<Connection, Refusal> {
    let exists = path.exists();
    let mut old_version = SCHEMA_VERSION;
    let mut flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    if !exists {
        flags |= OpenFlags::SQLITE_OPEN_CREATE;
    }
    let c = Connection::open_with_flags(path, flags)?;
    c.busy_timeout(std::time::Duration::from_secs(2))?;
    // Reads the header first: a file that is not SQLite fails here.
    let app: i64 = c.query_row("PRAGMA application_id", [], |r| r.get(0))?;
    let tables: i64 = c.query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))?;
    if exists && !(app == 0 && tables == 0) {
        if app != APPLICATION_ID {
            return Err(Refusal::NotJournal(
                "an SQLite database of another program".into(),
            ));
        }
        let version: i64 = c.query_row("PRAGMA user_version", [], |r| r.get(0))?;
        if version != SCHEMA_VERSION && version != 1 {
            return Err(Refusal::Version(version));
        }
        old_version = version;
    }
    let mode: String = c.query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))?;
    if !mode.eq_ignore_ascii_case("wal") {
        return Err(Refusal::Open(format!(
            "SQLite refused WAL mode (journal_mode {mode})"
        )));
    }
    c.execute_batch("PRAGMA synchronous = FULL; PRAGMA foreign_keys = OFF;")?;
    if exists && tables > 0 {
        let check: String = c.query_row("PRAGMA quick_check(1)", [], |r| r.get(0))?;
        if check != "ok" {
            return Err(Refusal::Damaged(check));
        }
        if old_version == 1 {
            c.execute_batch(&format!(
                "BEGIN; {MIGRATE_1_TO_2} PRAGMA user_version = {SCHEMA_VERSION}; COMMIT;"
            ))?;
        }
    } else {
        init(&c)?;
    }
    Ok(c)
}

/// A journal in memory (`--journal none`): the same schema, nothing on disk.
pub fn in_memory() -> rusqlite::Result<Connection> {
    let c = Connection::open_in_memory()?;
    init(&c)?;
    Ok(c)
}

fn init(c: &Connection) -> rusqlite::Result<()> {
    c.execute_batch(&format!(
        "BEGIN; {SCHEMA} PRAGMA application_id = {APPLICATION_ID}; \
         PRAGMA user_version = {SCHEMA_VERSION}; COMMIT;"
    ))
}

fn meta(c: &Connection, key: &str) -> rusqlite::Result<u64> {
    let v: Option<i64> = c
        .query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
        .optional()?;
    Ok(v.unwrap_or(0).max(0) as u64)
}

fn set_meta_max(c: &Connection, key: &str, value: u64) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO meta (key, value) VALUES (?1, ?2)
         ON CONFLICT (key) DO UPDATE SET value = max(value, excluded.value)",
        params![key, value as i64],
    )?;
    Ok(())
}

fn max_id(c: &Connection, table: &str) -> rusqlite::Result<u64> {
    let v: Option<i64> = c.query_row(&format!("SELECT max(id) FROM {table}"), [], |r| r.get(0))?;
    Ok(v.unwrap_or(0).max(0) as u64)
}

/// What a restart takes from the journal.
#[derive(Debug, Default)]
pub struct Recovered {
    /// The highest goal id ever given (the next is one more).
    pub last_goal: u64,
    /// The highest fault id ever given.
    pub last_fault: u64,
    /// The highest calibration id ever given.
    pub last_calibration: u64,
    /// The goals that were open when the server stopped, now `aborted`
    /// with reason `server_restarted`.
    pub aborted: Vec<u64>,
    /// The last goals (at most `keep`), oldest first, as `(id, object)`.
    pub goals: Vec<(u64, Value)>,
}

/// After a start: every goal open when the server stopped is aborted with
/// reason `server_restarted` (and a status change recorded), keys older
/// than `key_window_ms` are dropped, the id counters are read; one
/// transaction. Returns the last `keep` goals too.
pub fn recover(
    c: &mut Connection,
    wall: &str,
    now_ms: i64,
    key_window_ms: i64,
    keep: usize,
) -> rusqlite::Result<Recovered> {
    let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    let open: Vec<(u64, String)> = {
        let mut s = tx.prepare(&format!(
            "SELECT id, body FROM goals WHERE status IN {OPEN} ORDER BY id"
        ))?;
        let rows = s.query_map([], |r| Ok((r.get::<_, i64>(0)? as u64, r.get(1)?)))?;
        rows.collect::<Result<_, _>>()?
    };
    let mut aborted = Vec::with_capacity(open.len());
    for (id, body) in open {
        let mut v: Value = serde_json::from_str(&body).unwrap_or_else(|_| serde_json::json!({}));
        if let Value::Object(o) = &mut v {
            o.insert("status".into(), "aborted".into());
            o.insert("reason".into(), "server_restarted".into());
            o.insert("phase".into(), Value::Null);
        }
        tx.execute(
            "UPDATE goals SET status = 'aborted', body = ?2 WHERE id = ?1",
            params![id as i64, v.to_string()],
        )?;
        tx.execute(
            "INSERT INTO goal_events (goal, status, time, wall, reason)
             VALUES (?1, 'aborted', NULL, ?2, 'server_restarted')",
            params![id as i64, wall],
        )?;
        aborted.push(id);
    }
    tx.execute(
        "DELETE FROM idempotency WHERE wall_ms < ?1",
        [now_ms - key_window_ms],
    )?;
    let last_goal = meta(&tx, "last_goal")?.max(max_id(&tx, "goals")?);
    let last_fault = meta(&tx, "last_fault")?.max(max_id(&tx, "faults")?);
    let last_calibration = meta(&tx, "last_calibration")?.max(max_id(&tx, "calibrations")?);
    set_meta_max(&tx, "last_goal", last_goal)?;
    set_meta_max(&tx, "last_fault", last_fault)?;
    set_meta_max(&tx, "last_calibration", last_calibration)?;
    let mut goals: Vec<(u64, Value)> = {
        let mut s = tx.prepare("SELECT id, body FROM goals ORDER BY id DESC LIMIT ?1")?;
        let rows = s.query_map([keep as i64], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get::<_, String>(1)?))
        })?;
        rows.filter_map(Result::ok)
            .filter_map(|(id, b)| serde_json::from_str(&b).ok().map(|v| (id, v)))
            .collect()
    };
    goals.reverse();
    tx.commit()?;
    Ok(Recovered {
        last_goal,
        last_fault,
        last_calibration,
        aborted,
        goals,
    })
}

/// Writes a batch of records in one transaction (one fsync at its commit).
pub fn write(c: &mut Connection, batch: &[Msg], wall: &str) -> rusqlite::Result<()> {
    let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    for m in batch {
        write_one(&tx, m, wall)?;
    }
    tx.commit()
}

fn write_one(tx: &Transaction<'_>, m: &Msg, wall: &str) -> rusqlite::Result<()> {
    match m {
        Msg::Goal {
            id,
            status,
            body,
            time,
            reason,
        } => {
            let before: Option<String> = tx
                .query_row(
                    "SELECT status FROM goals WHERE id = ?1",
                    [*id as i64],
                    |r| r.get(0),
                )
                .optional()?;
            tx.execute(
                "INSERT INTO goals (id, status, body) VALUES (?1, ?2, ?3)
                 ON CONFLICT (id) DO UPDATE SET status = excluded.status, body = excluded.body",
                params![*id as i64, status, body],
            )?;
            if before.as_deref() != Some(*status) {
                tx.execute(
                    "INSERT INTO goal_events (goal, status, time, wall, reason)
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                    params![*id as i64, status, time, wall, reason],
                )?;
            }
            set_meta_max(tx, "last_goal", *id)?;
        }
        Msg::Key { key, goal, wall_ms } => {
            tx.execute(
                "INSERT INTO idempotency (key, goal, wall_ms) VALUES (?1, ?2, ?3)
                 ON CONFLICT (key) DO UPDATE SET goal = excluded.goal, wall_ms = excluded.wall_ms",
                params![key, *goal as i64, wall_ms],
            )?;
        }
        Msg::Fault { id, body } => {
            tx.execute(
                "INSERT OR REPLACE INTO faults (id, wall, body) VALUES (?1, ?2, ?3)",
                params![*id as i64, wall, body],
            )?;
            set_meta_max(tx, "last_fault", *id)?;
        }
        Msg::Gains { body } => {
            tx.execute(
                "INSERT INTO gains (wall, body) VALUES (?1, ?2)",
                params![wall, body],
            )?;
        }
        Msg::CalibrationId(id) => set_meta_max(tx, "last_calibration", *id)?,
        Msg::Calibration { id, body } => {
            tx.execute(
                "INSERT INTO calibrations (id, body) VALUES (?1, ?2)
                 ON CONFLICT (id) DO UPDATE SET body = excluded.body",
                params![*id as i64, body],
            )?;
            set_meta_max(tx, "last_calibration", *id)?;
        }
        Msg::Audit(a) => {
            tx.execute(
                "INSERT INTO audit (time, role, remote, method, path, status, summary, count)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![
                    a.time,
                    a.role,
                    a.remote,
                    a.method,
                    a.path,
                    a.status,
                    a.summary,
                    a.count.map(|n| n.min(i64::MAX as u64) as i64)
                ],
            )?;
        }
        Msg::Probe(n) => {
            tx.execute(
                "INSERT INTO meta (key, value) VALUES ('probe', ?1)
                 ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                params![*n as i64],
            )?;
        }
    }
    Ok(())
}

/// Drops what is beyond `keep` (oldest first; an open goal is never
/// dropped) and the keys older than `key_window_ms`.
pub fn prune(
    c: &mut Connection,
    keep: &Retention,
    now_ms: i64,
    key_window_ms: i64,
) -> rusqlite::Result<()> {
    let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    let last = max_id(&tx, "goals")?;
    if last > keep.goals {
        let below = (last - keep.goals) as i64;
        tx.execute(
            &format!("DELETE FROM goals WHERE id <= ?1 AND status NOT IN {OPEN}"),
            [below],
        )?;
        tx.execute(
            "DELETE FROM goal_events WHERE goal <= ?1 AND goal NOT IN (SELECT id FROM goals)",
            [below],
        )?;
    }
    // The audit in two budgets, each by rows and by bytes: the records of
    // one request each, and the refusals counted.
    for (class, rows, bytes) in [
        ("count IS NULL", keep.audit, keep.audit_bytes),
        ("count IS NOT NULL", keep.refusals, keep.refusal_bytes),
    ] {
        tx.execute(
            &format!(
                "DELETE FROM audit WHERE {class} AND id <= (SELECT id FROM audit WHERE {class}
                 ORDER BY id DESC LIMIT 1 OFFSET ?1)"
            ),
            [rows as i64],
        )?;
        tx.execute(
            &format!(
                "DELETE FROM audit WHERE {class} AND id <= (SELECT id FROM (SELECT id, sum({AUDIT_BYTES})
                 OVER (ORDER BY id DESC) AS b FROM audit WHERE {class}) WHERE b > ?1
                 ORDER BY id DESC LIMIT 1)"
            ),
            [bytes.min(i64::MAX as u64) as i64],
        )?;
    }
    for (table, key, n) in [("faults", "id", keep.faults), ("gains", "seq", keep.gains)] {
        tx.execute(
            &format!("DELETE FROM {table} WHERE {key} <= (SELECT max({key}) FROM {table}) - ?1"),
            [n as i64],
        )?;
    }
    tx.execute(
        "DELETE FROM idempotency WHERE wall_ms < ?1",
        [now_ms - key_window_ms],
    )?;
    tx.commit()
}

/// What an audit row counts against its budget's bytes: its text and the
/// numbers and row overhead beside it.
const AUDIT_BYTES: &str = "length(CAST(time AS BLOB)) + length(CAST(role AS BLOB)) \
     + length(CAST(remote AS BLOB)) + length(CAST(method AS BLOB)) \
     + length(CAST(path AS BLOB)) + length(CAST(summary AS BLOB)) + 32";

/// The audit's rows and bytes: of the records of one request each, and of
/// the refusals counted.
pub fn audit_size(c: &Connection) -> rusqlite::Result<[(u64, u64); 2]> {
    let mut out = [(0, 0); 2];
    for (k, class) in ["count IS NULL", "count IS NOT NULL"].iter().enumerate() {
        let (n, b): (i64, Option<i64>) = c.query_row(
            &format!("SELECT count(*), sum({AUDIT_BYTES}) FROM audit WHERE {class}"),
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )?;
        out[k] = (n as u64, b.unwrap_or(0) as u64);
    }
    Ok(out)
}

/// One goal's object, if the journal holds it.
pub fn goal(c: &Connection, id: u64) -> rusqlite::Result<Option<Value>> {
    let body: Option<String> = c
        .query_row("SELECT body FROM goals WHERE id = ?1", [id as i64], |r| {
            r.get(0)
        })
        .optional()?;
    Ok(body.and_then(|b| serde_json::from_str(&b).ok()))
}

/// One status change of a goal.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalEvent {
    /// The status it changed to.
    pub status: String,
    /// Simulated time (null for `server_restarted`).
    pub time: Option<f64>,
    /// Wall-clock time, RFC 3339.
    pub wall: String,
    /// Why, for an abort or a cancel.
    pub reason: Option<String>,
}

/// The status changes of one goal, oldest first.
pub fn goal_events(c: &Connection, id: u64) -> rusqlite::Result<Vec<GoalEvent>> {
    let mut s = c.prepare(
        "SELECT status, time, wall, reason FROM goal_events WHERE goal = ?1 ORDER BY seq",
    )?;
    let rows = s.query_map([id as i64], |r| {
        Ok(GoalEvent {
            status: r.get(0)?,
            time: r.get(1)?,
            wall: r.get(2)?,
            reason: r.get(3)?,
        })
    })?;
    rows.collect()
}

/// The goal an idempotency key took at or after `since_ms`.
pub fn key(c: &Connection, key: &str, since_ms: i64) -> rusqlite::Result<Option<u64>> {
    let g: Option<i64> = c
        .query_row(
            "SELECT goal FROM idempotency WHERE key = ?1 AND wall_ms >= ?2",
            params![key, since_ms],
            |r| r.get(0),
        )
        .optional()?;
    Ok(g.map(|g| g as u64))
}

/// Audit records after id `since`, oldest first, at most `limit`.
pub fn audit(c: &Connection, since: u64, limit: usize) -> rusqlite::Result<Vec<AuditRecord>> {
    let mut s = c.prepare(
        "SELECT id, time, role, remote, method, path, status, summary, count FROM audit
         WHERE id > ?1 ORDER BY id LIMIT ?2",
    )?;
    let rows = s.query_map(params![since as i64, limit as i64], |r| {
        Ok(AuditRecord {
            id: r.get::<_, i64>(0)? as u64,
            time: r.get(1)?,
            role: r.get(2)?,
            remote: r.get(3)?,
            method: r.get(4)?,
            path: r.get(5)?,
            status: r.get(6)?,
            summary: r.get(7)?,
            count: r.get::<_, Option<i64>>(8)?.map(|n| n.max(0) as u64),
        })
    })?;
    rows.collect()
}

/// Every calibration, oldest first, as `(id, record)`.
pub fn calibrations(c: &Connection) -> rusqlite::Result<Vec<(u64, Value)>> {
    let mut s = c.prepare("SELECT id, body FROM calibrations ORDER BY id")?;
    let rows = s.query_map([], |r| {
        Ok((r.get::<_, i64>(0)? as u64, r.get::<_, String>(1)?))
    })?;
    Ok(rows
        .filter_map(Result::ok)
        .filter_map(|(id, b)| serde_json::from_str(&b).ok().map(|v| (id, v)))
        .collect())
}

/// How many rows a table has (the benchmark's and the tests' look).
pub fn count(c: &Connection, table: &str) -> rusqlite::Result<u64> {
    let n: i64 = c.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0))?;
    Ok(n as u64)
}
