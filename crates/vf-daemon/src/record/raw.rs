//! The two byte views of this crate's `#[repr(C)]` records that a recording needs:
//! a record as bytes (writing, comparing) and a record from bytes (reading).

/// The bytes of a `#[repr(C)]` record of plain fields without padding.
pub(crate) fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: `T` is one of this crate's `#[repr(C)]` records of integers and floats
    // whose sizes are asserted to equal the sum of their fields (no padding bytes, so
    // every byte is initialised); the slice covers exactly the value and lives as long
    // as the borrow.
    #[allow(unsafe_code)]
    unsafe {
        std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>())
    }
}

/// A plain `#[repr(C)]` record from its bytes (any bit pattern is a valid value of
/// its integer and float fields).
pub(crate) fn from_bytes<T: Copy>(bytes: &[u8], zero: T) -> T {
    let mut out = zero;
    let n = size_of::<T>().min(bytes.len());
    // SAFETY: `T` is one of this crate's `#[repr(C)]` records of integers and floats
    // (no padding, no references, every bit pattern valid); at most `size_of::<T>()`
    // bytes are copied into it from a slice at least that long.
    #[allow(unsafe_code)]
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut out).cast::<u8>(), n);
    }
    out
}
