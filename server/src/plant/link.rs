//! The plant link's sessions: every frame carries the session's two nonces
//! and a MAC under the pre-shared key ([`crate::plant::auth`]); each side
//! pins the other's address and keeps a replay window.
//!
//! # The session
//!
//! - The server draws a random, non-zero 64-bit `server_nonce` when it
//!   opens the link. Until it knows the plant's nonce its command frames
//!   carry `plant_nonce = 0`: they are **hellos**. A plant never applies a
//!   hello's forces (a hello can be a replay: it proves nothing fresh).
//! - A plant takes a hello as a new session when no session is commanding
//!   it (no session command within the command timeout) and when it has
//!   not served that `server_nonce` before (a replayed hello of an earlier
//!   run is refused). It draws its own random, non-zero `plant_nonce`,
//!   pins the hello's source address as the server's, and from then on
//!   seals its sensor frames with both nonces.
//! - The server takes the first sensor frame that carries its own
//!   `server_nonce` and verifies, from the plant's address, and adopts its
//!   `plant_nonce` (one it has not adopted before in this run); from then on
//!   its command frames carry both nonces and the plant applies them.
//! - A frame is taken only when its MAC verifies, its nonces are the
//!   session's, it comes from the pinned address, and its sequence number
//!   passes the session's replay window ([`crate::plant::auth::ReplayWindow`]:
//!   each number once, at most 64 below the newest). Anything else is
//!   counted as rejected and never acted on. A replayed frame of an earlier
//!   session fails the nonces; one of this session fails the window.
//! - When the plant goes silent for the watchdog, the server goes back to
//!   hellos (a plant that restarted draws a new nonce).
//!
//! # Without a key
//!
//! Allowed on loopback only: the frames keep the same layout and are sealed
//! under the well-known key ([`crate::plant::auth::Key::well_known`], 32
//! zero bytes). That authenticates nothing (anyone can compute it), but it
//! keeps one frame layout and one code path for hardware to implement and
//! tests to cover, and the nonces and pinning still keep two servers on one
//! machine from commanding one emulator by mistake.

use std::net::SocketAddr;

use crate::plant::auth::{Key, ReplayWindow, TAG_LEN};
use crate::plant::protocol::TRAILER_LEN;

/// Writes the nonces into `frame`'s trailer (its last [`TRAILER_LEN`]
/// bytes) and the MAC of everything before the MAC into its last
/// [`TAG_LEN`] bytes.
pub fn seal(key: &Key, server_nonce: u64, plant_nonce: u64, frame: &mut [u8]) {
    let n = frame.len();
    frame[n - TRAILER_LEN..n - TRAILER_LEN + 8].copy_from_slice(&server_nonce.to_le_bytes());
    frame[n - TRAILER_LEN + 8..n - TAG_LEN].copy_from_slice(&plant_nonce.to_le_bytes());
    let tag = key.tag(&frame[..n - TAG_LEN]);
    frame[n - TAG_LEN..].copy_from_slice(&tag);
}

/// The nonces `(server, plant)` of a frame whose MAC verifies under `key`.
pub fn open(key: &Key, frame: &[u8]) -> Option<(u64, u64)> {
    let n = frame.len();
    if n < TRAILER_LEN || !key.verify(&frame[..n - TAG_LEN], &frame[n - TAG_LEN..]) {
        return None;
    }
    let u64_at = |o: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&frame[o..o + 8]);
        u64::from_le_bytes(b)
    };
    Some((u64_at(n - TRAILER_LEN), u64_at(n - TRAILER_LEN + 8)))
}

/// A random non-zero nonce from the OS.
pub fn fresh_nonce() -> std::io::Result<u64> {
    loop {
        let mut b = [0u8; 8];
        getrandom::fill(&mut b).map_err(std::io::Error::other)?;
        let n = u64::from_le_bytes(b);
        if n != 0 {
            return Ok(n);
        }
    }
}

/// Nonces a side remembers having used, to refuse a replayed session.
const REMEMBERED: usize = 16;

#[derive(Debug, Clone, Copy)]
struct Used {
    nonces: [u64; REMEMBERED],
    next: usize,
}

impl Used {
    fn new() -> Self {
        Self {
            nonces: [0; REMEMBERED],
            next: 0,
        }
    }
    fn contains(&self, n: u64) -> bool {
        self.nonces.contains(&n)
    }
    fn push(&mut self, n: u64) {
        self.nonces[self.next] = n;
        self.next = (self.next + 1) % REMEMBERED;
    }
}

/// The server's side of the link's session.
#[derive(Debug)]
pub struct ServerSession {
    key: Key,
    peer: SocketAddr,
    server_nonce: u64,
    plant_nonce: Option<u64>,
    /// Commands are hellos (no plant nonce yet, or the plant went silent).
    hello: bool,
    window: ReplayWindow,
    adopted: Used,
}

impl ServerSession {
    /// A session with the plant at `peer` under `key`, with a fresh nonce.
    pub fn new(key: Key, peer: SocketAddr) -> std::io::Result<Self> {
        Ok(Self {
            key,
            peer,
            server_nonce: fresh_nonce()?,
            plant_nonce: None,
            hello: true,
            window: ReplayWindow::default(),
            adopted: Used::new(),
        })
    }

    /// Seals a command frame (a hello until the plant's nonce is known).
    pub fn seal(&self, frame: &mut [u8]) {
        seal(
            &self.key,
            self.server_nonce,
            if self.hello {
                0
            } else {
                self.plant_nonce.unwrap_or(0)
            },
            frame,
        );
    }

    /// Whether a decoded sensor frame `bytes` with sequence `seq` from
    /// `from` belongs to the session (and is taken by its replay window).
    pub fn accept(&mut self, from: SocketAddr, bytes: &[u8], seq: u64) -> bool {
        if from != self.peer {
            return false;
        }
        let Some((sn, pn)) = open(&self.key, bytes) else {
            return false;
        };
        if sn != self.server_nonce || pn == 0 {
            return false;
        }
        if self.plant_nonce == Some(pn) {
            let taken = self.window.accept(seq);
            self.hello &= !taken;
            return taken;
        }
        // A new plant nonce only while saying hello, and never one this run
        // had before (a replay of an older session).
        if !self.hello || self.adopted.contains(pn) {
            return false;
        }
        self.plant_nonce = Some(pn);
        self.adopted.push(pn);
        self.window = ReplayWindow::default();
        self.hello = false;
        self.window.accept(seq)
    }

    /// The plant went silent: say hello again. The same session resumes if
    /// the plant answers under its nonce (its replay window kept); a
    /// restarted plant answers with a new one.
    pub fn restart(&mut self) {
        self.hello = true;
    }

    /// The server's nonce of this run.
    pub fn server_nonce(&self) -> u64 {
        self.server_nonce
    }

    /// Whether the plant's nonce is known (commands are no hellos).
    pub fn established(&self) -> bool {
        !self.hello
    }
}

/// What a plant makes of a command frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// The session's command: apply it.
    Command,
    /// A hello (a new session, or the session's server repeating it): no
    /// forces to apply.
    Hello,
    /// Not the session's: counted, never acted on.
    Rejected,
}

/// The plant's side of the link's session.
#[derive(Debug)]
pub struct PlantSession {
    key: Key,
    server_nonce: Option<u64>,
    plant_nonce: u64,
    peer: Option<SocketAddr>,
    window: ReplayWindow,
    served: Used,
}

impl PlantSession {
    /// No session yet, under `key`.
    pub fn new(key: Key) -> Self {
        Self {
            key,
            server_nonce: None,
            plant_nonce: 0,
            peer: None,
            window: ReplayWindow::default(),
            served: Used::new(),
        }
    }

    /// The server's address, once a hello was taken.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// What to make of a decoded command frame `bytes` with sequence `seq`
    /// from `from`; `commanding`: whether the session applied a command
    /// within the command timeout (then no new hello is taken).
    pub fn hear(
        &mut self,
        from: SocketAddr,
        bytes: &[u8],
        seq: u64,
        commanding: bool,
    ) -> std::io::Result<Heard> {
        let Some((sn, pn)) = open(&self.key, bytes) else {
            return Ok(Heard::Rejected);
        };
        if self.server_nonce == Some(sn) && self.peer == Some(from) {
            return Ok(if pn == 0 {
                Heard::Hello
            } else if pn == self.plant_nonce && self.window.accept(seq) {
                Heard::Command
            } else {
                Heard::Rejected
            });
        }
        if pn != 0 || commanding || self.served.contains(sn) {
            return Ok(Heard::Rejected);
        }
        self.plant_nonce = fresh_nonce()?;
        self.server_nonce = Some(sn);
        self.served.push(sn);
        self.peer = Some(from);
        self.window = ReplayWindow::default();
        Ok(Heard::Hello)
    }

    /// Seals a sensor frame with the session's nonces; `false` without a
    /// session (nothing to send).
    pub fn seal(&self, frame: &mut [u8]) -> bool {
        match self.server_nonce {
            Some(sn) => {
                seal(&self.key, sn, self.plant_nonce, frame);
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    /// A hello, the plant's answer, commands; then each attack the link
    /// must hold against: another address, a replay, a wrong key, an old
    /// session's hello, a stranger's hello while commanded.
    #[test]
    fn a_session_takes_only_its_own_frames() {
        let key = Key::well_known();
        let server_at = addr(1000);
        let plant_at = addr(2000);
        let mut server = ServerSession::new(key.clone(), plant_at).unwrap();
        let mut plant = PlantSession::new(key.clone());
        let mut cmd = [0u8; 80];
        cmd[8] = 1;
        server.seal(&mut cmd);
        assert_eq!(plant.hear(server_at, &cmd, 1, false).unwrap(), Heard::Hello);
        assert_eq!(plant.peer(), Some(server_at));
        // The same hello again: still a hello, nothing to apply.
        assert_eq!(plant.hear(server_at, &cmd, 1, false).unwrap(), Heard::Hello);
        let mut sensor = [0u8; 128];
        assert!(plant.seal(&mut sensor));
        assert!(!server.accept(addr(2001), &sensor, 1), "another address");
        assert!(server.accept(plant_at, &sensor, 1));
        assert!(!server.accept(plant_at, &sensor, 1), "replayed");
        assert!(server.established());
        let mut c2 = [0u8; 80];
        server.seal(&mut c2);
        assert_eq!(
            plant.hear(server_at, &c2, 2, false).unwrap(),
            Heard::Command
        );
        assert_eq!(
            plant.hear(server_at, &c2, 2, true).unwrap(),
            Heard::Rejected
        );
        assert_eq!(
            plant.hear(addr(1001), &c2, 3, true).unwrap(),
            Heard::Rejected
        );
        let mut forged = c2;
        seal(&Key::generate().unwrap(), 0, 0, &mut forged);
        assert_eq!(
            plant.hear(server_at, &forged, 4, true).unwrap(),
            Heard::Rejected,
            "another key"
        );
        // A stranger's hello while the session commands: refused.
        let other = ServerSession::new(key.clone(), plant_at).unwrap();
        let mut h = [0u8; 80];
        other.seal(&mut h);
        assert_eq!(
            plant.hear(addr(3000), &h, 1, true).unwrap(),
            Heard::Rejected
        );
        // Once the session is silent the new server's hello is taken; the
        // old session's hello, replayed, is not.
        assert_eq!(plant.hear(addr(3000), &h, 1, false).unwrap(), Heard::Hello);
        assert_eq!(
            plant.hear(addr(4000), &cmd, 1, false).unwrap(),
            Heard::Rejected
        );
        // The old server's commands are refused by the new session.
        assert_eq!(
            plant.hear(server_at, &c2, 9, false).unwrap(),
            Heard::Rejected
        );
        // After a silence the server says hello again; the plant's old
        // frames stay refused, its new ones resume the session.
        server.restart();
        assert!(!server.established());
        assert!(
            !server.accept(plant_at, &sensor, 1),
            "replayed after a silence"
        );
        assert!(server.accept(plant_at, &sensor, 5));
        assert!(server.established());
    }
}
