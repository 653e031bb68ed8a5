//! [`CachePadded`]: a value alone on its cache line(s).

use std::ops::Deref;

/// `T` aligned (and so padded) to 128 bytes, so that two `CachePadded` values written
/// by different threads never share a cache line.
///
/// 128 rather than 64: x86-64 prefetches cache lines in adjacent pairs, and Apple's
/// aarch64 cores have 128-byte lines; 64 bytes per atomic more is nothing here.
#[derive(Debug, Default)]
#[repr(C, align(128))]
pub(crate) struct CachePadded<T>(pub(crate) T);

impl<T> Deref for CachePadded<T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn two_padded_atomics_are_on_different_lines() {
        assert_eq!(std::mem::align_of::<CachePadded<AtomicU64>>(), 128);
        assert_eq!(std::mem::size_of::<[CachePadded<AtomicU64>; 2]>(), 256);
    }
}
