//! The journal: what must survive a crash, in an embedded SQLite database
//! (`--journal FILE`, default [`DEFAULT_FILE`] in the working folder;
//! `--journal none` keeps it in memory).
//!
//! It holds every goal (its whole object, and each status change), the
//! idempotency keys with the goal each took and when (wall clock), the
//! injected faults, each gains change, the calibrations, and the audit of
//! every request that changes something ([`AuditRecord`]).
//!
//! **One writer.** Records are handed to the journal's own thread
//! (`journal`) over a channel and never wait: the goals thread, the
//! handlers and the WebSocket sessions send them; the control loop never
//! sees the journal. The writer takes everything that has come in as one
//! batch, writes it in one transaction and commits: SQLite in WAL mode with
//! `synchronous = FULL`, so a commit is on disk (fsync'd) when it returns,
//! one fsync per batch. A handler whose answer reports a change (a goal
//! queued, a key taken, a fault, gains) awaits [`Journal::durable`] (every
//! record sent so far committed) before it answers; an audit record is
//! committed with the batch it came in, within milliseconds.
//!
//! **Bounded.** The writer prunes every [`PRUNE_EVERY`] records to
//! [`RETENTION`] (the last 100,000 goals with their status changes, 100,000
//! audit records, 10,000 faults and gains changes; keys after their 10
//! minutes; calibrations all kept).
//!
//! **Restarts.** [`Journal::open`] refuses a file it cannot open, of another
//! schema version, or that fails SQLite's integrity check, naming the file
//! and what to do; it never replaces one. It aborts every goal that was
//! open when the server stopped (reason `server_restarted`) and reads the
//! id counters, so no goal, fault or calibration id is given twice.
//!
//! | file | what |
//! | --- | --- |
//! | `mod.rs` | [`Journal`]: open and recover, the record senders, the writer thread, reads off the async workers, the calibration API |
//! | [`store`] | the schema and every SQL statement |

pub mod store;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::Connection;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::sync::watch;
use utoipa::ToSchema;

use crate::goals::{GoalStatus, GoalView};
use crate::sync::Locked;

/// The journal's file when `--journal` is not given, in the working folder.
pub const DEFAULT_FILE: &str = "cabletwin-journal.sqlite";

/// How long an idempotency key holds its goal (10 minutes), across restarts.
pub const KEY_WINDOW_MS: i64 = 600_000;

/// Records the writer takes into one transaction at most.
pub const MAX_BATCH: usize = 4096;

/// Records waiting for the writer at most (the channel is bounded: an
/// audit record beyond is dropped and counted, any other record waits up
/// to [`DURABLE_TIMEOUT`] for room). Every record is bounded in size (the
/// audit's cut to [`crate::ops::audit::RECORD_CHARS`]), so is the queue.
pub const QUEUE: usize = 4 * MAX_BATCH;

/// The writer prunes after this many records.
pub const PRUNE_EVERY: u64 = 2000;

/// The longest a handler waits for its records to be on disk (503
/// `journal_failed` after).
pub const DURABLE_TIMEOUT: Duration = Duration::from_secs(10);

/// How much of each kind the journal keeps, newest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    /// Goals (with their status changes); an open goal is never dropped.
    pub goals: u64,
    /// Audit records of one request each (the operator's).
    pub audit: u64,
    /// Their bytes.
    pub audit_bytes: u64,
    /// Audit records of refusals counted ([`crate::ops::audit`]), in a
    /// budget of their own: a flood of them never pushes the others out.
    pub refusals: u64,
    /// Their bytes.
    pub refusal_bytes: u64,
    /// Injected faults.
    pub faults: u64,
    /// Gains changes.
    pub gains: u64,
}

/// What a journal on disk keeps.
pub const RETENTION: Retention = Retention {
    goals: 100_000,
    audit: 100_000,
    audit_bytes: 64 << 20,
    refusals: 20_000,
    refusal_bytes: 8 << 20,
    faults: 10_000,
    gains: 10_000,
};

/// What `--journal none` keeps (in memory).
pub const MEMORY_RETENTION: Retention = Retention {
    goals: crate::goals::BOOK_CAPACITY as u64,
    audit: 10_000,
    audit_bytes: 8 << 20,
    refusals: 2_000,
    refusal_bytes: 1 << 20,
    faults: 1_000,
    gains: 1_000,
};

/// One audit record: a request that changed something, or the refusal of one.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct AuditRecord {
    /// Id, increasing from 1, never reused.
    pub id: u64,
    /// When it was answered, wall clock, RFC 3339 (UTC).
    pub time: String,
    /// `operator`, `viewer` or `anonymous` (no or a wrong token where one is set).
    pub role: String,
    /// The client's address and port.
    pub remote: String,
    /// The HTTP method, or `WS` for a WebSocket command.
    pub method: String,
    /// The path (no query string), or `/api/ws` with the command's `op`.
    pub path: String,
    /// The answer's HTTP status.
    pub status: u16,
    /// What it did or why it was refused, e.g. `goal 12 queued`, `gains:
    /// controller`, `forbidden_role`; for refusals counted, the code and
    /// how many: `unauthorized: 5312 refused within 10 s`.
    pub summary: String,
    /// Refusals counted in this one record (their source in `remote`, the
    /// first one's path and time); absent for a record of one request.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
}

/// Why the journal is not there for the server.
#[derive(Debug, Clone, thiserror::Error)]
pub enum JournalError {
    /// It could not be opened at start; the message names the file and
    /// what to do.
    #[error("{0}")]
    Open(String),
    /// A write or a read failed, or took over [`DURABLE_TIMEOUT`].
    #[error("the journal {path}: {what}")]
    Failed {
        /// The file (or `memory`).
        path: String,
        /// What went wrong.
        what: String,
    },
}

/// A record for the writer.
#[derive(Debug)]
pub enum Msg {
    /// A goal's object after a change.
    Goal {
        /// Its id.
        id: u64,
        /// Its status (a change is recorded as an event).
        status: &'static str,
        /// The object, JSON.
        body: String,
        /// Simulated time of the change: started or finished.
        time: Option<f64>,
        /// Why it was aborted or canceled.
        reason: Option<String>,
    },
    /// An idempotency key taken.
    Key {
        /// The key.
        key: String,
        /// The goal it created.
        goal: u64,
        /// When, wall clock, ms since the Unix epoch.
        wall_ms: i64,
    },
    /// An injected fault.
    Fault {
        /// Its id.
        id: u64,
        /// Its object, JSON.
        body: String,
    },
    /// Gains in use after a change, JSON.
    Gains {
        /// The gains object.
        body: String,
    },
    /// A calibration id handed out.
    CalibrationId(u64),
    /// A calibration's record, JSON.
    Calibration {
        /// Its id.
        id: u64,
        /// The record.
        body: String,
    },
    /// An audit record (its id is the journal's).
    Audit(AuditRecord),
    /// A probe: one small write (a counter in `meta`) that shows the
    /// journal takes writes now ([`Journal::writable`]).
    Probe(u64),
}

/// How far the writer has got: records committed (in the order sent), and
/// the failure that stopped it, if any.
#[derive(Debug, Clone, Default)]
struct Committed {
    seq: u64,
    failed: Option<String>,
}

struct Sending {
    seq: u64,
    tx: Option<crossbeam_channel::Sender<Msg>>,
}

struct Shared {
    /// The file, or `memory`.
    name: String,
    conn: Option<Mutex<Connection>>,
    sending: Mutex<Sending>,
    committed: watch::Sender<Committed>,
    last_fault: AtomicU64,
    last_calibration: AtomicU64,
    audit_dropped: AtomicU64,
    restored: Vec<(u64, Value)>,
    writer: Mutex<Option<JoinHandle<()>>>,
    /// An exclusive lock on the file while this server uses it.
    _lock: Option<File>,
    /// Probes sent ([`Journal::writable`]).
    probes: AtomicU64,
}

/// The journal handle: cheap to clone; every clone sends to the one writer.
#[derive(Clone)]
pub struct Journal(Arc<Shared>);

/// What a start found in the journal.
#[derive(Debug, Clone, Default)]
pub struct Restart {
    /// The highest goal id ever given: the goal book counts on from it.
    pub last_goal: u64,
    /// Goals that were open when the server stopped, now `aborted` with
    /// reason `server_restarted`.
    pub aborted: Vec<u64>,
}

/// Milliseconds since the Unix epoch, wall clock.
pub fn wall_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// `ms` since the Unix epoch as RFC 3339 in UTC, to the millisecond
/// (`2026-12-20T10:45:26.123Z`).
pub fn rfc3339(ms: i64) -> String {
    let (days, rem) = (ms.div_euclid(86_400_000), ms.rem_euclid(86_400_000));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3_600_000,
        rem / 60_000 % 60,
        rem / 1000 % 60,
        rem % 1000
    )
}

/// The wall clock now as RFC 3339.
pub fn now_rfc3339() -> String {
    rfc3339(wall_ms())
}

fn status_name(s: GoalStatus) -> &'static str {
    match s {
        GoalStatus::Queued => "queued",
        GoalStatus::Active => "active",
        GoalStatus::Canceling => "canceling",
        GoalStatus::Succeeded => "succeeded",
        GoalStatus::Canceled => "canceled",
        GoalStatus::Aborted => "aborted",
    }
}

impl Journal {
    /// Opens the journal at `path` (created where no file is), checks it,
    /// recovers after a stop (see the module doc) and starts its writer.
    /// Keeps the last `keep_goals` goals in memory for the API.
    pub fn open(path: &Path, keep_goals: usize) -> Result<(Self, Restart), JournalError> {
        let name = path.display().to_string();
        let fail = |what: String| JournalError::Open(format!("--journal {name}: {what}"));
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !dir.is_dir() {
            return Err(fail(format!(
                "the folder {} does not exist; create it, or give another --journal FILE \
                 (or --journal none to run without one)",
                dir.display()
            )));
        }
        if path.is_dir() {
            return Err(fail(
                "is a folder; give the journal's file, e.g. --journal DIR/cabletwin-journal.sqlite"
                    .into(),
            ));
        }
        let lock_file = if path.exists() {
            let f = File::options()
                .read(true)
                .write(true)
                .open(path)
                .map_err(|e| {
                    fail(format!(
                        "cannot open it for writing ({e}); check the file's and the folder's \
                     permissions, or give another --journal FILE"
                    ))
                })?;
            match f.try_lock() {
                Ok(()) => Some(f),
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(fail(
                        "another cabletwin server is using this journal; stop it, or give \
                         another --journal FILE"
                            .into(),
                    ))
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(fail(format!("cannot lock it ({e})")))
                }
            }
        } else {
            None
        };
        let mut conn = store::open(path).map_err(|r| {
            fail(match r {
                store::Refusal::Open(e) => format!(
                    "cannot open it ({e}); check the file's and the folder's permissions \
                     (the folder must be writable: SQLite keeps its -wal and -shm files \
                     beside the journal), or give another --journal FILE"
                ),
                store::Refusal::NotJournal(e) => format!(
                    "is not a cabletwin journal ({e}); it was left as it is: move it away \
                     to start a new journal there, or give another --journal FILE"
                ),
                store::Refusal::Version(v) => format!(
                    "is a journal of schema version {v}, this server reads version {}; it \
                     was left as it is: run the cabletwin that wrote it, or move the file \
                     away to start a new journal",
                    store::SCHEMA_VERSION
                ),
                store::Refusal::Damaged(e) => format!(
                    "fails its integrity check ({e}); it was left as it is: restore it from \
                     a backup, or move it away (keep it to look into) to start a new journal"
                ),
            })
        })?;
        // A file just created: lock it now that it exists.
        let lock_file = match lock_file {
            Some(f) => Some(f),
            None => {
                let f = File::options()
                    .read(true)
                    .write(true)
                    .open(path)
                    .map_err(|e| fail(format!("cannot open it for writing ({e})")))?;
                f.try_lock()
                    .map_err(|_| fail("another cabletwin server is using this journal".into()))?;
                Some(f)
            }
        };
        let r = store::recover(
            &mut conn,
            &now_rfc3339(),
            wall_ms(),
            KEY_WINDOW_MS,
            keep_goals,
        )
        .map_err(|e| {
            fail(format!(
                "cannot be read or written ({e}); it was left as it is"
            ))
        })?;
        Ok(Self::start(name, conn, r, lock_file, RETENTION))
    }

    /// [`Journal::open`] in a test of a crash: the forgotten journal of the
    /// same process still holds its lock, as a killed process would not.
    #[cfg(test)]
    fn open_unlocked_for_test(path: &Path) -> (Self, Restart) {
        let mut conn = store::open(path).map_err(|_| ()).expect("opens");
        let r = store::recover(&mut conn, &now_rfc3339(), wall_ms(), KEY_WINDOW_MS, 10)
            .expect("recovers");
        Self::start(path.display().to_string(), conn, r, None, RETENTION)
    }

    /// A journal in memory (`--journal none`): everything is recorded and
    /// readable while the server runs, nothing survives it.
    pub fn in_memory() -> Result<(Self, Restart), JournalError> {
        let conn = store::in_memory().map_err(|e| JournalError::Failed {
            path: "memory".into(),
            what: e.to_string(),
        })?;
        let r = store::Recovered::default();
        Ok(Self::start(
            "memory".into(),
            conn,
            r,
            None,
            MEMORY_RETENTION,
        ))
    }

    /// No journal at all: records are dropped, reads find nothing (the
    /// goals thread's unit tests).
    pub fn disabled() -> Self {
        let (committed, _) = watch::channel(Committed::default());
        Self(Arc::new(Shared {
            name: "disabled".into(),
            conn: None,
            sending: Mutex::new(Sending { seq: 0, tx: None }),
            committed,
            last_fault: AtomicU64::new(0),
            last_calibration: AtomicU64::new(0),
            probes: AtomicU64::new(0),
            audit_dropped: AtomicU64::new(0),
            restored: Vec::new(),
            writer: Mutex::new(None),
            _lock: None,
        }))
    }

    fn start(
        name: String,
        conn: Connection,
        r: store::Recovered,
        lock_file: Option<File>,
        keep: Retention,
    ) -> (Self, Restart) {
        let (tx, rx) = crossbeam_channel::bounded(QUEUE);
        let (committed, _) = watch::channel(Committed::default());
        let shared = Arc::new(Shared {
            name,
            conn: Some(Mutex::new(conn)),
            sending: Mutex::new(Sending {
                seq: 0,
                tx: Some(tx),
            }),
            committed,
            last_fault: AtomicU64::new(r.last_fault),
            last_calibration: AtomicU64::new(r.last_calibration),
            probes: AtomicU64::new(0),
            audit_dropped: AtomicU64::new(0),
            restored: r.goals,
            writer: Mutex::new(None),
            _lock: lock_file,
        });
        let writer_shared = shared.clone();
        let writer = std::thread::Builder::new()
            .name("journal".into())
            .spawn(move || write_loop(&writer_shared, &rx, keep));
        match writer {
            Ok(h) => *shared.writer.locked() = Some(h),
            Err(e) => {
                shared.committed.send_modify(|c| {
                    c.failed = Some(format!("cannot start the writer thread: {e}"))
                });
            }
        }
        let restart = Restart {
            last_goal: r.last_goal,
            aborted: r.aborted,
        };
        (Self(shared), restart)
    }

    /// The file (or `memory`, `disabled`).
    pub fn name(&self) -> &str {
        &self.0.name
    }

    /// Whether it is kept in a file.
    pub fn on_disk(&self) -> bool {
        self.0._lock.is_some()
    }

    fn send(&self, m: Msg) {
        let mut s = self.0.sending.locked();
        let Some(tx) = &s.tx else {
            return;
        };
        let sent = match m {
            // An audit record never waits: the queue full, it is dropped.
            Msg::Audit(_) => match tx.try_send(m) {
                Ok(()) => true,
                Err(crossbeam_channel::TrySendError::Full(_)) => {
                    let n = self.0.audit_dropped.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_power_of_two() {
                        tracing::warn!(journal = %self.0.name, "the journal's queue is full: {n} audit records dropped so far");
                    }
                    false
                }
                Err(crossbeam_channel::TrySendError::Disconnected(_)) => false,
            },
            m => match tx.send_timeout(m, DURABLE_TIMEOUT) {
                Ok(()) => true,
                Err(crossbeam_channel::SendTimeoutError::Timeout(_)) => {
                    self.0.committed.send_modify(|c| {
                        c.failed.get_or_insert_with(|| {
                            format!("its queue stayed full for {} s", DURABLE_TIMEOUT.as_secs())
                        });
                    });
                    false
                }
                Err(crossbeam_channel::SendTimeoutError::Disconnected(_)) => false,
            },
        };
        if sent {
            s.seq += 1;
        }
    }

    /// Audit records dropped because the writer's queue was full.
    pub fn audit_dropped(&self) -> u64 {
        self.0.audit_dropped.load(Ordering::Relaxed)
    }

    /// Records a goal's object after a change (the goals thread, after each
    /// write of the book).
    pub fn goal(&self, g: &GoalView) {
        if self.0.conn.is_none() {
            return;
        }
        let time = if g.status.is_terminal() {
            g.finished
        } else {
            g.started.or(Some(g.created))
        };
        self.send(Msg::Goal {
            id: g.id,
            status: status_name(g.status),
            body: serde_json::to_string(g).unwrap_or_default(),
            time,
            reason: g.reason.clone(),
        });
    }

    /// Records that idempotency key `key` created goal `goal`, now.
    pub fn key(&self, key: &str, goal: u64, wall_ms: i64) {
        self.send(Msg::Key {
            key: key.to_string(),
            goal,
            wall_ms,
        });
    }

    /// The next fault id (never one given before, across restarts).
    pub fn next_fault_id(&self) -> u64 {
        self.0.last_fault.fetch_add(1, Ordering::Relaxed) + 1
    }

    /// Records an injected fault.
    pub fn fault(&self, id: u64, fault: &impl Serialize) {
        self.send(Msg::Fault {
            id,
            body: serde_json::to_string(fault).unwrap_or_default(),
        });
    }

    /// Records the gains in use after a change.
    pub fn gains(&self, gains: &impl Serialize) {
        self.send(Msg::Gains {
            body: serde_json::to_string(gains).unwrap_or_default(),
        });
    }

    /// Records a request that changed something, or its refusal (its `id`
    /// is given by the journal).
    pub fn audit(&self, a: AuditRecord) {
        self.send(Msg::Audit(a));
    }

    /// Whether the journal takes a write now: a probe written and committed
    /// behind every record sent so far ([`Journal::durable`]). An operation
    /// that changes something asks first and is refused while this fails,
    /// so no change is made that its record could not follow. A failure
    /// stays (the writer's first failure is kept): once a write failed,
    /// every later probe fails too. Always Ok without a journal.
    pub async fn writable(&self) -> Result<(), JournalError> {
        if self.0.conn.is_some() {
            let n = self.0.probes.fetch_add(1, Ordering::Relaxed) + 1;
            self.send(Msg::Probe(n));
        }
        self.durable().await
    }

    /// Waits until every record sent so far is on disk (committed). An
    /// error when the writer failed or took over [`DURABLE_TIMEOUT`].
    pub async fn durable(&self) -> Result<(), JournalError> {
        let target = self.0.sending.locked().seq;
        let mut rx = self.0.committed.subscribe();
        let waited = tokio::time::timeout(
            DURABLE_TIMEOUT,
            rx.wait_for(|c| c.seq >= target || c.failed.is_some()),
        )
        .await;
        let failed = match waited {
            Err(_) => Some(format!(
                "not written within {} s",
                DURABLE_TIMEOUT.as_secs()
            )),
            Ok(Err(_)) => Some("the writer has stopped".to_string()),
            Ok(Ok(c)) => c.failed.clone(),
        };
        match failed {
            None => Ok(()),
            Some(what) => Err(JournalError::Failed {
                path: self.0.name.clone(),
                what,
            }),
        }
    }

    /// The same, blocking (threads that are not async).
    pub fn durable_blocking(&self) -> Result<(), JournalError> {
        let target = self.0.sending.locked().seq;
        let deadline = std::time::Instant::now() + DURABLE_TIMEOUT;
        loop {
            let c = self.0.committed.borrow().clone();
            if let Some(what) = c.failed {
                return Err(JournalError::Failed {
                    path: self.0.name.clone(),
                    what,
                });
            }
            if c.seq >= target {
                return Ok(());
            }
            if std::time::Instant::now() > deadline {
                return Err(JournalError::Failed {
                    path: self.0.name.clone(),
                    what: "not written in time".into(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Runs a read on the journal's connection, blocking (call it off the
    /// async workers: [`Journal::read`]). `None` for a disabled journal.
    pub fn read_blocking<T>(
        &self,
        f: impl FnOnce(&Connection) -> rusqlite::Result<T>,
    ) -> Result<Option<T>, JournalError> {
        let Some(conn) = &self.0.conn else {
            return Ok(None);
        };
        f(&conn.locked())
            .map(Some)
            .map_err(|e| JournalError::Failed {
                path: self.0.name.clone(),
                what: e.to_string(),
            })
    }

    /// Runs a read on the blocking pool.
    pub async fn read<T: Send + 'static>(
        &self,
        f: impl FnOnce(&Connection) -> rusqlite::Result<T> + Send + 'static,
    ) -> Result<Option<T>, JournalError> {
        let j = self.clone();
        tokio::task::spawn_blocking(move || j.read_blocking(f))
            .await
            .map_err(|e| JournalError::Failed {
                path: self.0.name.clone(),
                what: e.to_string(),
            })?
    }

    /// The goals read at start (the last ones before it), oldest first.
    pub fn restored_goals(&self) -> &[(u64, Value)] {
        &self.0.restored
    }

    /// A goal read at start, by id.
    pub fn restored_goal(&self, id: u64) -> Option<&Value> {
        let r = &self.0.restored;
        r.binary_search_by_key(&id, |(i, _)| *i)
            .ok()
            .map(|k| &r[k].1)
    }

    /// The next calibration id: one more than any given before, across
    /// restarts (recorded; await [`Journal::durable`] before reporting it).
    pub fn next_calibration_id(&self) -> u64 {
        let id = self.0.last_calibration.fetch_add(1, Ordering::Relaxed) + 1;
        self.send(Msg::CalibrationId(id));
        id
    }

    /// Stores (or replaces) calibration `id`'s record.
    pub fn put_calibration(&self, id: u64, record: &impl Serialize) {
        self.send(Msg::Calibration {
            id,
            body: serde_json::to_string(record).unwrap_or_default(),
        });
    }

    /// Every calibration, oldest first, as `(id, record)` (blocking: call
    /// it through [`Journal::read`] or off the async workers).
    pub fn calibrations_blocking(&self) -> Result<Vec<(u64, Value)>, JournalError> {
        Ok(self.read_blocking(store::calibrations)?.unwrap_or_default())
    }

    /// Stops the writer after it has written everything sent (shutdown).
    pub fn close(&self) {
        self.0.sending.locked().tx = None;
        if let Some(h) = self.0.writer.locked().take() {
            let _ = h.join();
        }
    }
}

fn write_loop(shared: &Shared, rx: &crossbeam_channel::Receiver<Msg>, keep: Retention) {
    let Some(conn) = &shared.conn else {
        return;
    };
    let mut done = 0u64;
    let mut since_prune = 0u64;
    let mut batch = Vec::with_capacity(256);
    while let Ok(first) = rx.recv() {
        batch.push(first);
        while batch.len() < MAX_BATCH {
            match rx.try_recv() {
                Ok(m) => batch.push(m),
                Err(_) => break,
            }
        }
        let n = batch.len() as u64;
        let r = store::write(&mut conn.locked(), &batch, &now_rfc3339());
        batch.clear();
        done += n;
        since_prune += n;
        match r {
            Ok(()) => shared.committed.send_modify(|c| c.seq = done),
            Err(e) => {
                tracing::error!(journal = %shared.name, "journal write failed: {e}");
                shared.committed.send_modify(|c| {
                    c.seq = done;
                    c.failed.get_or_insert_with(|| format!("write failed: {e}"));
                });
            }
        }
        if since_prune >= PRUNE_EVERY {
            since_prune = 0;
            if let Err(e) = store::prune(&mut conn.locked(), &keep, wall_ms(), KEY_WINDOW_MS) {
                tracing::warn!(journal = %shared.name, "journal pruning failed: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("cabletwin-journal-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d.join("j.sqlite")
    }

    #[test]
    fn rfc3339_of_known_instants() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_000), "2000-02-29T00:00:00.000Z");
        assert_eq!(rfc3339(1_798_109_126_123), "2026-12-24T10:45:26.123Z");
    }

    #[test]
    fn calibration_ids_are_never_reused_and_records_survive_a_restart() {
        let path = temp("calibration");
        {
            let (j, _) = Journal::open(&path, 10).unwrap();
            let a = j.next_calibration_id();
            let b = j.next_calibration_id();
            assert_eq!((a, b), (1, 2));
            j.put_calibration(a, &serde_json::json!({"id": a, "status": "running"}));
            j.put_calibration(a, &serde_json::json!({"id": a, "status": "succeeded"}));
            j.durable_blocking().unwrap();
            let all = j.calibrations_blocking().unwrap();
            assert_eq!(all.len(), 1, "b has no record yet");
            assert_eq!(all[0].1["status"], "succeeded");
            j.close();
        }
        // Id 2 was handed out without a record: it is not given again.
        let (j, _) = Journal::open(&path, 10).unwrap();
        assert_eq!(j.next_calibration_id(), 3);
        let all = j.calibrations_blocking().unwrap();
        assert_eq!(
            all,
            vec![(1, serde_json::json!({"id": 1, "status": "succeeded"}))]
        );
        j.close();
    }

    #[test]
    fn a_file_that_is_not_a_journal_is_refused_and_left_as_it_is() {
        let path = temp("foreign");
        std::fs::write(&path, b"not a database, but someone's notes\n".repeat(200)).unwrap();
        let before = std::fs::read(&path).unwrap();
        let e = Journal::open(&path, 10).err().unwrap().to_string();
        assert!(e.contains(&path.display().to_string()), "{e}");
        assert!(e.contains("not a cabletwin journal"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), before, "left as it is");
        let missing = path.parent().unwrap().join("no/such/dir/j.sqlite");
        let e = Journal::open(&missing, 10).err().unwrap().to_string();
        assert!(e.contains("does not exist"), "{e}");
    }

    #[test]
    fn a_second_server_on_one_journal_is_refused() {
        let path = temp("twice");
        let (j, _) = Journal::open(&path, 10).unwrap();
        let e = Journal::open(&path, 10).err().unwrap().to_string();
        assert!(e.contains("another cabletwin server"), "{e}");
        j.close();
    }

    #[test]
    fn another_schema_version_is_refused() {
        let path = temp("version");
        let (j, _) = Journal::open(&path, 10).unwrap();
        j.close();
        drop(j);
        let c = Connection::open(&path).unwrap();
        c.execute_batch("PRAGMA user_version = 99").unwrap();
        drop(c);
        let e = Journal::open(&path, 10).err().unwrap().to_string();
        assert!(e.contains("schema version 99"), "{e}");
    }

    #[test]
    fn an_open_goal_is_aborted_at_restart_with_every_status_change_kept() {
        let path = temp("restart");
        let mut g = GoalView::planned(
            vec![],
            crate::model::Frame::Reflector,
            &Default::default(),
            1.0,
            &[],
        );
        {
            let (j, r) = Journal::open(&path, 10).unwrap();
            assert_eq!(r.last_goal, 0);
            for id in 1..=3 {
                g.id = id;
                g.status = GoalStatus::Queued;
                j.goal(&g);
            }
            g.status = GoalStatus::Active;
            g.started = Some(2.0);
            j.goal(&g); // goal 3
            g.phase = Some(crate::model::Phase::Settling);
            j.goal(&g); // not a status change
            g.id = 1;
            g.status = GoalStatus::Succeeded;
            j.goal(&g);
            j.durable_blocking().unwrap();
            // Killed: no close.
            std::mem::forget(j);
        }
        let (j, r) = Journal::open_unlocked_for_test(&path);
        assert_eq!(r.last_goal, 3);
        assert_eq!(r.aborted, vec![2, 3]);
        let g3 = j.restored_goal(3).unwrap();
        assert_eq!(
            (&g3["status"], &g3["reason"]),
            (&"aborted".into(), &"server_restarted".into())
        );
        assert_eq!(g3["phase"], Value::Null);
        assert_eq!(j.restored_goal(1).unwrap()["status"], "succeeded");
        let events = j
            .read_blocking(|c| store::goal_events(c, 3))
            .unwrap()
            .unwrap();
        let statuses: Vec<_> = events.iter().map(|e| e.status.as_str()).collect();
        assert_eq!(statuses, ["queued", "active", "aborted"]);
        assert_eq!(events[1].time, Some(2.0));
        assert_eq!(events[2].reason.as_deref(), Some("server_restarted"));
        j.close();
    }

    fn record(k: u64, count: Option<u64>, path: &str) -> AuditRecord {
        AuditRecord {
            id: 0,
            time: now_rfc3339(),
            role: if count.is_some() {
                "anonymous"
            } else {
                "operator"
            }
            .into(),
            remote: "127.0.0.1".into(),
            method: "POST".into(),
            path: path.into(),
            status: if count.is_some() { 401 } else { 201 },
            summary: format!("record {k}"),
            count,
        }
    }

    #[test]
    fn refusals_counted_have_their_own_budget_in_rows_and_bytes() {
        let mut c = store::in_memory().unwrap();
        let keep = Retention {
            goals: 10,
            audit: 100,
            audit_bytes: 1 << 20,
            refusals: 50,
            refusal_bytes: 20_000,
            faults: 10,
            gains: 10,
        };
        // The operator's records, then a flood of refusals counted.
        let mut batch: Vec<Msg> = (0..80)
            .map(|k| Msg::Audit(record(k, None, "/api/goals")))
            .collect();
        store::write(&mut c, &batch, "w").unwrap();
        batch = (0..3000)
            .map(|k| Msg::Audit(record(k, Some(7), &"x".repeat(200))))
            .collect();
        store::write(&mut c, &batch, "w").unwrap();
        store::prune(&mut c, &keep, wall_ms(), KEY_WINDOW_MS).unwrap();
        let [(ops, _), (refused, refused_bytes)] = store::audit_size(&c).unwrap();
        assert_eq!(ops, 80, "every operator record kept");
        assert!(refused <= 50 && refused > 0, "{refused}");
        assert!(refused_bytes <= 20_000, "{refused_bytes}");
        // The newest refusals are the ones kept.
        let all = store::audit(&c, 0, 10_000).unwrap();
        assert_eq!(all.last().unwrap().summary, "record 2999");
        // The operator's records by bytes too: 80 rows of ~100 bytes in 4 kB.
        let small = Retention {
            audit_bytes: 4_000,
            ..keep
        };
        store::prune(&mut c, &small, wall_ms(), KEY_WINDOW_MS).unwrap();
        let [(ops, bytes), _] = store::audit_size(&c).unwrap();
        assert!(ops < 80 && ops > 0 && bytes <= 4_000, "{ops} {bytes}");
        assert_eq!(
            store::audit(&c, 0, 10_000)
                .unwrap()
                .iter()
                .rfind(|a| a.count.is_none())
                .unwrap()
                .summary,
            "record 79"
        );
    }

    #[test]
    fn a_journal_of_schema_1_is_brought_to_2() {
        let path = temp("schema1");
        let c = Connection::open(&path).unwrap();
        let v1 = store_schema_v1();
        c.execute_batch(&v1).unwrap();
        c.execute(
            "INSERT INTO audit (time, role, remote, method, path, status, summary)
             VALUES ('t', 'operator', 'r', 'POST', '/api/stop', 200, 'stop')",
            [],
        )
        .unwrap();
        drop(c);
        let (j, _) = Journal::open(&path, 10).unwrap();
        let got = j
            .read_blocking(|c| store::audit(c, 0, 10))
            .unwrap()
            .unwrap();
        assert_eq!((got.len(), got[0].count), (1, None));
        j.audit(record(1, Some(3), "/api/x"));
        j.durable_blocking().unwrap();
        let got = j
            .read_blocking(|c| store::audit(c, 0, 10))
            .unwrap()
            .unwrap();
        assert_eq!(got[1].count, Some(3));
        j.close();
    }

    /// The schema of version 1 (before the audit's `count`).
    fn store_schema_v1() -> String {
        format!(
            "BEGIN; CREATE TABLE meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
            CREATE TABLE goals (id INTEGER PRIMARY KEY, status TEXT NOT NULL, body TEXT NOT NULL);
            CREATE TABLE goal_events (seq INTEGER PRIMARY KEY AUTOINCREMENT, goal INTEGER NOT NULL,
                status TEXT NOT NULL, time REAL, wall TEXT NOT NULL, reason TEXT);
            CREATE TABLE idempotency (key TEXT PRIMARY KEY, goal INTEGER NOT NULL, wall_ms INTEGER NOT NULL);
            CREATE TABLE faults (id INTEGER PRIMARY KEY, wall TEXT NOT NULL, body TEXT NOT NULL);
            CREATE TABLE gains (seq INTEGER PRIMARY KEY AUTOINCREMENT, wall TEXT NOT NULL, body TEXT NOT NULL);
            CREATE TABLE calibrations (id INTEGER PRIMARY KEY, body TEXT NOT NULL);
            CREATE TABLE audit (id INTEGER PRIMARY KEY AUTOINCREMENT, time TEXT NOT NULL, role TEXT NOT NULL,
                remote TEXT NOT NULL, method TEXT NOT NULL, path TEXT NOT NULL, status INTEGER NOT NULL,
                summary TEXT NOT NULL);
            PRAGMA application_id = {}; PRAGMA user_version = 1; COMMIT;",
            store::APPLICATION_ID
        )
    }

    #[test]
    fn audit_records_are_numbered_and_read_oldest_first() {
        let (j, _) = Journal::in_memory().unwrap();
        for k in 0..5 {
            j.audit(AuditRecord {
                id: 0,
                time: now_rfc3339(),
                role: "operator".into(),
                remote: "127.0.0.1:1".into(),
                method: "POST".into(),
                path: "/api/stop".into(),
                status: 200,
                summary: format!("stop {k}"),
                count: None,
            });
        }
        j.durable_blocking().unwrap();
        let r = j.read_blocking(|c| store::audit(c, 2, 2)).unwrap().unwrap();
        assert_eq!(r.iter().map(|a| a.id).collect::<Vec<_>>(), vec![3, 4]);
        assert_eq!(r[0].summary, "stop 2");
        j.close();
    }
}
