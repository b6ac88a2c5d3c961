//! Running a whole solve on a rayon worker thread. A parallel loop started from a thread
//! outside rayon's pool (Python's, a bench's) is handed to the pool and waited for: a context
//! switch per loop. A Newton or XPBD solve runs hundreds of short loops (one per colour, per
//! Hessian product, per gradient), so it is handed over once and its loops split from the
//! worker (measured on the default model: 20 XPBD iterations 31 → 20 ms on one thread,
//! 15.3 → 12.9 ms on two).

/// `op()`, run on a rayon worker thread (the caller waits).
pub(crate) fn on_worker<R: Send>(op: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| op())
}
