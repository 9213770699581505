//! One rule for a poisoned lock: take the value anyway.
//!
//! A std lock is poisoned when a thread panicked while holding it. Every
//! value behind a lock in this server is replaced whole or updated by its
//! one owner in steps that each leave it consistent (a snapshot, a goal's
//! record, the gains, a list of faults, the telemetry ring), so the value
//! is still meaningful, and the panic itself is already in the log (the
//! default panic hook). A server that answered 500 to every request after
//! one panic, or a loop that skipped its publishing forever, would be worse
//! than one that goes on with the last value. So no code here matches on
//! [`PoisonError`]: it locks through [`Locked`].

use std::sync::{
    Mutex, MutexGuard, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard, TryLockError,
};

/// Locking under the rule of this module.
pub trait Locked<T: ?Sized> {
    /// The guard, waiting for it; a poisoned lock is taken anyway.
    fn locked(&self) -> MutexGuard<'_, T>;
    /// The guard if nobody holds the lock now (never waits); a poisoned
    /// lock is taken anyway.
    fn try_locked(&self) -> Option<MutexGuard<'_, T>>;
}

impl<T: ?Sized> Locked<T> for Mutex<T> {
    fn locked(&self) -> MutexGuard<'_, T> {
        self.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn try_locked(&self) -> Option<MutexGuard<'_, T>> {
        match self.try_lock() {
            Ok(g) => Some(g),
            Err(TryLockError::Poisoned(p)) => Some(p.into_inner()),
            Err(TryLockError::WouldBlock) => None,
        }
    }
}

/// Reading and writing an [`RwLock`] under the rule of this module.
pub trait RwLocked<T: ?Sized> {
    /// A read guard; a poisoned lock is taken anyway.
    fn read_locked(&self) -> RwLockReadGuard<'_, T>;
    /// A write guard; a poisoned lock is taken anyway.
    fn write_locked(&self) -> RwLockWriteGuard<'_, T>;
}

impl<T: ?Sized> RwLocked<T> for RwLock<T> {
    fn read_locked(&self) -> RwLockReadGuard<'_, T> {
        self.read().unwrap_or_else(PoisonError::into_inner)
    }

    fn write_locked(&self) -> RwLockWriteGuard<'_, T> {
        self.write().unwrap_or_else(PoisonError::into_inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn poison<T: Send + 'static>(m: Arc<Mutex<T>>) {
        let _ = std::thread::spawn(move || {
            let _g = m.lock().unwrap();
            panic!("poisoning the lock on purpose");
        })
        .join();
    }

    #[test]
    fn a_poisoned_mutex_is_taken_with_its_last_value() {
        let m = Arc::new(Mutex::new(7));
        *m.locked() = 8;
        poison(m.clone());
        assert!(m.is_poisoned());
        assert_eq!(*m.locked(), 8);
        assert_eq!(m.try_locked().map(|g| *g), Some(8));
    }

    #[test]
    fn try_locked_does_not_wait_for_a_held_lock() {
        let m = Mutex::new(1);
        let held = m.locked();
        assert!(m.try_locked().is_none());
        drop(held);
        assert!(m.try_locked().is_some());
    }

    #[test]
    fn a_poisoned_rwlock_is_read_and_written() {
        let l = Arc::new(RwLock::new(1));
        let l2 = l.clone();
        let _ = std::thread::spawn(move || {
            let _g = l2.write().unwrap();
            panic!("poisoning the lock on purpose");
        })
        .join();
        assert!(l.is_poisoned());
        *l.write_locked() = 2;
        assert_eq!(*l.read_locked(), 2);
    }
}
