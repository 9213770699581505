//! The cabletwin server (being assembled).
pub mod experiments;
