//! [`Latest`]: the newest value of a single writer, for many readers, where
//! the writer never waits.
//!
//! The control loop publishes its snapshot here once per period; HTTP
//! handlers and WebSocket streams read it at their own pace. The value lives
//! in a few slots, each behind its own mutex; the writer only `try_lock`s,
//! taking the next slot that no reader holds, and then points the index at
//! it. A reader locks the slot the index names and copies the value out. So
//! the writer never blocks on a reader (no priority inversion on the
//! real-time thread), never wakes a task and never allocates; a reader sees
//! a whole value, at worst one period old.
//!
//! Why not `tokio::sync::watch` and `broadcast`: measured with the load
//! benchmark (`examples/loop_load.rs`), `broadcast` to 50 WebSocket streams
//! made the SCHED_FIFO loop wake 50 tasks per period under the channel's
//! lock, with 127 deadline misses in 15 s and stalls up to 61 ms; a reader
//! of `watch` holding its read lock can make the loop's write wait.

use crate::sync::Locked;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Slots: with this many, the writer finds a free one unless this many
/// readers copy at the same instant (then it skips one publish).
const SLOTS: usize = 4;

/// The newest value of one writer.
pub struct Latest<T: Copy> {
    /// Each value with its own number (the `version` it was published as).
    slots: [Mutex<(T, u64)>; SLOTS],
    current: AtomicUsize,
    version: AtomicU64,
    skipped: AtomicU64,
}

impl<T: Copy> Latest<T> {
    /// Holds `initial`.
    pub fn new(initial: T) -> Self {
        Self {
            slots: std::array::from_fn(|_| Mutex::new((initial, 0))),
            current: AtomicUsize::new(0),
            version: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
        }
    }

    /// Publishes `v` without waiting. Returns false when every other slot
    /// was busy and the value was dropped (the previous one stays).
    pub fn publish(&self, v: T) -> bool {
        let cur = self.current.load(Ordering::Acquire);
        // One writer: nobody else moves the version between here and the store.
        let number = self.version.load(Ordering::Acquire) + 1;
        for k in 1..SLOTS {
            let i = (cur + k) % SLOTS;
            if let Some(mut slot) = self.slots[i].try_locked() {
                *slot = (v, number);
                drop(slot);
                self.current.store(i, Ordering::Release);
                self.version.store(number, Ordering::Release);
                return true;
            }
        }
        self.skipped.fetch_add(1, Ordering::Relaxed);
        false
    }

    /// The newest value, never older than one this thread got before.
    ///
    /// The slot is checked to be still the current one once its lock is
    /// held: a reader that loaded the index and was then lapped by the writer
    /// (four publishes) would otherwise read a value the writer has put in
    /// that slot but not yet published, and the next `get` an older one.
    pub fn get(&self) -> T {
        self.get_numbered().0
    }

    /// [`Latest::get`] with the value's own number: the [`Latest::version`]
    /// it was published as (0: the initial value). Two reads of the same
    /// number are the same value.
    pub fn get_numbered(&self) -> (T, u64) {
        // The writer publishes once a control period; a retry takes a lock
        // and two loads, so a reader retries at most a few times.
        loop {
            let i = self.current.load(Ordering::Acquire);
            let slot = self.slots[i].locked();
            // While the lock is held the writer cannot change this slot; if
            // it is still current, its value is the published one.
            if self.current.load(Ordering::Acquire) == i {
                return *slot;
            }
        }
    }

    /// How many values were published so far.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// Publishes dropped because every slot was busy.
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_value_wins() {
        let l = Latest::new(0u64);
        assert_eq!(l.get(), 0);
        for v in 1..=10 {
            assert!(l.publish(v));
            assert_eq!(l.get(), v);
        }
        assert_eq!(l.version(), 10);
        assert_eq!(l.get_numbered(), (10, 10));
    }

    #[test]
    fn a_value_carries_the_number_it_was_published_as() {
        let l = Latest::new('a');
        assert_eq!(l.get_numbered(), ('a', 0));
        l.publish('b');
        l.publish('c');
        assert_eq!(l.get_numbered(), ('c', 2));
        // A skipped publish takes no number.
        let held: Vec<_> = (0..SLOTS).map(|i| l.slots[i].lock().unwrap()).collect();
        assert!(!l.publish('d'));
        drop(held);
        assert_eq!(l.version(), 2);
        l.publish('e');
        assert_eq!(l.get_numbered(), ('e', 3));
    }

    #[test]
    fn writer_never_waits_for_readers() {
        let l = Latest::new([0u64; 8]);
        l.publish([1; 8]);
        // Readers hold every slot but one: the writer still publishes.
        let held: Vec<_> = (0..SLOTS)
            .filter(|&i| i != (l.current.load(Ordering::Acquire) + 1) % SLOTS)
            .map(|i| l.slots[i].lock().unwrap())
            .collect();
        assert!(l.publish([2; 8]));
        drop(held);
        assert_eq!(l.get(), [2; 8]);
        // Every slot but the current one held: the publish is skipped, not waited for.
        let cur = l.current.load(Ordering::Acquire);
        let held: Vec<_> = (0..SLOTS)
            .filter(|&i| i != cur)
            .map(|i| l.slots[i].lock().unwrap())
            .collect();
        assert!(!l.publish([3; 8]));
        drop(held);
        assert_eq!(l.skipped(), 1);
        assert_eq!(l.get(), [2; 8]);
    }

    #[test]
    fn readers_see_whole_values_under_concurrent_writes() {
        let l = std::sync::Arc::new(Latest::new([0u64; 16]));
        let w = l.clone();
        let writer = std::thread::spawn(move || {
            for v in 1..=20_000u64 {
                w.publish([v; 16]);
            }
        });
        let mut last = 0;
        while !writer.is_finished() {
            let v = l.get();
            assert!(v.iter().all(|x| *x == v[0]), "torn read {v:?}");
            assert!(v[0] >= last, "went back from {last} to {}", v[0]);
            last = v[0];
        }
        writer.join().unwrap();
    }
}
