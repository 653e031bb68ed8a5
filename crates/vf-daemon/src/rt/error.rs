//! [`RtError`]: what the set-up of a real-time primitive can refuse.

/// A refused set-up of a real-time primitive: a value out of its range, or a request
/// the thread cannot meet. Every variant carries the offending value. (The per-cycle
/// calls do not fail with this type: a full ring is [`Full`](super::Full).)
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// A timer period outside `[min_ns, max_ns]`.
    #[error("timer period {period_ns} ns is outside [{min_ns}, {max_ns}] ns")]
    Period {
        /// The rejected period (ns).
        period_ns: u64,
        /// The shortest period accepted (ns).
        min_ns: u64,
        /// The longest period accepted (ns).
        max_ns: u64,
    },
    /// A ring capacity of zero, or one whose slots do not fit in the address space.
    #[error(
        "ring capacity {capacity} of {record_bytes}-byte records is not allocatable (must be >= 1 and fit in isize::MAX bytes)"
    )]
    Capacity {
        /// The rejected capacity (records).
        capacity: usize,
        /// `size_of` one record (bytes).
        record_bytes: usize,
    },
    /// A `SCHED_FIFO` priority outside `1..=99`.
    #[error("SCHED_FIFO priority {priority} is outside 1..=99")]
    Priority {
        /// The rejected priority.
        priority: i32,
    },
    /// A CPU index the machine does not have (or that a CPU set cannot hold).
    #[error("CPU {cpu} does not exist (this machine has CPUs 0..{cpus})")]
    Cpu {
        /// The rejected CPU index (0-based).
        cpu: usize,
        /// CPUs configured on this machine.
        cpus: usize,
    },
    /// The current thread's stack cannot be queried, so how much of it can be touched
    /// is unknown.
    #[error("the current thread's stack bounds are unknown (pthread_getattr_np: errno {errno})")]
    StackUnknown {
        /// The error number `pthread_getattr_np` returned.
        errno: i32,
    },
    /// Asked to pre-fault more stack than the thread has left (with a safety margin).
    #[error(
        "cannot pre-fault {requested_bytes} bytes of stack: {available_bytes} bytes are left below the caller (a margin included)"
    )]
    StackTooSmall {
        /// The bytes asked for.
        requested_bytes: usize,
        /// The bytes that can be touched safely.
        available_bytes: usize,
    },
}
