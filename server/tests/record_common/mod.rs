//! The emulator's record (`cabletwin emulate --record FILE.csv`) read back,
//! and what it shows of the cell after a failure: the connection point's
//! travel, the time to rest, the cable forces, the pendulum's swing; and
//! whether the move up to the failure was the one the server planned
//! ([`Approach`]).

#![allow(dead_code)]

use cabletwin_e2e::{dist, Server};

/// One row of the emulator's CSV record.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// Emulator time, s.
    pub time: f64,
    /// Connection point, m.
    pub cp: [f64; 3],
    /// Reflector, m.
    pub reflector: [f64; 3],
    /// Cable forces, N.
    pub forces: [f64; 3],
    /// Emulator time of the last command the drives took, s (`None`
    /// before the first).
    pub last_command: Option<f64>,
}

/// Every row of the record so far.
pub fn read_record(path: &std::path::Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).expect("record");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(cabletwin::plant::emulate::RECORD_HEADER),
        "header row"
    );
    lines
        .filter_map(|l| {
            let (numbers, last) = l.rsplit_once(',')?;
            let v: Vec<f64> = numbers
                .split(',')
                .map(|x| x.parse().ok())
                .collect::<Option<_>>()?;
            (v.len() == 13).then(|| Row {
                time: v[0],
                cp: [v[1], v[2], v[3]],
                reflector: [v[4], v[5], v[6]],
                forces: [v[10], v[11], v[12]],
                last_command: last.parse().ok(),
            })
        })
        .collect()
}

/// The longest the drives went without a new command between their first
/// one and `until` (emulator time), s: where it passes the command timeout
/// (50 ms) the drives made their quick stop before `until`.
pub fn longest_without_command(rows: &[Row], until: f64) -> f64 {
    rows.iter()
        .filter(|r| r.time <= until)
        .filter_map(|r| r.last_command.map(|c| r.time - c))
        .fold(0.0, f64::max)
}

/// The pendulum's angle from the vertical, rad.
pub fn swing(r: &Row) -> f64 {
    let d = [0, 1, 2].map(|i| r.reflector[i] - r.cp[i]);
    let h = (d[0] * d[0] + d[1] * d[1]).sqrt();
    h.atan2(-d[2])
}

/// What the cell did after the failure at `at` (a record row's time).
#[derive(Debug, Clone, Copy)]
pub struct After {
    /// The connection point's speed at the failure, m/s.
    pub speed: f64,
    /// Its largest distance from where it was at the failure, m.
    pub travel: f64,
    /// From the failure until it stays within 0.5 mm of where it ends, s.
    pub rest: f64,
    /// The smallest and largest cable force after the failure, N.
    pub forces: (f64, f64),
    /// The pendulum's largest swing once at rest, rad.
    pub swing: f64,
}

/// [`After`] from `rows`, the failure at `at`.
pub fn after(rows: &[Row], at: f64) -> After {
    let before: Vec<&Row> = rows.iter().filter(|r| r.time <= at).collect();
    let after: Vec<&Row> = rows.iter().filter(|r| r.time >= at).collect();
    assert!(
        after.len() > 100,
        "the physics ran on: {} rows",
        after.len()
    );
    let at_row = before.last().expect("rows before the failure");
    let b = before[before.len().saturating_sub(3)];
    let speed = dist(at_row.cp, b.cp) / (at_row.time - b.time).max(1e-9);
    let travel = after
        .iter()
        .map(|r| dist(r.cp, at_row.cp))
        .fold(0.0, f64::max);
    let end = after.last().unwrap().cp;
    let rest_at = after
        .iter()
        .rev()
        .find(|r| dist(r.cp, end) > 5e-4)
        .map_or(at, |r| r.time);
    let forces = after
        .iter()
        .flat_map(|r| r.forces)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
            (lo.min(f), hi.max(f))
        });
    let swing = after
        .iter()
        .filter(|r| r.time > rest_at)
        .map(|r| swing(r))
        .fold(0.0, f64::max);
    After {
        speed,
        travel,
        rest: rest_at - at,
        forces,
        swing,
    }
}

/// The counters of a server's `/api/timing` that [`Approach`] takes the
/// difference of.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    wall_ticks: u64,
    deadline_misses: u64,
    periods_without_frame: u64,
    commands_missed: u64,
}

impl Timing {
    /// `s`'s counters now (a server on the UDP plant).
    pub async fn of(s: &Server) -> Timing {
        let (status, t) = s.get("/api/timing").await;
        assert_eq!(status, 200, "{t}");
        let n = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("timing: {t}"));
        Timing {
            wall_ticks: n(&t["wall_ticks"]),
            deadline_misses: n(&t["deadline_misses"]),
            periods_without_frame: n(&t["link"]["periods_without_frame"]),
            commands_missed: n(&t["link"]["commands_missed"]),
        }
    }
}

/// How the move went from its start up to the failure, from the server's
/// `/api/timing` there and at the act, and the emulator's record.
#[derive(Debug, Clone, Copy, Default)]
pub struct Approach {
    /// The control loop's periods on the way.
    pub periods: u64,
    /// Its deadline misses.
    pub misses: u64,
    /// Its periods without a fresh sensor frame (the estimate on its
    /// prediction).
    pub without_frame: u64,
    /// Periods the drives held an older command than the newest sent.
    pub commands_missed: u64,
    /// The longest the drives went without a command before the failure, s.
    pub longest_without_command: f64,
}

impl Approach {
    /// The move between `start` and `act`, the failure at `at` (emulator
    /// time) in the record's `rows`.
    pub fn between(start: Timing, act: Timing, rows: &[Row], at: f64) -> Approach {
        Approach {
            periods: act.wall_ticks - start.wall_ticks,
            misses: act.deadline_misses - start.deadline_misses,
            without_frame: act.periods_without_frame - start.periods_without_frame,
            commands_missed: act.commands_missed - start.commands_missed,
            longest_without_command: longest_without_command(rows, at),
        }
    }

    /// Whether the move up to the failure was the one the server planned:
    /// its loop kept 98 % of its deadlines, three periods in four had a
    /// fresh frame and the drives took the newest command (between two
    /// clocks of 1 kHz a tenth of the periods miss one or the other where
    /// the machine is quiet), and the drives never made their own quick
    /// stop (50 ms without a command). A busy machine can spoil that: with
    /// 80-550 misses on the way this machine ran the move at 0.13 or
    /// 0.35 m/s where it is 0.28 m/s, with forces and a swing off, and what
    /// the cell does after the failure is then not the failure's alone.
    pub fn planned(&self) -> bool {
        self.misses * 50 <= self.periods
            && (self.without_frame + self.commands_missed) * 4 <= self.periods
            && self.longest_without_command < 0.05
    }
}
