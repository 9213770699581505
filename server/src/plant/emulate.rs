//! `cabletwin emulate`: the simulated plant behind the UDP protocol of
//! [`crate::plant::protocol`], so the hardware path runs without hardware.
//!
//! Once per control period (absolute deadlines, [`crate::ticker`]): drain the
//! socket and keep the newest valid command frame; while commands arrive
//! (one within the last `watchdog_periods` periods) apply its forces and
//! advance the simulation one period, and carry out a new gripper request
//! (each request id once) on the simulated payloads; then send a sensor frame
//! (cable lengths, tracker path lengths, the simulated time as timestamp, the
//! gripper's state) to the
//! peer: the fixed `--peer`, or the address the latest command came from.
//! Without commands the simulation stands still (the drives' brakes hold)
//! and sensor frames keep going to the last peer, so a server can recover.
//!
//! A bad link can be put in between ([`LinkFaults`]: `--loss`, `--reorder`,
//! `--duplicate`, each a probability per frame and direction): a lost
//! command leaves the drives on the last forces, a lost sensor frame leaves
//! the server without a reading that period; a reordered frame is held back
//! one period and sent (or taken) after the next; a duplicated one is sent
//! twice.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

use crate::pilot::Action;
use crate::pilot::SimPlant;
use crate::plant::protocol::{self, Frame, GripOutcome, GripperState, SensorFrame};
use crate::ticker::Ticker;
use cabletwin_core::config::ValidConfig;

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

impl LinkFaults {
    /// Checks each probability; the error names the flag.
    pub fn validate(&self) -> Result<(), String> {
        for (flag, p) in [
            ("--loss", self.loss),
            ("--reorder", self.reorder),
            ("--duplicate", self.duplicate),
        ] {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(format!("{flag} {p}: a probability is a number in [0, 1]"));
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
    /// Sensor frames sent.
    pub sent: u64,
    /// Frames the emulated link lost, held back or sent twice (both ways).
    pub lost: u64,
    /// Frames held back one period.
    pub reordered: u64,
    /// Frames sent twice.
    pub duplicated: u64,
}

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
}

/// A bound emulator.
pub struct Emulator {
    socket: UdpSocket,
    opts: EmulateOptions,
}

impl Emulator {
    /// Binds the socket.
    pub fn bind(opts: EmulateOptions) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(opts.listen)?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, opts })
    }

    /// The bound address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Runs until `stop` is set.
    pub fn run(self, stop: Arc<AtomicBool>) -> EmulatorStats {
        let cfg = &self.opts.config;
        let mut sim = SimPlant::new(cfg);
        let dt = cfg.dt();
        let watchdog = u64::from(cfg.watchdog_periods.max(1));
        let mut ticker = Ticker::new(Duration::from_secs_f64(dt), true);
        let mut peer = self.opts.peer;
        let mut last_seq: Option<u64> = None;
        let mut last_cmd_period: Option<u64> = None;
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
            ticker.wait();
            stats.periods += 1;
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
                    if late_command.is_none() && link.reorder > 0.0 && rng.random_bool(link.reorder)
                    {
                        stats.reordered += 1;
                        late_command = Some((n, from, buf));
                        continue;
                    }
                }
                match got {
                    Ok((n, from)) => match protocol::decode(&buf[..n]) {
                        Ok(Frame::Command(c)) => {
                            let new_client = self.opts.peer.is_none() && peer != Some(from);
                            if new_client || protocol::is_newer(last_seq, c.sequence) {
                                last_seq = Some(c.sequence);
                                forces = c.forces;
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
                                    gripper.held =
                                        sim.payloads().held().and_then(|i| u8::try_from(i).ok());
                                }
                                last_cmd_period = Some(stats.periods);
                                stats.commands += 1;
                                if self.opts.peer.is_none() {
                                    peer = Some(from);
                                }
                            }
                        }
                        _ => stats.bad += 1,
                    },
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(_) => break,
                }
            }
            let armed = last_cmd_period.is_some_and(|p| stats.periods - p < watchdog);
            if armed {
                sim.apply(&Vector3::from(forces));
                sim.step();
                time += dt;
                stats.stepped += 1;
            }
            if let Some(to) = peer {
                let m = sim.measure();
                seq += 1;
                let frame = SensorFrame {
                    sequence: seq,
                    timestamp: time,
                    cable_lengths: m.cable_lengths.into(),
                    tracker_paths: m.tracker_paths,
                    valid: m.valid,
                    gripper,
                    applied: if armed { last_seq.unwrap_or(0) } else { 0 },
                }
                .encode();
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
        stats
    }
}
