//! Cost on the control thread of the plant link's MAC, as
//! `cabletwin::plant::auth::Key::tag` / `verify` compute it: HMAC-SHA-256
//! under a 32-byte key over the session nonce (8 bytes) and the frame (a
//! 48-byte command frame sent, a 96-byte sensor frame checked each period),
//! cut to 16 bytes. Target: at most 1 µs a frame.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use hmac::{Hmac, Mac};
use sha2::Sha256;

fn tag(key: &[u8; 32], nonce: u64, frame: &[u8]) -> [u8; 16] {
    let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(key).expect("any key length");
    mac.update(&nonce.to_le_bytes());
    mac.update(frame);
    let full = mac.finalize().into_bytes();
    let mut out = [0u8; 16];
    out.copy_from_slice(&full[..16]);
    out
}

fn verify(key: &[u8; 32], nonce: u64, frame: &[u8], t: &[u8]) -> bool {
    let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(key).expect("any key length");
    mac.update(&nonce.to_le_bytes());
    mac.update(frame);
    mac.verify_truncated_left(t).is_ok()
}

fn bench(c: &mut Criterion) {
    let key = [0x5au8; 32];
    let command = [7u8; 48];
    let sensor = [9u8; 96];
    c.bench_function("link MAC: tag a 48-byte command frame", |b| {
        b.iter(|| black_box(tag(black_box(&key), 42, black_box(&command))))
    });
    let t = tag(&key, 42, &sensor);
    c.bench_function("link MAC: verify a 96-byte sensor frame", |b| {
        b.iter(|| black_box(verify(black_box(&key), 42, black_box(&sensor), &t)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
