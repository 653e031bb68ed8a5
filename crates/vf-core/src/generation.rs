//! Generation stamps: a process-unique number given to every geometry object a
//! per-cycle cache depends on ([`crate::geometry::AnatomyMesh::generation`],
//! [`crate::path::BSplinePath::generation`]).
//!
//! A stamp is drawn from one global counter whenever such an object is constructed
//! (loaded, built from raw data, transformed); a `Clone` keeps it, since the geometry
//! is the same. A consumer that caches something about an object records its stamp and
//! compares it on each use: a different stamp means another geometry (moved, rebuilt,
//! replaced), and the cache is dropped. Why stamps and not a comparison of the data: one
//! integer compare per object per call, where comparing vertices or control points
//! would cost as much as the search the cache saves; and why not a content hash: an
//! object built twice from the same data gets two stamps, which only costs one extra
//! search, never a stale answer.

use std::sync::atomic::{AtomicU64, Ordering};

/// The next stamp to hand out. Starts at 1 (0 is never a stamp); 2^64 constructions
/// cannot happen in a process's life, so it never wraps.
static NEXT: AtomicU64 = AtomicU64::new(1);

/// A new, process-unique generation stamp (thread-safe; `Relaxed` is enough: only
/// uniqueness matters, not an order with other memory operations).
pub(crate) fn next() -> u64 {
    NEXT.fetch_add(1, Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    #[test]
    fn stamps_are_unique_across_threads() {
        let handles: Vec<_> = (0..4)
            .map(|_| std::thread::spawn(|| (0..1000).map(|_| super::next()).collect::<Vec<_>>()))
            .collect();
        let mut all: Vec<u64> = handles
            .into_iter()
            .flat_map(|h| h.join().expect("thread"))
            .collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n, "a stamp was handed out twice");
        assert!(all[0] > 0, "0 is never a stamp");
    }
}
