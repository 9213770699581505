//! `cabletwin emulate`: the simulated plant behind the UDP protocol of
//! [`crate::plant::protocol`], so the hardware path runs without hardware.
//!
//! Once per control period (absolute deadlines, [`crate::ticker`]): drain the
//! socket and keep the newest valid command frame; while commands arrive
//! (the last one within its command timeout) apply its forces, and carry
//! out a new gripper request (each request id once) on the simulated
//! payloads; then advance the simulation one period and send a sensor
//! frame (cable lengths, tracker path lengths, the simulated time as
//! timestamp, the gripper's state) to the peer: the fixed `--peer`, or the
//! address the session's hello came from.
//!
//! Every command frame is checked against the link's session
//! ([`crate::plant::link`], under `--plant-key` or the well-known key on
//! loopback): a hello starts a session only while no session commands the
//! plant; a frame from another address, under another key or nonce, or
//! replayed, is counted (`rejected`) and never applied. Once a second with
//! any rejected, a warning is logged.
//!
//! The physics keeps real time. Where the thread wakes a period or more
//! late (a busy machine, a hypervisor taking the CPU, a stopped process),
//! it runs the periods it missed at once, on the forces the drives hold
//! (and their safe reaction where the command's timeout ran out meanwhile),
//! each period's frame sent then, as a link that held them back delivers
//! them; the commands that came meanwhile are taken at the period on time.
//! So a server's estimate, which runs on through periods without a frame,
//! meets the cell where it is, not where it froze. Up to
//! [`CATCH_UP_MAX`] periods a wake-up; beyond, the cell falls behind real
//! time, counted (`fell_behind`) and logged.
//!
//! A simulated cell that crashes ([`Crash`]: its connection point at a
//! pulley, its pendulum swung past 80°, where a real one hits its frame
//! and the simulation's numbers run off) stops there: the error is logged
//! once, the frames carry the pose it stopped in, the record ends, and the
//! stopped line says `crashed 1`.
//!
//! Short of a crash the physics never stands still. Without commands (before the first one,
//! or once the last one is older than its timeout) the drives make the
//! protocol's safe reaction ([`crate::plant::safe`]): a quick stop, then
//! they hold the cable lengths; sensor frames keep going to the last peer,
//! so a server can take over from where the cell is.
//!
//! With `--record FILE` the emulator writes its true state at 100 Hz
//! ([`Recorder`]): CSV with a header row, or JSON lines for a name ending
//! in `.jsonl` or `.json`.
//!
//! A bad link can be put in between ([`LinkFaults`]: `--loss`, `--reorder`,
//! `--duplicate`, each a probability per frame and direction): a lost
//! command leaves the drives on the last forces, a lost sensor frame leaves
//! the server without a reading that period; a reordered frame is held back
//! one period and sent (or taken) after the next; a duplicated one is sent
//! twice.

use std::io::{ErrorKind, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

use crate::model::Action;
use crate::model::SimPlant;
use crate::plant::auth::Key;
use crate::plant::crash::Crash;
use crate::plant::link::{Heard, PlantSession};
use crate::plant::protocol::{self, Decoded, GripOutcome, GripperState, SensorFrame};
use crate::plant::safe::Brakes;
use crate::ticker::Ticker;
use cabletwin_core::config::ValidConfig;
use cabletwin_core::sim::Truth;

/// What the emulated link does to frames, each a probability per frame in
/// each direction.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkFaults {
    /// The frame is lost.
    pub loss: f64,
    /// The frame arrives one period late, after the next.
    pub reorder: f64,
    /// The frame arrives twice.
    pub duplicate: f64,
}

/// A link fault's probability outside [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{flag} {value}: a probability is a number in [0, 1]")]
pub struct BadProbability {
    /// `--loss`, `--reorder` or `--duplicate`.
    pub flag: &'static str,
    /// The value given.
    pub value: f64,
}

impl LinkFaults {
    /// Checks each probability; the error names the flag.
    pub fn validate(&self) -> Result<(), BadProbability> {
        for (flag, p) in [
            ("--loss", self.loss),
            ("--reorder", self.reorder),
            ("--duplicate", self.duplicate),
        ] {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(BadProbability { flag, value: p });
            }
        }
        Ok(())
    }
}

/// Counters of an emulator run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Periods run.
    pub periods: u64,
    /// Periods the simulation advanced.
    pub stepped: u64,
    /// Valid command frames.
    pub commands: u64,
    /// Datagrams that were not valid command frames.
    pub bad: u64,
    /// Valid command frames the session refused (another address, key,
    /// nonce, or a replay): never applied.
    pub rejected: u64,
    /// Hellos heard (a new session, or its server repeating it).
    pub hellos: u64,
    /// Sensor frames sent.
    pub sent: u64,
    /// Frames the emulated link lost, held back or sent twice (both ways).
    pub lost: u64,
    /// Frames held back one period.
    pub reordered: u64,
    /// Frames sent twice.
    pub duplicated: u64,
    /// Periods run late, after a wake-up that came a period or more after
    /// its deadline (included in `periods`): the cell keeps real time.
    pub caught_up: u64,
    /// Periods past [`CATCH_UP_MAX`] of a wake-up later still, which the
    /// cell never ran: its time fell behind real time by as many.
    pub fell_behind: u64,
    /// The simulated cell left what its simulation holds ([`Crash`]) and
    /// stopped there.
    pub crashed: bool,
}

/// The most periods one late wake-up catches up (2 s at 1 kHz): the cell
/// runs through a thread's stall as hardware runs through it, but a stop
/// of the process (a debugger, `SIGSTOP`) does not come back as a burst
/// of minutes of physics and frames.
pub const CATCH_UP_MAX: u64 = 2000;

/// Options of `cabletwin emulate`.
#[derive(Debug, Clone)]
pub struct EmulateOptions {
    /// Address to listen on.
    pub listen: SocketAddr,
    /// Fixed peer to send sensor frames to (else: who sent the last command).
    pub peer: Option<SocketAddr>,
    /// The robot.
    pub config: ValidConfig,
    /// What the link does to the frames.
    pub link: LinkFaults,
    /// Where to write the true state at 100 Hz.
    pub record: Option<PathBuf>,
    /// The link's key (`--plant-key`; [`Key::well_known`] without one, on
    /// loopback only).
    pub key: Key,
}

/// The file format of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordFormat {
    /// CSV with a header row.
    Csv,
    /// One JSON object a line.
    JsonLines,
}

/// Writes the emulator's true state, one row a call: `time`, the
/// connection point and the reflector (x, y, z), the cable lengths and the
/// cable forces (tensions), metres, newtons, seconds, and the time of the
/// last command the drives took (`last_command_time`: where the server's
/// commands stopped, the moment a failure in the server or on the link
/// took effect; empty in CSV and `null` in JSON before the first). Each
/// row is flushed as written (a reader sees whole rows while the emulator
/// runs).
pub struct Recorder {
    out: std::io::BufWriter<std::fs::File>,
    format: RecordFormat,
}

/// The CSV header row of a record.
pub const RECORD_HEADER: &str = "time,connection_point_x,connection_point_y,connection_point_z,\
reflector_x,reflector_y,reflector_z,cable_length_1,cable_length_2,cable_length_3,\
cable_force_1,cable_force_2,cable_force_3,last_command_time";

impl Recorder {
    /// Creates `path` (JSON lines for `.jsonl` or `.json`, else CSV); the
    /// error names the file.
    pub fn create(path: &Path) -> Result<Self, EmulatorError> {
        let format = match path.extension().and_then(|e| e.to_str()) {
            Some("jsonl" | "json") => RecordFormat::JsonLines,
            _ => RecordFormat::Csv,
        };
        let failed = |cause| EmulatorError::Record {
            path: path.to_path_buf(),
            cause,
        };
        let file = std::fs::File::create(path).map_err(failed)?;
        let mut r = Self {
            out: std::io::BufWriter::new(file),
            format,
        };
        if format == RecordFormat::Csv {
            r.line(format_args!("{RECORD_HEADER}")).map_err(failed)?;
        }
        Ok(r)
    }

    fn line(&mut self, args: std::fmt::Arguments<'_>) -> std::io::Result<()> {
        self.out.write_fmt(args)?;
        self.out.write_all(b"\n")?;
        self.out.flush()
    }

    /// Writes one row: the truth `t` and the emulator time of the last
    /// command taken (`None` before the first).
    pub fn row(&mut self, t: &Truth, last_command: Option<f64>) -> std::io::Result<()> {
        let [p, r, l, f] = [t.connection_point, t.reflector, t.cable_lengths, t.tensions].map(Xyz);
        match self.format {
            RecordFormat::Csv => self.line(format_args!(
                "{},{p},{r},{l},{f},{}",
                t.time,
                Maybe(last_command, "")
            )),
            RecordFormat::JsonLines => self.line(format_args!(
                "{{\"time\":{},\"connection_point\":[{p}],\"reflector\":[{r}],\
                 \"cable_lengths\":[{l}],\"cable_forces\":[{f}],\
                 \"last_command_time\":{}}}",
                t.time,
                Maybe(last_command, "null")
            )),
        }
    }
}

/// A vector of a record, written `x,y,z` (a CSV row's three fields, a JSON
/// array's body).
struct Xyz(Vector3<f64>);

impl std::fmt::Display for Xyz {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{}", self.0.x, self.0.y, self.0.z)
    }
}

/// A record's number that may be missing, written as its second field
/// where it is.
struct Maybe(Option<f64>, &'static str);

impl std::fmt::Display for Maybe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(x) => write!(f, "{x}"),
            None => f.write_str(self.1),
        }
    }
}

/// Why the emulator did not start.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The record file cannot be made or written.
    #[error("--record {}: {cause}", path.display())]
    Record {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        cause: std::io::Error,
    },
    /// The socket cannot be bound.
    #[error("--listen {addr}: {cause}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// Why.
        cause: std::io::Error,
    },
}

/// A bound emulator.
pub struct Emulator {
    socket: UdpSocket,
    opts: EmulateOptions,
    recorder: Option<Recorder>,
}

impl Emulator {
    /// Binds the socket (and makes the record file, where one is asked for).
    pub fn bind(opts: EmulateOptions) -> Result<Self, EmulatorError> {
        let recorder = opts.record.as_deref().map(Recorder::create).transpose()?;
        let listen = |cause| EmulatorError::Listen {
            addr: opts.listen,
            cause,
        };
        let socket = UdpSocket::bind(opts.listen).map_err(listen)?;
        socket.set_nonblocking(true).map_err(listen)?;
        Ok(Self {
            socket,
            opts,
            recorder,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Runs until `stop` is set.
    pub fn run(mut self, stop: Arc<AtomicBool>) -> EmulatorStats {
        let cfg = &self.opts.config;
        let mut sim = SimPlant::new(cfg);
        let dt = cfg.dt();
        // The drives' own model of the cell: its true geometry and weight.
        let plant_cfg = cfg.plant();
        let geometry = plant_cfg.geometry();
        let pulleys = plant_cfg.pulley_vectors();
        let mut crash: Option<Crash> = None;
        let record_every = ((0.01 / dt).round() as u64).max(1);
        let mut recorder = self.recorder.take();
        let mut lengths: [f64; 3] = sim.truth().cable_lengths.into();
        let mut brakes = Brakes::holding(lengths);
        let mut timeout_periods = u64::MAX;
        let mut ticker = Ticker::new(Duration::from_secs_f64(dt), true);
        let mut session = PlantSession::new(self.opts.key.clone());
        let mut rejected_mark = 0u64;
        let mut last_seq: Option<u64> = None;
        let mut last_cmd_period: Option<u64> = None;
        // The emulator time of the last command taken (the record's).
        let mut last_cmd_time: Option<f64> = None;
        let mut forces = [0.0; 3];
        let mut gripper = GripperState::default();
        let mut seq = 0u64;
        let mut time = 0.0;
        let mut stats = EmulatorStats::default();
        let mut buf = [0u8; 256];
        let link = self.opts.link;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x11_4e);
        // A command held back by the link, taken next period; a sensor
        // frame held back, sent after the next.
        let mut late_command: Option<(usize, SocketAddr, [u8; 256])> = None;
        let mut late_sensor: Option<[u8; protocol::SENSOR_LEN]> = None;
        while !stop.load(Ordering::Relaxed) {
            let skipped_before = ticker.misses;
            ticker.wait();
            // The periods this thread woke too late for (the emulator never
            // calls `finish`, so its misses are those): a cell's physics and
            // drives run on through them on what they hold, each period's
            // frame sent as soon as it can be (a link that held them back),
            // and the commands that came meanwhile taken at the period on
            // time. Beyond CATCH_UP_MAX the cell falls behind, and says so.
            let skipped = ticker.misses - skipped_before;
            let catch_up = skipped.min(CATCH_UP_MAX);
            if skipped > catch_up {
                stats.fell_behind += skipped - catch_up;
                tracing::warn!(
                    periods = skipped - catch_up,
                    "the emulator's thread woke {:.0} ms late: the emulated cell falls behind \
                     real time by the periods past the {CATCH_UP_MAX} it catches up",
                    skipped as f64 * dt * 1e3
                );
            }
            stats.caught_up += catch_up;
            for behind in (0..=catch_up).rev() {
                stats.periods += 1;
                // Commands are taken at the period on time only.
                if behind == 0 {
                    let mut held_over = late_command.take();
                    loop {
                        let got = match held_over.take() {
                            Some((n, from, b)) => {
                                buf = b;
                                Ok((n, from))
                            }
                            None => self.socket.recv_from(&mut buf),
                        };
                        if let Ok((n, from)) = got {
                            if link.loss > 0.0 && rng.random_bool(link.loss) {
                                stats.lost += 1;
                                continue;
                            }
                            if late_command.is_none()
                                && link.reorder > 0.0
                                && rng.random_bool(link.reorder)
                            {
                                stats.reordered += 1;
                                late_command = Some((n, from, buf));
                                continue;
                            }
                        }
                        let commanding =
                            last_cmd_period.is_some_and(|p| stats.periods - p < timeout_periods);
                        match got {
                            Ok((n, from)) => match protocol::decode(&buf[..n]) {
                                Ok(Decoded::Command(c)) => {
                                    let heard =
                                        match session.hear(from, &buf[..n], c.sequence, commanding)
                                        {
                                            Ok(h) => h,
                                            Err(e) => {
                                                tracing::warn!("the OS's random cause: {e}");
                                                Heard::Rejected
                                            }
                                        };
                                    match heard {
                                        Heard::Rejected => stats.rejected += 1,
                                        Heard::Hello => {
                                            stats.hellos += 1;
                                            // A new session numbers afresh.
                                            if !commanding {
                                                last_seq = None;
                                            }
                                        }
                                        Heard::Command => {}
                                    }
                                    if heard == Heard::Command
                                        && protocol::is_newer(last_seq, c.sequence)
                                    {
                                        last_seq = Some(c.sequence);
                                        forces = c.forces;
                                        timeout_periods =
                                            ((c.timeout_s() / dt).round() as u64).max(1);
                                        // Each gripper request id is carried out once.
                                        if let Some(action) =
                                            c.gripper.action.filter(|_| c.gripper.id != gripper.ack)
                                        {
                                            gripper.ack = c.gripper.id;
                                            let prefer = c.gripper.prefer.map(usize::from);
                                            let done = match action {
                                                Action::Grip => sim.grip(cfg.grip_radius, prefer),
                                                Action::Release => sim.release(),
                                            };
                                            // A simulated gripper answers only with the
                                            // outcomes the protocol has codes for.
                                            gripper.outcome = GripOutcome::of(done.map(|_| ()))
                                                .unwrap_or(GripOutcome::NothingHeld);
                                            gripper.held = sim
                                                .payloads()
                                                .held()
                                                .and_then(|i| u8::try_from(i).ok());
                                        }
                                        last_cmd_period = Some(stats.periods);
                                        last_cmd_time = Some(time);
                                        stats.commands += 1;
                                    }
                                }
                                _ => stats.bad += 1,
                            },
                            Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                            Err(_) => break,
                        }
                    }
                }
                let armed = last_cmd_period.is_some_and(|p| stats.periods - p < timeout_periods);
                let truth = sim.truth();
                let now: [f64; 3] = truth.cable_lengths.into();
                let speeds = [0, 1, 2].map(|i| (now[i] - lengths[i]) / dt);
                lengths = now;
                if armed {
                    brakes.command();
                } else {
                    brakes.timeout(now, speeds);
                }
                let mass = plant_cfg.total_mass()
                    + sim
                        .payloads()
                        .held()
                        .map_or(0.0, |i| sim.payloads().mass(i));
                let weight = geometry
                    .forces_for(
                        &truth.connection_point,
                        &Vector3::new(0.0, 0.0, mass * plant_cfg.g),
                    )
                    .map_or([plant_cfg.force_min; 3], Into::into);
                let applied = brakes.forces(now, speeds, weight, dt).unwrap_or(forces);
                let stepped = crash.is_none();
                if stepped {
                    sim.apply(&Vector3::from(applied));
                    sim.step();
                    stats.stepped += 1;
                    crash = Crash::of(&sim, &pulleys);
                    if let Some(c) = crash {
                        stats.crashed = true;
                        tracing::error!(
                            time = sim.truth().time,
                            "the emulated cell {c}: its physics stops there, as a cell that \
                             hit its frame, and its frames carry that pose from now on"
                        );
                    }
                }
                time += dt;
                if let Some(r) = recorder
                    .as_mut()
                    .filter(|_| stepped && stats.periods % record_every == 0)
                {
                    if let Err(e) = r.row(&sim.truth(), last_cmd_time) {
                        tracing::warn!("--record: {e}; recording stopped");
                        recorder = None;
                    }
                }
                if stats.periods.is_multiple_of(1000) && stats.rejected > rejected_mark {
                    tracing::warn!(
                        rejected = stats.rejected,
                        "the plant link refused {} command frame(s) in the last second \
                     (another address, key, session or a replay); none applied",
                        stats.rejected - rejected_mark
                    );
                    rejected_mark = stats.rejected;
                }
                if let Some(to) = session.peer().map(|p| self.opts.peer.unwrap_or(p)) {
                    let m = sim.measure();
                    seq += 1;
                    let mut frame = SensorFrame {
                        sequence: seq,
                        timestamp: time,
                        cable_lengths: m.cable_lengths.into(),
                        tracker_paths: m.tracker_paths,
                        valid: m.valid,
                        gripper,
                        applied: if armed { last_seq.unwrap_or(0) } else { 0 },
                    }
                    .encode();
                    session.seal(&mut frame);
                    let lost = link.loss > 0.0 && rng.random_bool(link.loss);
                    let late = !lost
                        && late_sensor.is_none()
                        && link.reorder > 0.0
                        && rng.random_bool(link.reorder);
                    let twice = link.duplicate > 0.0 && rng.random_bool(link.duplicate);
                    stats.lost += u64::from(lost);
                    if late {
                        stats.reordered += 1;
                        late_sensor = Some(frame);
                    } else if !lost {
                        for _ in 0..(1 + usize::from(twice)) {
                            if self.socket.send_to(&frame, to).is_ok() {
                                stats.sent += 1;
                            }
                        }
                        stats.duplicated += u64::from(twice);
                        // The one held back arrives after this one.
                        if let Some(old) = late_sensor.take() {
                            if self.socket.send_to(&old, to).is_ok() {
                                stats.sent += 1;
                            }
                        }
                    }
                }
                if stats.periods.is_multiple_of(5000) {
                    tracing::debug!(?stats, "emulator");
                }
            }
        }
        stats
    }
}
