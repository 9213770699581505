//! The hardware protocol: small, versioned, little-endian UDP frames between
//! the control server and a plant (the real robot's drive computer, or
//! `cabletwin emulate`).
//!
//! # Wire format, version 5
//!
//! Version 2 added the gripper to version 1's frames (8 bytes at the end of
//! each); version 3 says in the sensor frame which readings are there (a
//! byte that was reserved); version 4 adds to the sensor frame the command
//! the drives applied (8 bytes at its end: 96 bytes); version 5 gives the
//! command frame its command timeout (two bytes that were reserved) and the
//! plant a safe reaction (see Rules) and every frame a 32-byte trailer:
//! the session's two nonces and a MAC ([`crate::plant::link`]: the hello,
//! the MAC, the replay window, the pinned addresses). A frame of another
//! version is refused with the version named.
//!
//! One frame per UDP datagram. All integers and floats are little-endian;
//! floats are IEEE 754 binary64. Every frame starts with the same 16-byte
//! header:
//!
//! | offset | size | field | value |
//! | --- | --- | --- | --- |
//! | 0 | 4 | magic | ASCII `CTWN` (`0x43 0x54 0x57 0x4e`) |
//! | 4 | 1 | version | `5` |
//! | 5 | 1 | kind | `1` = sensor frame, `2` = command frame |
//! | 6 | 2 | reserved | `0` (a receiver ignores it; a sender writes 0) |
//! | 8 | 8 | sequence | `u64`, incremented by one per frame by its sender |
//!
//! Every frame ends with the same 32-byte trailer, at offset `len - 32`:
//!
//! | offset | size | field | value |
//! | --- | --- | --- | --- |
//! | len − 32 | 8 | server nonce | `u64`, the server's random nonce of the session |
//! | len − 24 | 8 | plant nonce | `u64`, the plant's random nonce of the session (`0` in a hello) |
//! | len − 16 | 16 | MAC | the first 16 bytes of HMAC-SHA-256 under the pre-shared key over bytes `0 .. len − 16` |
//!
//! **Sensor frame** (`kind = 1`, plant → server, 128 bytes: 96 and the
//! trailer):
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 16 | 8 | timestamp: the plant's clock, seconds (`f64`) |
//! | 24 | 24 | cable lengths `l_1, l_2, l_3`, metres (3 × `f64`) |
//! | 48 | 32 | laser tracker beam path lengths `d_1 .. d_4`, metres (4 × `f64`) |
//! | 80 | 4 | gripper ack: the id of the last gripper request carried out (`u32`, 0: none yet) |
//! | 84 | 1 | its outcome: `0` done, `1` nothing to grip, `2` already holding, `3` nothing held |
//! | 85 | 1 | held: index of the payload the gripper holds in the cell's list, `255` none |
//! | 86 | 1 | valid: bit `i` (0-2) set when encoder `i`'s length is there, bit `3 + j` (3-6) when tracker `j` has its beam; bit 7 `0` |
//! | 87 | 1 | reserved, `0` |
//! | 88 | 8 | applied: the sequence number of the command frame whose forces the drives held over the period that ended with these readings (`u64`, 0: none yet) |
//!
//! A reading whose bit is clear means nothing (it may hold anything, NaN
//! included); the server's estimator leaves it out (`no_beam` / `missing`).
//!
//! `applied` lets the server tell a command that never acted: the drives
//! held the one before for a period (it stays) and then jumped past it;
//! the server's next command makes up the impulse the drives missed
//! (`Controller::make_up` in `cabletwin-core`, the rule in
//! [`crate::plant::udp`]).
//!
//! **Command frame** (`kind = 2`, server → plant, 80 bytes: 48 and the
//! trailer):
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 16 | 24 | cable forces `F_1, F_2, F_3`, newtons (3 × `f64`) |
//! | 40 | 4 | gripper request id (`u32`, 0: none ever); one more for each new request |
//! | 44 | 1 | its action: `0` none, `1` grip, `2` release |
//! | 45 | 1 | for a grip, the payload the server expects (index, `255`: the nearest in reach) |
//! | 46 | 2 | command timeout, ms (`u16`; `0`: [`DEFAULT_COMMAND_TIMEOUT_MS`], 50 ms) |
//!
//! The server repeats a request in every command frame until a sensor
//! frame acknowledges its id (a lost frame loses nothing); the plant carries
//! out each id once, and reports what the gripper holds in every frame. The
//! payload indices are those of the cell the server and the plant are
//! configured with (the same `[[payloads]]`).
//!
//! # Rules
//!
//! - A datagram whose length is not exactly the size of its kind, whose magic,
//!   version or kind is unknown, or that carries a NaN or an infinity (in a
//!   reading its valid bit says is there) is rejected whole ([`DecodeError`]);
//!   a receiver never acts on part of a frame.
//! - The server sends one command frame per control period. The plant sends one
//!   sensor frame per control period to the address the latest valid command
//!   session's hello came from (or to a fixed peer it was configured with).
//! - A receiver takes a frame only when its trailer verifies and it is the
//!   session's ([`crate::plant::link`]); of those it keeps the one with the
//!   highest sequence number it has seen and drops older ones (UDP may
//!   reorder). A restarted sender starts a new session (a new nonce).
//! - A plant that receives no valid command frame for the command timeout
//!   the last one asked for makes its safe reaction ([`crate::plant::safe`]):
//!   a quick stop (each cable's speed ramps linearly to rest, all together,
//!   the fastest at [`QUICK_STOP_DECEL`]), then it holds the cable lengths
//!   (the brakes); a plant before its first command holds them too. The
//!   next valid command frame ends it: the server takes over from where
//!   the cell is. The server's watchdog puts it in `fault` when no valid
//!   sensor frame arrives for `watchdog_periods` control periods.
//!
//! Encoding writes into fixed-size arrays and decoding reads from a borrowed
//! slice: neither allocates, so both run on the control thread.

use thiserror::Error;

use crate::model::ActionError;
use cabletwin_core::sensors::Validity;

/// The four magic bytes at the start of every frame.
pub const MAGIC: [u8; 4] = *b"CTWN";
/// The protocol version this module speaks.
pub const VERSION: u8 = 5;
/// Size of the common header.
pub const HEADER_LEN: usize = 16;
/// Size of the trailer every frame ends with: the session's server nonce
/// and plant nonce (2 × `u64`) and the MAC ([`crate::plant::auth::TAG_LEN`]).
pub const TRAILER_LEN: usize = 8 + 8 + crate::plant::auth::TAG_LEN;
/// Size of a sensor frame.
pub const SENSOR_LEN: usize = HEADER_LEN + 8 + 3 * 8 + 4 * 8 + 8 + 8 + TRAILER_LEN;
/// Size of a command frame.
pub const COMMAND_LEN: usize = HEADER_LEN + 3 * 8 + 8 + TRAILER_LEN;
/// The largest frame of this version (a receive buffer of this size suffices;
/// receivers use a larger one to detect oversized datagrams).
pub const MAX_FRAME_LEN: usize = SENSOR_LEN;
/// A sequence number this much below the last one means the sender restarted.
pub const SEQUENCE_RESTART_WINDOW: u64 = 1000;
/// The command timeout a command frame asks for when its field is 0, ms.
pub const DEFAULT_COMMAND_TIMEOUT_MS: u16 = 50;
/// The quick stop's ramp: each winch's cable speed falls at this rate
/// (m/s²) or slower, all three reaching rest together.
pub const QUICK_STOP_DECEL: f64 = 5.0;

/// Frame kind byte of a sensor frame.
pub const KIND_SENSOR: u8 = 1;
/// Frame kind byte of a command frame.
pub const KIND_COMMAND: u8 = 2;

/// What became of a gripper request (sensor frame byte 84).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GripOutcome {
    /// Carried out.
    #[default]
    Done,
    /// A grip found no payload in reach.
    NothingToGrip,
    /// A grip while holding one.
    AlreadyHolding,
    /// A release while holding nothing.
    NothingHeld,
}

impl GripOutcome {
    /// The code of a gripper action's result; `None` for the errors the
    /// protocol has no code for (no gripper, an unknown payload: the
    /// server's own findings, never a plant's answer).
    pub fn of(result: Result<(), ActionError>) -> Option<Self> {
        match result {
            Ok(()) => Some(Self::Done),
            Err(ActionError::NothingToGrip) => Some(Self::NothingToGrip),
            Err(ActionError::AlreadyHolding) => Some(Self::AlreadyHolding),
            Err(ActionError::NothingHeld) => Some(Self::NothingHeld),
            Err(ActionError::NoGripper | ActionError::UnknownPayload) => None,
        }
    }

    /// The error a refused request stands for (`None`: done).
    pub fn error(self) -> Option<ActionError> {
        match self {
            Self::Done => None,
            Self::NothingToGrip => Some(ActionError::NothingToGrip),
            Self::AlreadyHolding => Some(ActionError::AlreadyHolding),
            Self::NothingHeld => Some(ActionError::NothingHeld),
        }
    }
}

/// The gripper as the plant reports it in each sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GripperState {
    /// Id of the last request carried out (0: none yet).
    pub ack: u32,
    /// Its outcome.
    pub outcome: GripOutcome,
    /// Index of the held payload.
    pub held: Option<u8>,
}

/// A gripper request in a command frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GripRequest {
    /// Request id (0: none ever).
    pub id: u32,
    /// `None`: no request.
    pub action: Option<crate::model::Action>,
    /// For a grip, the payload the server expects.
    pub prefer: Option<u8>,
}

/// Plant → server: what the robot measured at `timestamp`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// Sender's sequence number.
    pub sequence: u64,
    /// Plant clock, seconds.
    pub timestamp: f64,
    /// Cable lengths, metres.
    pub cable_lengths: [f64; 3],
    /// Laser tracker beam path lengths, metres.
    pub tracker_paths: [f64; 4],
    /// Which readings are there.
    pub valid: Validity,
    /// The gripper.
    pub gripper: GripperState,
    /// Sequence number of the command whose forces the drives held over the
    /// period that ended with these readings (0: none yet).
    pub applied: u64,
}

/// The valid byte of a sensor frame.
pub fn valid_bits(v: &Validity) -> u8 {
    let mut b = 0u8;
    for (i, ok) in v.cables.iter().enumerate() {
        b |= u8::from(*ok) << i;
    }
    for (j, ok) in v.trackers.iter().enumerate() {
        b |= u8::from(*ok) << (3 + j);
    }
    b
}

/// The readings a valid byte says are there.
pub fn validity(b: u8) -> Validity {
    Validity {
        cables: [0, 1, 2].map(|i| b & (1 << i) != 0),
        trackers: [0, 1, 2, 3].map(|j| b & (1 << (3 + j)) != 0),
    }
}

/// Server → plant: the cable forces to apply from now on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFrame {
    /// Sender's sequence number.
    pub sequence: u64,
    /// Cable forces, newtons.
    pub forces: [f64; 3],
    /// The gripper request standing.
    pub gripper: GripRequest,
    /// After this long without a valid command frame, ms, the plant makes
    /// its safe reaction (0: [`DEFAULT_COMMAND_TIMEOUT_MS`]).
    pub timeout_ms: u16,
}

impl CommandFrame {
    /// The command timeout this frame asks for, s.
    pub fn timeout_s(&self) -> f64 {
        let ms = if self.timeout_ms == 0 {
            DEFAULT_COMMAND_TIMEOUT_MS
        } else {
            self.timeout_ms
        };
        f64::from(ms) * 1e-3
    }
}

/// A decoded frame of either kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    /// A sensor frame.
    Sensor(SensorFrame),
    /// A command frame.
    Command(CommandFrame),
}

/// Why a datagram is not a valid frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Shorter than the header.
    #[error("datagram of {len} bytes is shorter than the {HEADER_LEN}-byte header")]
    TooShort {
        /// Bytes received.
        len: usize,
    },
    /// The first four bytes are not [`MAGIC`].
    #[error("bad magic {found:02x?} (expected \"CTWN\")")]
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// A protocol version this build does not speak.
    #[error("unsupported protocol version {found} (this build speaks {VERSION})")]
    UnsupportedVersion {
        /// The version byte found.
        found: u8,
    },
    /// A kind byte that is neither sensor nor command.
    #[error("unknown frame kind {found}")]
    UnknownKind {
        /// The kind byte found.
        found: u8,
    },
    /// The length does not match the frame kind.
    #[error("{kind} frame of {len} bytes (expected {expected})")]
    WrongLength {
        /// `"sensor"` or `"command"`.
        kind: &'static str,
        /// Bytes received.
        len: usize,
        /// Bytes expected for that kind.
        expected: usize,
    },
    /// A field holds NaN or an infinity.
    #[error("non-finite value in field {field}")]
    NonFinite {
        /// The field's name.
        field: &'static str,
    },
    /// A byte field holds a value it cannot have.
    #[error("field {field} holds {value}, not one of its values")]
    BadValue {
        /// The field's name.
        field: &'static str,
        /// The byte found.
        value: u8,
    },
}

fn header(kind: u8, sequence: u64, out: &mut [u8]) {
    out[0..4].copy_from_slice(&MAGIC);
    out[4] = VERSION;
    out[5] = kind;
    out[6] = 0;
    out[7] = 0;
    out[8..16].copy_from_slice(&sequence.to_le_bytes());
}

fn put_f64s(values: &[f64], out: &mut [u8]) {
    for (v, chunk) in values.iter().zip(out.chunks_exact_mut(8)) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

fn get_f64(bytes: &[u8], offset: usize, field: &'static str) -> Result<f64, DecodeError> {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[offset..offset + 8]);
    let v = f64::from_le_bytes(b);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::NonFinite { field })
    }
}

impl SensorFrame {
    /// Encodes the frame. Non-finite values are encoded as they are (the
    /// receiver rejects them); a well-behaved plant never sends them.
    pub fn encode(&self) -> [u8; SENSOR_LEN] {
        let mut out = [0u8; SENSOR_LEN];
        header(KIND_SENSOR, self.sequence, &mut out);
        put_f64s(&[self.timestamp], &mut out[16..24]);
        put_f64s(&self.cable_lengths, &mut out[24..48]);
        put_f64s(&self.tracker_paths, &mut out[48..80]);
        let g = &self.gripper;
        out[80..84].copy_from_slice(&g.ack.to_le_bytes());
        out[84] = match g.outcome {
            GripOutcome::Done => 0,
            GripOutcome::NothingToGrip => 1,
            GripOutcome::AlreadyHolding => 2,
            GripOutcome::NothingHeld => 3,
        };
        out[85] = g.held.unwrap_or(NONE);
        out[86] = valid_bits(&self.valid);
        out[88..96].copy_from_slice(&self.applied.to_le_bytes());
        out
    }
}

/// The byte for "no payload".
pub const NONE: u8 = 255;

impl CommandFrame {
    /// Encodes the frame.
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let mut out = [0u8; COMMAND_LEN];
        header(KIND_COMMAND, self.sequence, &mut out);
        put_f64s(&self.forces, &mut out[16..40]);
        let g = &self.gripper;
        out[40..44].copy_from_slice(&g.id.to_le_bytes());
        out[44] = match g.action {
            None => 0,
            Some(crate::model::Action::Grip) => 1,
            Some(crate::model::Action::Release) => 2,
        };
        out[45] = g.prefer.unwrap_or(NONE);
        out[46..48].copy_from_slice(&self.timeout_ms.to_le_bytes());
        out
    }
}

fn get_u64(bytes: &[u8], offset: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[offset..offset + 8]);
    u64::from_le_bytes(b)
}

fn get_u32(bytes: &[u8], offset: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[offset..offset + 4]);
    u32::from_le_bytes(b)
}

fn index(byte: u8) -> Option<u8> {
    (byte != NONE).then_some(byte)
}

/// Decodes one datagram: checks length, magic, version, kind and that every
/// number is finite. Never panics, never allocates.
pub fn decode(bytes: &[u8]) -> Result<Decoded, DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::TooShort { len: bytes.len() });
    }
    let mut magic = [0u8; 4];
    magic.copy_from_slice(&bytes[0..4]);
    if magic != MAGIC {
        return Err(DecodeError::BadMagic { found: magic });
    }
    if bytes[4] != VERSION {
        return Err(DecodeError::UnsupportedVersion { found: bytes[4] });
    }
    let mut seq = [0u8; 8];
    seq.copy_from_slice(&bytes[8..16]);
    let sequence = u64::from_le_bytes(seq);
    match bytes[5] {
        KIND_SENSOR => {
            if bytes.len() != SENSOR_LEN {
                return Err(DecodeError::WrongLength {
                    kind: "sensor",
                    len: bytes.len(),
                    expected: SENSOR_LEN,
                });
            }
            const LENGTHS: [&str; 3] = ["cable_lengths[0]", "cable_lengths[1]", "cable_lengths[2]"];
            const PATHS: [&str; 4] = [
                "tracker_paths[0]",
                "tracker_paths[1]",
                "tracker_paths[2]",
                "tracker_paths[3]",
            ];
            if bytes[86] & 0x80 != 0 {
                return Err(DecodeError::BadValue {
                    field: "valid",
                    value: bytes[86],
                });
            }
            let valid = validity(bytes[86]);
            let timestamp = get_f64(bytes, 16, "timestamp")?;
            // A reading that is not there may hold anything: read as 0.
            let reading = |offset: usize, field, there: bool| {
                if there {
                    get_f64(bytes, offset, field)
                } else {
                    Ok(0.0)
                }
            };
            let mut cable_lengths = [0.0; 3];
            for (i, l) in cable_lengths.iter_mut().enumerate() {
                *l = reading(24 + 8 * i, LENGTHS[i], valid.cables[i])?;
            }
            let mut tracker_paths = [0.0; 4];
            for (i, d) in tracker_paths.iter_mut().enumerate() {
                *d = reading(48 + 8 * i, PATHS[i], valid.trackers[i])?;
            }
            let outcome = match bytes[84] {
                0 => GripOutcome::Done,
                1 => GripOutcome::NothingToGrip,
                2 => GripOutcome::AlreadyHolding,
                3 => GripOutcome::NothingHeld,
                value => {
                    return Err(DecodeError::BadValue {
                        field: "gripper outcome",
                        value,
                    })
                }
            };
            Ok(Decoded::Sensor(SensorFrame {
                sequence,
                timestamp,
                cable_lengths,
                tracker_paths,
                valid,
                gripper: GripperState {
                    ack: get_u32(bytes, 80),
                    outcome,
                    held: index(bytes[85]),
                },
                applied: get_u64(bytes, 88),
            }))
        }
        KIND_COMMAND => {
            if bytes.len() != COMMAND_LEN {
                return Err(DecodeError::WrongLength {
                    kind: "command",
                    len: bytes.len(),
                    expected: COMMAND_LEN,
                });
            }
            const FORCES: [&str; 3] = ["forces[0]", "forces[1]", "forces[2]"];
            let mut forces = [0.0; 3];
            for (i, f) in forces.iter_mut().enumerate() {
                *f = get_f64(bytes, 16 + 8 * i, FORCES[i])?;
            }
            let action = match bytes[44] {
                0 => None,
                1 => Some(crate::model::Action::Grip),
                2 => Some(crate::model::Action::Release),
                value => {
                    return Err(DecodeError::BadValue {
                        field: "gripper action",
                        value,
                    })
                }
            };
            Ok(Decoded::Command(CommandFrame {
                sequence,
                forces,
                gripper: GripRequest {
                    id: get_u32(bytes, 40),
                    action,
                    prefer: index(bytes[45]),
                },
                timeout_ms: u16::from_le_bytes([bytes[46], bytes[47]]),
            }))
        }
        other => Err(DecodeError::UnknownKind { found: other }),
    }
}

/// Whether a frame with sequence `new` should replace the last accepted one
/// `last` (newer, or a sender that restarted from a low number).
pub fn is_newer(last: Option<u64>, new: u64) -> bool {
    match last {
        None => true,
        Some(last) => new > last || last - new > SEQUENCE_RESTART_WINDOW,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sensor() -> SensorFrame {
        SensorFrame {
            sequence: 0x0102_0304_0506_0708,
            timestamp: 1.5,
            cable_lengths: [1.0, 1.25, -0.5],
            tracker_paths: [2.0, 2.5, 3.0, 3.5],
            valid: Validity::ALL,
            gripper: GripperState {
                ack: 0x0a0b_0c0d,
                outcome: GripOutcome::NothingHeld,
                held: Some(2),
            },
            applied: 0x1112_1314_1516_1718,
        }
    }

    #[test]
    fn sensor_frame_layout_is_little_endian_and_round_trips() {
        let bytes = sensor().encode();
        assert_eq!(bytes.len(), 128);
        assert_eq!(&bytes[0..4], b"CTWN");
        assert_eq!(bytes[4], 5);
        assert_eq!(&bytes[80..88], &[0x0d, 0x0c, 0x0b, 0x0a, 3, 2, 0x7f, 0]);
        assert_eq!(
            &bytes[88..96],
            &[0x18, 0x17, 0x16, 0x15, 0x14, 0x13, 0x12, 0x11]
        );
        assert_eq!(bytes[5], 1);
        assert_eq!(&bytes[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        // 1.5 = 0x3FF8_0000_0000_0000
        assert_eq!(&bytes[16..24], &[0, 0, 0, 0, 0, 0, 0xf8, 0x3f]);
        assert_eq!(decode(&bytes), Ok(Decoded::Sensor(sensor())));
    }

    #[test]
    fn command_frame_round_trips() {
        let c = CommandFrame {
            sequence: 7,
            forces: [1.0, 2.0, 50.0],
            gripper: GripRequest {
                id: 3,
                action: Some(crate::model::Action::Grip),
                prefer: None,
            },
            timeout_ms: 0x0102,
        };
        let bytes = c.encode();
        assert_eq!(bytes.len(), 80);
        assert_eq!(bytes[5], 2);
        assert_eq!(&bytes[40..48], &[3, 0, 0, 0, 1, 255, 2, 1]);
        assert_eq!(c.timeout_s(), 0.258);
        assert_eq!(CommandFrame { timeout_ms: 0, ..c }.timeout_s(), 0.05);
        // 2.0 = 0x4000_0000_0000_0000, the second force at offset 24
        assert_eq!(&bytes[24..32], &[0, 0, 0, 0, 0, 0, 0, 0x40]);
        assert_eq!(decode(&bytes), Ok(Decoded::Command(c)));
    }

    #[test]
    fn decoder_names_each_fault() {
        let good = sensor().encode();
        assert_eq!(decode(&good[..10]), Err(DecodeError::TooShort { len: 10 }));
        let mut b = good;
        b[0] = b'X';
        assert!(matches!(decode(&b), Err(DecodeError::BadMagic { .. })));
        for old in [1, 2, 3, 4] {
            let mut b = good;
            b[4] = old;
            assert_eq!(
                decode(&b),
                Err(DecodeError::UnsupportedVersion { found: old })
            );
        }
        let mut b = good;
        b[86] = 0x80;
        assert_eq!(
            decode(&b),
            Err(DecodeError::BadValue {
                field: "valid",
                value: 0x80
            })
        );
        let mut b = good;
        b[84] = 7;
        assert_eq!(
            decode(&b),
            Err(DecodeError::BadValue {
                field: "gripper outcome",
                value: 7
            })
        );
        let mut b = good;
        b[5] = 9;
        assert_eq!(decode(&b), Err(DecodeError::UnknownKind { found: 9 }));
        assert_eq!(
            decode(&good[..127]),
            Err(DecodeError::WrongLength {
                kind: "sensor",
                len: 127,
                expected: 128
            })
        );
        let mut f = sensor();
        f.tracker_paths[2] = f64::NAN;
        assert_eq!(
            decode(&f.encode()),
            Err(DecodeError::NonFinite {
                field: "tracker_paths[2]"
            })
        );
        let c = CommandFrame {
            sequence: 1,
            forces: [1.0, f64::INFINITY, 1.0],
            gripper: GripRequest::default(),
            timeout_ms: 0,
        };
        assert_eq!(
            decode(&c.encode()),
            Err(DecodeError::NonFinite { field: "forces[1]" })
        );
        let mut b = CommandFrame {
            forces: [1.0; 3],
            ..c
        }
        .encode();
        b[44] = 3;
        assert_eq!(
            decode(&b),
            Err(DecodeError::BadValue {
                field: "gripper action",
                value: 3
            })
        );
    }

    #[test]
    fn sequence_ordering() {
        assert!(is_newer(None, 0));
        assert!(is_newer(Some(5), 6));
        assert!(!is_newer(Some(6), 6));
        assert!(!is_newer(Some(6), 5));
        assert!(is_newer(Some(5000), 3), "restarted sender");
    }

    fn assert_finite(frame: &Decoded) {
        match frame {
            Decoded::Sensor(s) => {
                assert!(s.timestamp.is_finite());
                assert!(s.cable_lengths.iter().all(|v| v.is_finite()));
                assert!(s.tracker_paths.iter().all(|v| v.is_finite()));
            }
            Decoded::Command(c) => assert!(c.forces.iter().all(|v| v.is_finite())),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// Random bytes never panic and never decode into a non-finite value.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..160)) {
            if let Ok(frame) = decode(&bytes) {
                assert_finite(&frame);
            }
        }

        /// A valid header followed by random payload bytes of the right length:
        /// decodes only into finite values (this reaches the float checks that
        /// pure random bytes rarely do).
        #[test]
        fn random_payloads_decode_finite(kind in 1u8..=2, payload in proptest::collection::vec(any::<u8>(), SENSOR_LEN - HEADER_LEN)) {
            let len = if kind == KIND_SENSOR { SENSOR_LEN } else { COMMAND_LEN };
            let mut bytes = vec![0u8; len];
            header(kind, 42, &mut bytes);
            bytes[HEADER_LEN..].copy_from_slice(&payload[..len - HEADER_LEN]);
            match decode(&bytes) {
                Ok(frame) => assert_finite(&frame),
                Err(e) => assert!(matches!(e, DecodeError::NonFinite { .. } | DecodeError::BadValue { .. }), "{e}"),
            }
        }

        /// Every finite sensor frame round-trips bit for bit.
        #[test]
        fn finite_sensor_frames_round_trip(seq in any::<u64>(), t in -1e9f64..1e9,
            l in proptest::array::uniform3(-1e3f64..1e3), d in proptest::array::uniform4(-1e3f64..1e3)) {
            let gripper = GripperState { ack: seq as u32, outcome: GripOutcome::AlreadyHolding, held: (seq % 3 == 0).then_some((seq % 200) as u8) };
            let f = SensorFrame { sequence: seq, timestamp: t, cable_lengths: l, tracker_paths: d, valid: Validity::ALL, gripper, applied: seq ^ 5 };
            prop_assert_eq!(decode(&f.encode()), Ok(Decoded::Sensor(f)));
        }

        /// A reading its valid bit says is missing may hold anything, NaN
        /// included: the frame is taken, the reading read as 0, the bits kept.
        #[test]
        fn missing_readings_may_hold_anything(bits in 0u8..0x80, junk in any::<u64>()) {
            let mut f = sensor();
            f.valid = validity(bits);
            let mut b = f.encode();
            for (i, there) in f.valid.cables.iter().enumerate() {
                if !there { b[24 + 8 * i..32 + 8 * i].copy_from_slice(&f64::NAN.to_le_bytes()); }
            }
            for (j, there) in f.valid.trackers.iter().enumerate() {
                if !there { b[48 + 8 * j..56 + 8 * j].copy_from_slice(&junk.to_le_bytes()); }
            }
            let Ok(Decoded::Sensor(g)) = decode(&b) else { panic!("refused {bits:#x}") };
            prop_assert_eq!(g.valid, f.valid);
            prop_assert_eq!(valid_bits(&g.valid), bits);
            for i in 0..3 { if !f.valid.cables[i] { prop_assert_eq!(g.cable_lengths[i], 0.0); } else { prop_assert_eq!(g.cable_lengths[i], f.cable_lengths[i]); } }
            for j in 0..4 { if !f.valid.trackers[j] { prop_assert_eq!(g.tracker_paths[j], 0.0); } }
        }
    }
}
