//! The hardware adapter: a [`Plant`] over the UDP protocol of
//! [`crate::plant::protocol`], with the watchdog.
//!
//! The socket is non-blocking and sends to the plant's address; every
//! datagram is checked against the link's session
//! ([`crate::plant::link`]): from another address, under another key or
//! nonce, or replayed, it is counted as rejected (`rejected`) and never
//! read. When more than [`REJECT_BURST`] datagrams are rejected or bad in a
//! second, `rejecting` is set and a warning logged: a stranger on the
//! network, never a fault. `read` drains every datagram that arrived since
//! the last period, keeps the valid sensor frame with the newest sequence
//! number and returns it; when no new frame came it returns the last one
//! again until the watchdog runs out (`watchdog_periods` periods with no
//! valid frame), then [`PlantError::Silent`] and the state `Fault`. Invalid
//! datagrams are counted and otherwise ignored (they do not feed the
//! watchdog). `write` sends one command frame per period (hellos until the
//! plant's nonce is known). The last few commands sent are kept by sequence
//! number: when sensor frames in a row show the drives holding one command
//! (`applied` stays) while newer ones were sent, and then jumping over
//! those, the ones jumped over never acted, one for each period held
//! ([`Plant::missed_command`]). A command that only came late (held one
//! period, then applied) acted, and one jumped over without a held period
//! (the plant ran fewer periods than the server) had no period of its own:
//! neither is reported.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use crate::model::{Action, ActionError, Measurement};
use crate::plant::auth::Key;
use crate::plant::link::ServerSession;
use crate::plant::protocol::{self, CommandFrame, Decoded, GripRequest, SensorFrame};
use crate::plant::{Gripped, Plant, PlantError, PlantKind, PlantState};
use nalgebra::Vector3;

/// Counters of the UDP link (`GET /api/timing`'s `link`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct LinkStats {
    /// Valid sensor frames accepted.
    pub frames_ok: u64,
    /// Datagrams that failed to decode, or were not sensor frames.
    pub frames_bad: u64,
    /// Valid sensor frames dropped as not newer than one already accepted
    /// (late, reordered or repeated).
    pub frames_stale: u64,
    /// Sensor frames never seen: the gaps in the accepted sequence numbers.
    pub frames_missed: u64,
    /// Control periods without a new sensor frame (the estimator ran on
    /// its prediction).
    pub periods_without_frame: u64,
    /// Command frames sent.
    pub commands_sent: u64,
    /// Commands that never acted (lost, or overtaken by a newer one): the
    /// drives held an older one meanwhile; the next command made up the
    /// impulse.
    pub commands_missed: u64,
    /// Send errors (e.g. nobody listening).
    pub send_errors: u64,
    /// Times the loop moved its phase by half a period
    /// ([`Plant::phase_shift`]): the frames reached it by turns two in a
    /// period and none in the next, or its commands the plant likewise.
    pub phase_shifts: u64,
    /// Datagrams refused by the link's session: from another address than
    /// the plant's, a MAC that fails, another session's nonces, or a
    /// sequence number the replay window refuses. Never acted on.
    pub rejected: u64,
    /// Over the last second, more than [`REJECT_BURST`] datagrams were
    /// rejected or bad: someone else is sending to the server's link port
    /// (a warning, not a fault).
    pub rejecting: bool,
}

/// Rejected or bad datagrams in a second that make [`LinkStats::rejecting`].
pub const REJECT_BURST: u64 = 20;

/// Hardware over UDP.
pub struct UdpPlant {
    socket: UdpSocket,
    peer: SocketAddr,
    session: ServerSession,
    /// Reads so far, and `rejected + frames_bad` at the last second's end.
    reads: u64,
    refused_mark: u64,
    watchdog_periods: u32,
    /// The control period, s (the plant's clock between its frames).
    period_s: f64,
    state: PlantState,
    last: Option<SensorFrame>,
    last_seq: Option<u64>,
    periods_silent: u32,
    tx_seq: u64,
    buf: [u8; 256],
    /// The cell's payload masses, kg (the plant reports payloads by index).
    masses: Vec<f64>,
    /// The gripper request sent in every command frame until acknowledged.
    request: GripRequest,
    /// What the gripper held when the standing request was made.
    held_at_request: Option<u8>,
    /// The request whose answer is awaited (its id and action), also once
    /// withdrawn from the frames.
    awaited: Option<(u32, Action)>,
    /// The last [`SENT_KEPT`] commands sent, by sequence number modulo it.
    sent: [(u64, [f64; 3]); SENT_KEPT],
    /// What commands that never acted owed, found by the last `read`.
    missed: Option<[f64; 3]>,
    /// Sensor frames in a row, up to the last, in which the drives held the
    /// same command while a newer one had been sent.
    held_periods: u64,
    /// The frames the last drain took before its newest, oldest first,
    /// with their timestamps ([`Plant::overtaken`]): at most
    /// [`OVERTAKEN_KEPT`], the newest kept.
    overtaken: [(f64, Measurement); OVERTAKEN_KEPT],
    n_overtaken: usize,
    /// Link counters.
    pub stats: LinkStats,
    /// Reads that took two or more new frames since the loop last asked
    /// [`Plant::phase_shift`], and the counters then (reads, `frames_ok`,
    /// `commands_missed`).
    doubles: u32,
    phase_marks: (u64, u64, u64),
}

/// A phase is off where more than this share of the periods read two new
/// frames (and so others none): the frames arrive at the instant the loop
/// reads them, by turns just before and just after. Frames lost on the
/// way leave periods without one but no doubles.
pub const PHASE_DOUBLES: f64 = 0.02;

/// ... or more than this share of the commands never acted: they arrive
/// at the instant the plant takes them.
pub const PHASE_MISSED: f64 = 0.01;

/// Commands kept for [`Plant::missed_command`].
pub const SENT_KEPT: usize = 16;

/// The overtaken frames' store before any is kept.
const UNREAD: Measurement = Measurement {
    cable_lengths: Vector3::new(0.0, 0.0, 0.0),
    tracker_paths: [0.0; 4],
    valid: cabletwin_core::sensors::Validity::NONE,
};

/// Frames one read keeps beside its newest ([`Plant::overtaken`]): a loop
/// held up for more periods than this in a row is in fault at the default
/// `deadline_misses_in_a_row` (50) anyway.
pub const OVERTAKEN_KEPT: usize = 64;

impl UdpPlant {
    /// Binds an ephemeral local port for the plant at `peer`, whose cell
    /// has payloads of `masses` (kg, by index) and runs a period of
    /// `period_s`; the link's frames are sealed under `key` (the well-known
    /// key without one: loopback only, the caller's check).
    pub fn connect(
        peer: SocketAddr,
        watchdog_periods: u32,
        period_s: f64,
        masses: Vec<f64>,
        key: Key,
    ) -> std::io::Result<Self> {
        let local: SocketAddr = if peer.is_ipv4() {
            "0.0.0.0:0".parse().unwrap_or_else(|_| unreachable!())
        } else {
            "[::]:0".parse().unwrap_or_else(|_| unreachable!())
        };
        let socket = UdpSocket::bind(local)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            peer,
            session: ServerSession::new(key, peer)?,
            reads: 0,
            refused_mark: 0,
            watchdog_periods: watchdog_periods.max(1),
            period_s,
            state: PlantState::Inactive,
            last: None,
            last_seq: None,
            periods_silent: 0,
            tx_seq: 0,
            buf: [0; 256],
            masses,
            request: GripRequest::default(),
            held_at_request: None,
            awaited: None,
            sent: [(0, [0.0; 3]); SENT_KEPT],
            missed: None,
            held_periods: 0,
            overtaken: [(0.0, UNREAD); OVERTAKEN_KEPT],
            n_overtaken: 0,
            stats: LinkStats::default(),
            doubles: 0,
            phase_marks: (0, 0, 0),
        })
    }

    /// Drains the socket; returns how many new valid sensor frames arrived.
    fn drain(&mut self) -> u32 {
        let mut fresh = 0u32;
        // After a silence the plant may have restarted its sequence numbers.
        // A plant that restarted has a new nonce: say hello again.
        if self.periods_silent >= self.watchdog_periods {
            self.last_seq = None;
            self.session.restart();
        }
        self.n_overtaken = 0;
        loop {
            match self.socket.recv_from(&mut self.buf) {
                Ok((_, from)) if from != self.peer => self.stats.rejected += 1,
                Ok((n, from)) => match protocol::decode(&self.buf[..n]) {
                    Ok(Decoded::Sensor(f))
                        if !self.session.accept(from, &self.buf[..n], f.sequence) =>
                    {
                        self.stats.rejected += 1;
                    }
                    Ok(Decoded::Sensor(f)) => {
                        if protocol::is_newer(self.last_seq, f.sequence) {
                            if let Some(last) = self.last_seq.filter(|&l| f.sequence > l) {
                                self.stats.frames_missed += f.sequence - last - 1;
                            }
                            // The frame right after the last one: did the
                            // drives move on to the next command? (Two
                            // frames in one period report both.)
                            let next = self.last.filter(|_| {
                                self.last_seq.and_then(|l| l.checked_add(1)) == Some(f.sequence)
                            });
                            match next {
                                Some(before) => {
                                    if let Some(o) = self.held_over(before.applied, f.applied) {
                                        self.missed = Some(
                                            self.missed
                                                .map_or(o, |m| [0, 1, 2].map(|i| m[i] + o[i])),
                                        );
                                    }
                                }
                                None => self.held_periods = 0,
                            }
                            // A newer frame in the same drain overtakes the
                            // one before: kept for a recording of every period.
                            if let Some(before) = self.last.filter(|_| fresh > 0) {
                                if let Ok(m) = check(&before) {
                                    self.overtake(before.timestamp, m);
                                }
                            }
                            self.last_seq = Some(f.sequence);
                            self.last = Some(f);
                            self.stats.frames_ok += 1;
                            fresh += 1;
                        } else {
                            self.stats.frames_stale += 1;
                        }
                    }
                    Ok(Decoded::Command(_)) | Err(_) => self.stats.frames_bad += 1,
                },
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // ICMP port unreachable from an earlier send, and the like:
                // nothing to read this time.
                Err(_) => break,
            }
        }
        fresh
    }
}

impl UdpPlant {
    /// Keeps a frame a newer one overtook in this drain, the oldest let go
    /// where [`OVERTAKEN_KEPT`] are kept already.
    fn overtake(&mut self, time: f64, m: Measurement) {
        if self.n_overtaken == OVERTAKEN_KEPT {
            self.overtaken.copy_within(1.., 0);
            self.n_overtaken -= 1;
        }
        self.overtaken[self.n_overtaken] = (time, m);
        self.n_overtaken += 1;
    }

    /// The drives applied command `now` over the last period, `before` over
    /// the one before. The same while a newer one was sent: one more period
    /// held. A jump after periods held: the commands jumped over never
    /// acted, the first of them one for each period held, the drives on
    /// `before`'s forces meanwhile. What they owed.
    fn held_over(&mut self, before: u64, now: u64) -> Option<[f64; 3]> {
        if before == 0 || now < before {
            self.held_periods = 0;
            return None;
        }
        if now == before {
            if self.tx_seq > now {
                self.held_periods += 1;
            }
            return None;
        }
        let lost = (now - before - 1).min(std::mem::take(&mut self.held_periods));
        if lost == 0 || lost >= SENT_KEPT as u64 {
            return None;
        }
        let kept = |seq: u64| {
            let (s, f) = self.sent[(seq % SENT_KEPT as u64) as usize];
            (s == seq).then_some(Vector3::from(f))
        };
        let held = kept(before)?;
        let mut owed = Vector3::zeros();
        for seq in before + 1..=before + lost {
            owed += kept(seq)? - held;
        }
        self.stats.commands_missed += lost;
        Some(owed.into())
    }
}

fn check(f: &SensorFrame) -> Result<Measurement, PlantError> {
    const L: [&str; 3] = ["cable_lengths[0]", "cable_lengths[1]", "cable_lengths[2]"];
    const D: [&str; 4] = [
        "tracker_paths[0]",
        "tracker_paths[1]",
        "tracker_paths[2]",
        "tracker_paths[3]",
    ];
    for (i, l) in f.cable_lengths.iter().enumerate() {
        if f.valid.cables[i] && *l <= 0.0 {
            return Err(PlantError::BadData { field: L[i] });
        }
    }
    for (i, d) in f.tracker_paths.iter().enumerate() {
        if f.valid.trackers[i] && *d <= 0.0 {
            return Err(PlantError::BadData { field: D[i] });
        }
    }
    Ok(Measurement {
        cable_lengths: Vector3::from(f.cable_lengths),
        tracker_paths: f.tracker_paths,
        valid: f.valid,
    })
}

impl Plant for UdpPlant {
    fn kind(&self) -> PlantKind {
        PlantKind::Udp
    }
    fn link_stats(&self) -> Option<LinkStats> {
        Some(self.stats)
    }

    fn state(&self) -> PlantState {
        self.state
    }

    fn read(&mut self) -> Result<Measurement, PlantError> {
        self.missed = None;
        self.reads += 1;
        if self.reads.is_multiple_of(1000) {
            let refused = self.stats.rejected + self.stats.frames_bad;
            let burst = refused - self.refused_mark > REJECT_BURST;
            if burst && !self.stats.rejecting {
                tracing::warn!(
                    rejected = self.stats.rejected,
                    bad = self.stats.frames_bad,
                    "the plant link refuses datagrams from someone else: {} in the last second \
                     (another address, key, session or a replay); none acted on",
                    refused - self.refused_mark
                );
            }
            self.stats.rejecting = burst;
            self.refused_mark = refused;
        }
        let frames = self.drain();
        self.doubles = self.doubles.saturating_add(u32::from(frames >= 2));
        let fresh = frames > 0;
        if fresh {
            self.periods_silent = 0;
        } else {
            self.periods_silent = self.periods_silent.saturating_add(1);
        }
        if self.periods_silent >= self.watchdog_periods {
            // Say hello again from the next command on.
            self.session.restart();
            if self.state != PlantState::Finalized {
                self.state = PlantState::Fault;
            }
            return Err(PlantError::Silent {
                periods: self.periods_silent,
            });
        }
        let Some(frame) = self.last else {
            return Err(PlantError::NotReady);
        };
        match check(&frame) {
            // No new frame this period (lost or late on the link): the
            // estimator runs on its prediction rather than on the old
            // readings again.
            Ok(m) if !fresh && self.state == PlantState::Active => {
                self.stats.periods_without_frame += 1;
                Ok(Measurement {
                    valid: cabletwin_core::sensors::Validity::NONE,
                    ..m
                })
            }
            Ok(m) => {
                if self.state == PlantState::Inactive {
                    self.state = PlantState::Active;
                }
                Ok(m)
            }
            Err(e) => {
                self.state = PlantState::Fault;
                Err(e)
            }
        }
    }

    fn write(&mut self, forces: [f64; 3]) {
        if self.state == PlantState::Finalized || forces.iter().any(|f| !f.is_finite()) {
            return;
        }
        self.tx_seq += 1;
        self.sent[(self.tx_seq % SENT_KEPT as u64) as usize] = (self.tx_seq, forces);
        let mut frame = CommandFrame {
            sequence: self.tx_seq,
            forces,
            gripper: self.request,
            timeout_ms: protocol::DEFAULT_COMMAND_TIMEOUT_MS,
        }
        .encode();
        self.session.seal(&mut frame);
        match self.socket.send_to(&frame, self.peer) {
            Ok(_) => self.stats.commands_sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    /// In fault: no command the plant would apply. While the session is
    /// not agreed (the plant went silent, or restarted) the server says
    /// hello each period, as before (a plant never applies a hello's
    /// forces: its safe reaction goes on), so a plant that answers again
    /// finds it and `recover` can take over; once it answers, nothing.
    fn release(&mut self) {
        if !self.session.established() {
            let last = self.sent[(self.tx_seq % SENT_KEPT as u64) as usize].1;
            self.write(last);
        }
    }

    fn missed_command(&self) -> Option<[f64; 3]> {
        self.missed
    }
    /// Judged over the periods since the last call (the loop asks about
    /// once a second): with the plant sending about a frame a period, two
    /// new frames in more than [`PHASE_DOUBLES`] of them, or more than
    /// [`PHASE_MISSED`] of the commands never acted. Counted only where
    /// the loop kept its deadlines meanwhile (`on_time`): a late loop reads
    /// two frames at once whatever the phase.
    fn phase_shift(&mut self, on_time: bool) -> Option<f64> {
        let now = (self.reads, self.stats.frames_ok, self.stats.commands_missed);
        let (reads, frames, missed) = (
            (now.0 - self.phase_marks.0) as f64,
            (now.1 - self.phase_marks.1) as f64,
            (now.2 - self.phase_marks.2) as f64,
        );
        let doubles = std::mem::take(&mut self.doubles);
        self.phase_marks = now;
        let running = reads >= 500.0 && frames >= 0.9 * reads;
        let off = f64::from(doubles) > PHASE_DOUBLES * reads || missed > PHASE_MISSED * reads;
        if !(on_time && running && off) {
            return None;
        }
        self.stats.phase_shifts += 1;
        tracing::info!(
            doubles,
            commands_missed = missed,
            periods = reads,
            "the plant link's frames or commands arrive at the instant they are taken: \
             the control loop moves its phase by half a period"
        );
        Some(0.5)
    }
    /// The newest frame's timestamp, and one period on for each period
    /// since without a new frame (the readings it would have carried).
    fn readings_time(&self) -> Option<f64> {
        self.last
            .map(|f| f.timestamp + f64::from(self.periods_silent) * self.period_s)
    }

    fn overtaken(&self) -> &[(f64, Measurement)] {
        &self.overtaken[..self.n_overtaken]
    }

    fn answering(&self) -> bool {
        self.periods_silent < self.watchdog_periods
            && self.last.as_ref().is_some_and(|f| check(f).is_ok())
    }

    fn reset_fault(&mut self) -> bool {
        if self.answering() {
            self.state = PlantState::Active;
            true
        } else {
            false
        }
    }

    fn finalize(&mut self) {
        self.state = PlantState::Finalized;
    }

    fn gripper_request(
        &mut self,
        action: Action,
        _radius: f64,
        prefer: Option<usize>,
    ) -> Result<(), ActionError> {
        self.held_at_request = self.last.and_then(|f| f.gripper.held);
        // A fresh id, also past what the plant last acknowledged (it may
        // have served an earlier server run).
        let acked = self.last.map_or(0, |f| f.gripper.ack);
        self.request = GripRequest {
            id: self.request.id.max(acked).wrapping_add(1).max(1),
            action: Some(action),
            prefer: prefer.and_then(|i| u8::try_from(i).ok()),
        };
        self.awaited = Some((self.request.id, action));
        Ok(())
    }

    fn gripper_withdraw(&mut self) {
        if self.request.action.take().is_some() {
            tracing::info!(
                id = self.request.id,
                "gripper request withdrawn: the command frames no longer carry it"
            );
        }
    }

    fn gripper_done(&mut self) -> Option<Result<Gripped, ActionError>> {
        let (id, action) = self.awaited?;
        let g = self.last?.gripper;
        if g.ack != id {
            return None;
        }
        // Carried out: stop asking (the plant does each id once anyway).
        self.awaited = None;
        if self.request.id == id {
            self.request.action = None;
        }
        let mass = |i: u8| self.masses.get(usize::from(i)).copied();
        if let Some(e) = g.outcome.error() {
            return Some(Err(e));
        }
        Some(match action {
            Action::Grip => match g.held.and_then(|i| Some((i, mass(i)?))) {
                Some((i, kg)) => Ok(Gripped {
                    payload: usize::from(i),
                    carried_kg: kg,
                    position: None,
                }),
                None => Err(ActionError::UnknownPayload),
            },
            Action::Release => match self.held_at_request {
                Some(i) if mass(i).is_some() => Ok(Gripped {
                    payload: usize::from(i),
                    carried_kg: 0.0,
                    position: None,
                }),
                _ => Err(ActionError::UnknownPayload),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::protocol::GripOutcome;

    /// The fake plant's nonce.
    const NONCE: u64 = 0x5eed;

    /// A sensor frame of the fake plant, sealed in the session `p` opened
    /// (the well-known key, the fake's nonce).
    fn sealed(p: &UdpPlant, f: [u8; protocol::SENSOR_LEN]) -> [u8; protocol::SENSOR_LEN] {
        sealed_as(p, f, NONCE)
    }

    fn sealed_as(
        p: &UdpPlant,
        mut f: [u8; protocol::SENSOR_LEN],
        nonce: u64,
    ) -> [u8; protocol::SENSOR_LEN] {
        crate::plant::link::seal(&Key::well_known(), p.session.server_nonce(), nonce, &mut f);
        f
    }

    fn frame(seq: u64, l0: f64) -> [u8; protocol::SENSOR_LEN] {
        applying(seq, l0, 0)
    }

    fn applying(seq: u64, l0: f64, applied: u64) -> [u8; protocol::SENSOR_LEN] {
        SensorFrame {
            sequence: seq,
            timestamp: seq as f64 * 1e-3,
            cable_lengths: [l0, 1.2, 1.3],
            tracker_paths: [2.0, 2.1, 2.2, 2.3],
            valid: cabletwin_core::sensors::Validity::ALL,
            gripper: protocol::GripperState::default(),
            applied,
        }
        .encode()
    }

    /// Frames that reach the loop two in one period and none in the next
    /// (they arrive as it reads) ask for half a period's shift, once per
    /// window, and only where the loop kept its deadlines; a frame a period
    /// does not.
    #[test]
    fn frames_by_twos_move_the_phase() {
        let (fake, mut p) = pair(10_000);
        let mut buf = [0u8; 128];
        p.write([1.0; 3]);
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        let mut seq = 0;
        let mut send = |p: &UdpPlant| {
            seq += 1;
            fake.send_to(&sealed(p, frame(seq, 1.0)), from).unwrap();
        };
        for _ in 0..600 {
            send(&p);
            read_until_fresh(&mut p).unwrap();
        }
        assert_eq!(p.phase_shift(true), None, "a frame a period");
        for _ in 0..300 {
            send(&p);
            send(&p);
            read_until_fresh(&mut p).unwrap();
            p.read().unwrap();
        }
        assert_eq!(p.phase_shift(false), None, "the loop was late");
        for _ in 0..300 {
            send(&p);
            send(&p);
            read_until_fresh(&mut p).unwrap();
            p.read().unwrap();
        }
        assert_eq!(p.phase_shift(true), Some(0.5));
        assert_eq!(p.stats.phase_shifts, 1);
        assert_eq!(p.phase_shift(true), None, "judged anew");
    }

    /// The readings are timed by the plant's clock: the newest frame's
    /// timestamp, a period on for each period without a frame, and the
    /// newest of two frames read in one period; none before a frame.
    #[test]
    fn the_readings_are_timed_by_the_plants_clock() {
        let (fake, mut p) = pair(10_000);
        assert_eq!(p.readings_time(), None);
        let mut buf = [0u8; 128];
        p.write([1.0; 3]);
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        fake.send_to(&sealed(&p, frame(7, 1.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.readings_time(), Some(7.0 * 1e-3));
        // Two periods without a frame (the plant skipped them, or they
        // are late): the readings those would have carried.
        p.read().unwrap();
        p.read().unwrap();
        let t = p.readings_time().unwrap();
        assert!((t - 9e-3).abs() < 1e-12, "{t}");
        // Two frames in one period: the newest.
        fake.send_to(&sealed(&p, frame(8, 1.0)), from).unwrap();
        fake.send_to(&sealed(&p, frame(9, 1.0)), from).unwrap();
        for _ in 0..1000 {
            p.read().unwrap();
            if p.stats.frames_ok == 3 {
                break;
            }
        }
        assert_eq!(p.stats.frames_ok, 3);
        assert_eq!(p.readings_time(), Some(9.0 * 1e-3), "the frame's own");
    }

    /// Frames that queued while the loop was late are kept beside the
    /// newest, oldest first, with their own readings and timestamps, for a
    /// recording of every period; a read that takes one frame keeps none.
    #[test]
    fn frames_overtaken_in_one_read_are_kept_in_order() {
        let (fake, mut p) = pair(10_000);
        let mut buf = [0u8; 128];
        p.write([1.0; 3]);
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        fake.send_to(&sealed(&p, frame(7, 1.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        assert!(p.overtaken().is_empty());
        for (seq, l0) in [(8, 1.01), (9, 1.02), (10, 1.03)] {
            fake.send_to(&sealed(&p, frame(seq, l0)), from).unwrap();
        }
        // Wait until all three are there, then one read takes them.
        std::thread::sleep(std::time::Duration::from_millis(20));
        let m = p.read().unwrap();
        assert_eq!(p.stats.frames_ok, 4);
        assert_eq!(m.cable_lengths.x, 1.03);
        let kept: Vec<(f64, f64)> = p
            .overtaken()
            .iter()
            .map(|(t, m)| (*t, m.cable_lengths.x))
            .collect();
        assert_eq!(kept, [(8.0 * 1e-3, 1.01), (9.0 * 1e-3, 1.02)]);
        // The next read, nothing new: none kept.
        p.read().unwrap();
        assert!(p.overtaken().is_empty());
        // More than are kept: the newest of them.
        for seq in 11..(11 + OVERTAKEN_KEPT as u64 + 5) {
            fake.send_to(&sealed(&p, frame(seq, 1.0)), from).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        p.read().unwrap();
        let o = p.overtaken();
        assert_eq!(o.len(), OVERTAKEN_KEPT);
        let newest = 11 + OVERTAKEN_KEPT as u64 + 4;
        assert!((o[OVERTAKEN_KEPT - 1].0 - (newest - 1) as f64 * 1e-3).abs() < 1e-12);
        assert!((o[0].0 - (newest - OVERTAKEN_KEPT as u64) as f64 * 1e-3).abs() < 1e-12);
    }

    /// The drives acknowledge the command they applied: while they move on
    /// one command a period nothing is missed; commands they jump over
    /// after holding the one before never acted, and what they owed
    /// against the one held is reported, once; a command that came late
    /// (held one period, then applied) acted, and one jumped over without a
    /// period held (the plant ran fewer periods) had none of its own:
    /// neither is reported.
    #[test]
    fn a_command_the_drives_did_not_apply_is_reported() {
        let (fake, mut p) = pair(10_000);
        let force = |k: u64| [k as f64, 2.0 * k as f64, 3.0];
        let mut buf = [0u8; 128];
        let mut from = None;
        let mut reads = Vec::new();
        // Command k sent in period k; the drives apply 1, 2, 3, 3 (4 lost),
        // 5, 5, 5 (6 and 7 lost), 8, 8, 9 (9 late, applied), 11 (10
        // overtaken without a period of its own).
        let applied = [1u64, 2, 3, 3, 5, 5, 5, 8, 8, 9, 11];
        for (k, applied) in (1u64..).zip(applied) {
            p.write(force(k));
            let (_, f) = fake.recv_from(&mut buf).unwrap();
            from = Some(f);
            fake.send_to(&sealed(&p, applying(k, 1.0, applied)), f)
                .unwrap();
            read_until_fresh(&mut p).unwrap();
            reads.push(p.missed_command());
        }
        let owed = |ks: &[u64], held: u64| {
            Some(ks.iter().fold([0.0; 3], |o, &k| {
                [0, 1, 2].map(|i| o[i] + force(k)[i] - force(held)[i])
            }))
        };
        assert_eq!(reads[..4], [None, None, None, None]);
        assert_eq!(reads[4], owed(&[4], 3), "4 lost, 3 held");
        assert_eq!(reads[5..7], [None, None]);
        assert_eq!(reads[7], owed(&[6, 7], 5), "6 and 7 lost, 5 held");
        assert_eq!(reads[8..], [None, None, None], "9 late, 10 overtaken");
        assert_eq!(p.stats.commands_missed, 3);
        // A sensor frame lost in between hides what the drives did then:
        // nothing is reported from a gap.
        p.write(force(12));
        fake.recv_from(&mut buf).unwrap();
        fake.send_to(&sealed(&p, applying(13, 1.0, 11)), from.unwrap())
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.missed_command(), None);
        // A hold, then two frames read in one period: the jump past 12,
        // and one more that moves on as it should.
        p.write(force(13));
        p.write(force(14));
        fake.send_to(&sealed(&p, applying(14, 1.0, 11)), from.unwrap())
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        fake.send_to(&sealed(&p, applying(15, 1.0, 13)), from.unwrap())
            .unwrap();
        fake.send_to(&sealed(&p, applying(16, 1.0, 14)), from.unwrap())
            .unwrap();
        // (Loopback delivers before `send_to` returns: both are there.)
        let ok = p.stats.frames_ok;
        p.read().unwrap();
        assert_eq!(p.stats.frames_ok, ok + 2, "both read at once");
        assert_eq!(p.missed_command(), owed(&[12], 11), "12 lost, 11 held");
        // And none from a period without a new frame.
        assert_eq!(p.read().map(|m| m.valid.all()), Ok(false));
        assert_eq!(p.missed_command(), None);
    }

    /// A fake plant socket and a UdpPlant connected to it. Reads happen after
    /// the sends return; loopback delivery is synchronous on Linux, and each
    /// test drains with a bounded retry so it does not depend on timing.
    fn pair(watchdog: u32) -> (UdpSocket, UdpPlant) {
        let fake = UdpSocket::bind("127.0.0.1:0").unwrap();
        let plant = UdpPlant::connect(
            fake.local_addr().unwrap(),
            watchdog,
            1e-3,
            vec![0.1],
            Key::well_known(),
        )
        .unwrap();
        (fake, plant)
    }

    fn read_until_fresh(p: &mut UdpPlant) -> Result<Measurement, PlantError> {
        let heard = |s: &LinkStats| s.frames_ok + s.frames_bad + s.frames_stale + s.rejected;
        let before = heard(&p.stats);
        for _ in 0..1000 {
            let r = p.read();
            if heard(&p.stats) > before {
                return r;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        panic!("no datagram arrived");
    }

    /// The gripper request rides on every command frame until a sensor
    /// frame acknowledges its id; the outcome then names the payload.
    #[test]
    fn a_gripper_request_is_repeated_until_acknowledged() {
        let (fake, mut p) = pair(10_000);
        p.write([1.0; 3]);
        let mut buf = [0u8; 128];
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        let reply = |ack: u32, outcome, held| {
            SensorFrame {
                sequence: u64::from(ack) + 10,
                timestamp: 0.0,
                cable_lengths: [1.0, 1.2, 1.3],
                tracker_paths: [2.0, 2.1, 2.2, 2.3],
                valid: cabletwin_core::sensors::Validity::ALL,
                gripper: protocol::GripperState { ack, outcome, held },
                applied: 0,
            }
            .encode()
        };
        fake.send_to(&sealed(&p, reply(0, GripOutcome::Done, None)), from)
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        p.gripper_request(Action::Grip, 0.005, Some(0)).unwrap();
        let sent = |fake: &UdpSocket, p: &mut UdpPlant| {
            p.write([1.0; 3]);
            let mut buf = [0u8; 128];
            let (n, _) = fake.recv_from(&mut buf).unwrap();
            match protocol::decode(&buf[..n]) {
                Ok(Decoded::Command(c)) => c.gripper,
                other => panic!("{other:?}"),
            }
        };
        for _ in 0..3 {
            let g = sent(&fake, &mut p);
            assert_eq!((g.id, g.action, g.prefer), (1, Some(Action::Grip), Some(0)));
            assert_eq!(p.gripper_done(), None);
        }
        fake.send_to(&sealed(&p, reply(1, GripOutcome::Done, Some(0))), from)
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        let done = p.gripper_done().unwrap().unwrap();
        assert_eq!((done.payload, done.carried_kg), (0, 0.1));
        assert_eq!(
            sent(&fake, &mut p).action,
            None,
            "still asking after the ack"
        );
        // A release the plant refuses, with its reason.
        p.gripper_request(Action::Release, 0.005, None).unwrap();
        assert_eq!(sent(&fake, &mut p).id, 2);
        fake.send_to(&sealed(&p, reply(2, GripOutcome::NothingHeld, None)), from)
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.gripper_done(), Some(Err(ActionError::NothingHeld)));
        // Holding a payload the cell does not have is refused.
        p.gripper_request(Action::Grip, 0.005, None).unwrap();
        fake.send_to(&sealed(&p, reply(3, GripOutcome::Done, Some(7))), from)
            .unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.gripper_done(), Some(Err(ActionError::UnknownPayload)));
    }

    /// A withdrawn request leaves the command frames at once; an ack the
    /// plant had sent for it is still taken.
    #[test]
    fn a_withdrawn_gripper_request_is_no_longer_sent() {
        let (fake, mut p) = pair(10_000);
        p.write([1.0; 3]);
        let mut buf = [0u8; 128];
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        let reply = |ack: u32, held| {
            SensorFrame {
                sequence: u64::from(ack) + 10,
                timestamp: 0.0,
                cable_lengths: [1.0, 1.2, 1.3],
                tracker_paths: [2.0, 2.1, 2.2, 2.3],
                valid: cabletwin_core::sensors::Validity::ALL,
                gripper: protocol::GripperState {
                    ack,
                    outcome: GripOutcome::Done,
                    held,
                },
                applied: 0,
            }
            .encode()
        };
        fake.send_to(&sealed(&p, reply(0, None)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        let sent = |fake: &UdpSocket, p: &mut UdpPlant| {
            p.write([1.0; 3]);
            let mut buf = [0u8; 128];
            let (n, _) = fake.recv_from(&mut buf).unwrap();
            match protocol::decode(&buf[..n]) {
                Ok(Decoded::Command(c)) => c.gripper,
                other => panic!("{other:?}"),
            }
        };
        p.gripper_request(Action::Grip, 0.005, Some(0)).unwrap();
        assert_eq!(sent(&fake, &mut p).action, Some(Action::Grip));
        p.gripper_withdraw();
        for _ in 0..3 {
            let g = sent(&fake, &mut p);
            assert_eq!((g.id, g.action), (1, None), "withdrawn: not repeated");
        }
        assert_eq!(p.gripper_done(), None);
        // The plant had carried it out before it saw the withdrawal.
        fake.send_to(&sealed(&p, reply(1, Some(0))), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        let done = p.gripper_done().unwrap().unwrap();
        assert_eq!(done.payload, 0);
        assert_eq!(sent(&fake, &mut p).action, None);
    }

    #[test]
    fn newest_frame_wins_and_bad_frames_are_counted() {
        let (fake, mut p) = pair(10_000);
        assert_eq!(p.read(), Err(PlantError::NotReady));
        assert_eq!(p.state(), PlantState::Inactive);
        // Say hello so the fake knows our address.
        p.write([1.0, 2.0, 3.0]);
        let mut buf = [0u8; 128];
        let (n, from) = fake.recv_from(&mut buf).unwrap();
        assert_eq!(
            protocol::decode(&buf[..n]),
            Ok(Decoded::Command(CommandFrame {
                sequence: 1,
                forces: [1.0, 2.0, 3.0],
                gripper: GripRequest::default(),
                timeout_ms: protocol::DEFAULT_COMMAND_TIMEOUT_MS,
            }))
        );
        fake.send_to(&sealed(&p, frame(5, 1.5)), from).unwrap();
        let m = read_until_fresh(&mut p).unwrap();
        assert_eq!(m.cable_lengths[0], 1.5);
        assert_eq!(p.state(), PlantState::Active);
        // An older frame is dropped; garbage is counted as bad.
        fake.send_to(&sealed(&p, frame(4, 9.0)), from).unwrap();
        let m = read_until_fresh(&mut p).unwrap();
        assert_eq!(m.cable_lengths[0], 1.5);
        assert_eq!(p.stats.frames_stale, 1);
        fake.send_to(b"garbage", from).unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.stats.frames_bad, 1);
        // A replayed frame, one from another address, one under another
        // key: rejected, never read.
        fake.send_to(&sealed(&p, frame(5, 7.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        stranger.send_to(&sealed(&p, frame(7, 7.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        let mut forged = frame(8, 7.0);
        crate::plant::link::seal(
            &Key::generate().unwrap(),
            p.session.server_nonce(),
            NONCE,
            &mut forged,
        );
        fake.send_to(&forged, from).unwrap();
        let m = read_until_fresh(&mut p).unwrap();
        assert_eq!(m.cable_lengths[0], 1.5);
        assert_eq!(p.stats.rejected, 3);
        // A negative length is an impossible measurement: fault, named field.
        fake.send_to(&sealed(&p, frame(6, -1.0)), from).unwrap();
        assert_eq!(
            read_until_fresh(&mut p),
            Err(PlantError::BadData {
                field: "cable_lengths[0]"
            })
        );
        assert_eq!(p.state(), PlantState::Fault);
    }

    #[test]
    fn watchdog_trips_after_n_silent_periods_and_recovers_only_with_frames() {
        let (fake, mut p) = pair(3);
        p.write([1.0, 1.0, 1.0]);
        let mut buf = [0u8; 128];
        let (_, from) = fake.recv_from(&mut buf).unwrap();
        fake.send_to(&sealed(&p, frame(1, 1.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        assert_eq!(p.read().map(|m| m.cable_lengths[0]), Ok(1.0));
        assert!(p.read().is_ok());
        assert_eq!(p.read(), Err(PlantError::Silent { periods: 3 }));
        assert_eq!(p.state(), PlantState::Fault);
        assert!(!p.reset_fault());
        // After the silence the server says hello again: a replay of the
        // session's frames is refused; the plant's next one resumes it.
        p.write([1.0; 3]);
        let (n, _) = fake.recv_from(&mut buf).unwrap();
        assert_eq!(
            crate::plant::link::open(&Key::well_known(), &buf[..n]),
            Some((p.session.server_nonce(), 0)),
            "a hello"
        );
        fake.send_to(&sealed(&p, frame(1, 1.0)), from).unwrap();
        assert!(read_until_fresh(&mut p).is_err());
        assert_eq!(p.stats.rejected, 1);
        assert!(!p.answering());
        fake.send_to(&sealed(&p, frame(2, 1.0)), from).unwrap();
        read_until_fresh(&mut p).unwrap();
        assert!(p.answering());
        assert!(p.reset_fault());
        assert_eq!(p.state(), PlantState::Active);
    }
}
