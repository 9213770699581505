//! End-to-end: real-time mode (the default, spinning waits) locks the
//! process's memory, pins the control thread to its CPU and puts it under
//! SCHED_FIFO, as `/proc` shows; where the OS refuses, the server warns and
//! runs, and `--rt-strict` makes it refuse to start instead. Linux only.
#![cfg(target_os = "linux")]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::BIN;

/// Starts `BIN serve` (through `prefix`, e.g. `setpriv ...`) on a free port;
/// returns the child and its stderr file once it listens, or the exit
/// status and stderr if it stopped.
#[allow(
    clippy::zombie_processes,
    reason = "a listening child goes to the caller, who kills and waits for it"
)]
fn start(
    prefix: &[&str],
    args: &[&str],
    tag: &str,
) -> Result<(std::process::Child, String), (bool, String)> {
    let log = std::env::temp_dir().join(format!("cabletwin-rt-{tag}-{}", std::process::id()));
    let (cmd, rest) = match prefix.split_first() {
        Some((c, r)) => (*c, r.iter().copied().chain([BIN]).collect::<Vec<_>>()),
        None => (BIN, vec![]),
    };
    let mut child = Command::new(cmd)
        .args(rest)
        .args([
            "serve",
            "--journal",
            "none",
            "--listen",
            "127.0.0.1:0",
            "--speed",
            "2",
        ])
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("start");
    let mut out = child.stdout.take().unwrap();
    let listening = std::thread::spawn(move || {
        use std::io::Read;
        let mut buf = [0u8; 256];
        out.read(&mut buf).unwrap_or(0) > 0
    });
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        if listening.is_finished() {
            let up = listening.join().unwrap();
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            if up {
                return Ok((child, text));
            }
            let status = child.wait().unwrap();
            return Err((status.success(), text));
        }
        if Instant::now() >= until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{tag}: neither listening nor exited");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The control thread's id.
fn control_tid(pid: u32) -> String {
    for _ in 0..100 {
        for t in std::fs::read_dir(format!("/proc/{pid}/task"))
            .unwrap()
            .flatten()
        {
            let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
            if comm.trim() == "control" {
                return t.file_name().to_string_lossy().to_string();
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("no control thread in /proc/{pid}/task");
}

fn status_field(path: &str, key: &str) -> String {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix(key).map(|v| v.trim().to_string()))
        .unwrap_or_else(|| panic!("{key} not in {path}"))
}

#[test]
fn real_time_mode_locks_memory_and_pins_the_control_thread() {
    let Ok((mut child, log)) = start(&[], &["--rt-strict"], "strict") else {
        panic!("--rt-strict refused to start where the test runs as root")
    };
    let pid = child.id();
    let tid = control_tid(pid);
    let locked = status_field(&format!("/proc/{pid}/status"), "VmLck:");
    let kb: u64 = locked.trim_end_matches("kB").trim().parse().unwrap();
    let cpus = status_field(
        &format!("/proc/{pid}/task/{tid}/status"),
        "Cpus_allowed_list:",
    );
    // Field 41 of stat is the scheduling policy: 1 = SCHED_FIFO.
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).unwrap();
    let after_comm = stat.rsplit_once(')').unwrap().1;
    let policy: u32 = after_comm
        .split_whitespace()
        .nth(38)
        .unwrap()
        .parse()
        .unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(kb > 10_000, "memory not locked: VmLck {locked}\n{log}");
    let last = std::thread::available_parallelism().unwrap().get() - 1;
    assert_eq!(
        cpus,
        last.to_string(),
        "control thread not pinned to the last CPU"
    );
    assert_eq!(policy, 1, "control thread not under SCHED_FIFO");
}

#[test]
fn where_the_os_refuses_it_warns_or_with_rt_strict_stops() {
    // Without CAP_IPC_LOCK and CAP_SYS_NICE, mlockall of a process this size
    // exceeds RLIMIT_MEMLOCK and SCHED_FIFO is refused.
    let unprivileged = ["setpriv", "--inh-caps=-all", "--bounding-set=-all", "--"];
    let memlock = ["prlimit", "--memlock=1048576:1048576", "--"];
    let prefix: Vec<&str> = memlock.iter().chain(unprivileged.iter()).copied().collect();
    match start(&prefix, &["--rt-strict"], "refused") {
        Ok((mut c, log)) => {
            let _ = c.kill();
            panic!("--rt-strict started without the privileges:\n{log}");
        }
        Err((ok, log)) => {
            assert!(!ok, "exit status 0");
            assert!(
                log.contains("--rt-strict") && log.contains("mlockall"),
                "{log}"
            );
        }
    }
    let (mut child, _) = start(&prefix, &[], "warned").expect("runs without --rt-strict");
    std::thread::sleep(Duration::from_millis(300));
    let _ = child.kill();
    let _ = child.wait();
    let log = std::fs::read_to_string(
        std::env::temp_dir().join(format!("cabletwin-rt-warned-{}", std::process::id())),
    )
    .unwrap();
    assert!(
        log.contains("mlockall") && log.contains("SCHED_FIFO"),
        "no warning: {log}"
    );
}

#[test]
fn rt_strict_needs_real_time_mode_and_a_cpu_that_exists() {
    let err = cabletwin_e2e::serve_refused(BIN, &["--rt-strict", "--no-spin"]);
    assert!(err.contains("--no-spin"), "{err}");
    let dir = std::env::temp_dir().join(format!("cabletwin-rt-cpu-{}", std::process::id()));
    std::fs::write(&dir, "control_cpu = 4096\n").unwrap();
    let err = cabletwin_e2e::serve_refused(
        BIN,
        &["--no-spin".as_ref(), "--config".as_ref(), dir.as_os_str()],
    );
    let _ = std::fs::remove_file(&dir);
    assert!(err.contains("control_cpu") && err.contains("4096"), "{err}");
}
