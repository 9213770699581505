//! The plant link's pre-shared key and its building blocks: the key file,
//! read and checked as ssh checks a private key; `cabletwin keygen`; the
//! MAC (HMAC-SHA-256 under the key over a frame that carries its session's
//! two nonces, [`crate::plant::link`]); the replay window.
//!
//! HMAC rather than an AEAD: the frames need integrity and origin, not
//! secrecy (cable lengths and forces are no secret, and a plain frame stays
//! readable in a capture); HMAC-SHA-256 is one primitive every drive
//! computer's C library has, with no nonce that must never repeat under a
//! key (an AEAD's nonce reuse breaks it; here the sequence number is only
//! a replay check).

use std::io::Write;
use std::path::Path;

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Bytes of a key.
pub const KEY_LEN: usize = 32;
/// Bytes of the MAC a frame carries (HMAC-SHA-256 cut to 16 bytes, as
/// RFC 2104 allows).
pub const TAG_LEN: usize = 16;
/// Sequence numbers a receiver still takes below the newest it has seen
/// (once each): the replay window.
pub const REPLAY_WINDOW: u64 = 64;

/// A pre-shared key.
#[derive(Clone)]
pub struct Key([u8; KEY_LEN]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

/// Why a key file was refused; each names the file.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum KeyError {
    /// It cannot be read.
    #[error("{path}: {reason}")]
    Unreadable {
        /// The file.
        path: String,
        /// The OS's reason.
        reason: String,
    },
    /// Group or others may read or write it.
    #[error("{path}: permissions {mode:04o} are too open: the key must be readable by its owner only (chmod 600 {path})")]
    TooOpen {
        /// The file.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// Not 64 hexadecimal digits.
    #[error("{path}: not a key (64 hexadecimal digits, as `cabletwin keygen` writes)")]
    Malformed {
        /// The file.
        path: String,
    },
}

impl Key {
    /// Reads `path`: refused when group or others may read or write it
    /// (as ssh refuses a private key), or when it is not 64 hex digits.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        use std::os::unix::fs::PermissionsExt;
        let name = path.display().to_string();
        let unreadable = |e: std::io::Error| KeyError::Unreadable {
            path: name.clone(),
            reason: e.to_string(),
        };
        let mode = std::fs::metadata(path)
            .map_err(unreadable)?
            .permissions()
            .mode()
            & 0o7777;
        if mode & 0o077 != 0 {
            return Err(KeyError::TooOpen { path: name, mode });
        }
        let text = std::fs::read_to_string(path).map_err(unreadable)?;
        Self::from_hex(text.trim()).ok_or(KeyError::Malformed { path: name })
    }

    fn from_hex(s: &str) -> Option<Self> {
        if s.len() != 2 * KEY_LEN || !s.is_ascii() {
            return None;
        }
        let mut k = [0u8; KEY_LEN];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(Self(k))
    }

    /// A new key from the OS's random source.
    pub fn generate() -> std::io::Result<Self> {
        let mut k = [0u8; KEY_LEN];
        getrandom::fill(&mut k).map_err(std::io::Error::other)?;
        Ok(Self(k))
    }

    /// Writes the key to a new file `path`, mode 0600 (an existing file is
    /// left alone: the error names it).
    pub fn write_new(&self, path: &Path) -> std::io::Result<()> {
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)?;
        let hex: String = self.0.iter().map(|b| format!("{b:02x}")).collect();
        writeln!(f, "{hex}")
    }

    /// The well-known key of an unauthenticated link (loopback only): 32
    /// zero bytes. Anyone can compute its MACs; it keeps one frame layout
    /// and one code path, and the session's nonces and pinning still keep
    /// two servers on one machine apart.
    pub const fn well_known() -> Self {
        Self([0; KEY_LEN])
    }

    /// The MAC of `bytes` (a frame up to its MAC, its session's nonces
    /// included): HMAC-SHA-256, cut to [`TAG_LEN`] bytes. Does not allocate.
    pub fn tag(&self, bytes: &[u8]) -> [u8; TAG_LEN] {
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&self.0)
            .unwrap_or_else(|_| unreachable!("HMAC takes a key of any length"));
        mac.update(bytes);
        let full = mac.finalize().into_bytes();
        let mut out = [0u8; TAG_LEN];
        out.copy_from_slice(&full[..TAG_LEN]);
        out
    }

    /// Whether `tag` is the MAC of `bytes`, compared in constant time.
    pub fn verify(&self, bytes: &[u8], tag: &[u8]) -> bool {
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&self.0)
            .unwrap_or_else(|_| unreachable!("HMAC takes a key of any length"));
        mac.update(bytes);
        mac.verify_truncated_left(tag).is_ok()
    }
}

/// The replay window of one session: a sequence number is taken once,
/// and only while it is newer than the newest seen or within
/// [`REPLAY_WINDOW`] below it (as IPsec's window).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    newest: Option<u64>,
    /// Bit `i`: `newest - i` was taken.
    seen: u64,
}

impl ReplayWindow {
    /// Takes `seq` if it was not seen and is not too old; returns whether
    /// it was taken.
    pub fn accept(&mut self, seq: u64) -> bool {
        let Some(newest) = self.newest else {
            self.newest = Some(seq);
            self.seen = 1;
            return true;
        };
        if seq > newest {
            let shift = seq - newest;
            self.seen = if shift >= REPLAY_WINDOW {
                0
            } else {
                self.seen << shift
            } | 1;
            self.newest = Some(seq);
            return true;
        }
        let back = newest - seq;
        if back >= REPLAY_WINDOW || self.seen & (1 << back) != 0 {
            return false;
        }
        self.seen |= 1 << back;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("cabletwin-auth-{name}-{}", std::process::id()));
        let _ = std::fs::remove_file(&d);
        d
    }

    #[test]
    fn a_new_key_is_written_0600_and_read_back_and_an_open_one_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let p = temp("key");
        let k = Key::generate().unwrap();
        k.write_new(&p).unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let back = Key::load(&p).unwrap();
        assert_eq!(back.0, k.0);
        assert!(k.write_new(&p).is_err(), "an existing file is kept");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = Key::load(&p).unwrap_err();
        assert!(matches!(e, KeyError::TooOpen { mode: 0o640, .. }), "{e}");
        assert!(e.to_string().contains(&p.display().to_string()), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::write(&p, "not a key\n").unwrap();
        assert!(matches!(Key::load(&p), Err(KeyError::Malformed { .. })));
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn the_mac_binds_key_and_every_byte() {
        let k = Key([7; KEY_LEN]);
        let frame = [1u8, 2, 3, 4];
        let t = k.tag(&frame);
        assert!(k.verify(&frame, &t));
        assert!(!Key([8; KEY_LEN]).verify(&frame, &t), "another key");
        assert!(!Key::well_known().verify(&frame, &t), "the well-known key");
        for i in 0..frame.len() {
            let mut f = frame;
            f[i] ^= 1;
            assert!(!k.verify(&f, &t), "byte {i}");
        }
    }

    /// The crate computes RFC 4231 test case 2's HMAC-SHA-256 (key "Jefe").
    #[test]
    fn the_mac_is_hmac_sha256() {
        let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        let want = mac.finalize().into_bytes();
        assert_eq!(
            want[..4],
            [0x5b, 0xdc, 0xc1, 0x46],
            "the crate computes RFC 4231's value"
        );
    }

    #[test]
    fn the_replay_window_takes_each_number_once() {
        let mut w = ReplayWindow::default();
        assert!(w.accept(100));
        assert!(!w.accept(100), "replayed");
        assert!(w.accept(98), "reordered, within the window");
        assert!(!w.accept(98));
        assert!(w.accept(101));
        assert!(!w.accept(101 - REPLAY_WINDOW), "too old");
        assert!(w.accept(1000));
        assert!(!w.accept(3), "a far older number is no restart");
    }
}
