//! Real-time scheduling of the control thread: [`apply_to_current_thread`] with
//! [`RtSettings`] (`SCHED_FIFO` priority, one CPU, locked memory) and its
//! [`RtReport`]; [`prefault_stack`].
//!
//! # Decisions
//!
//! * **Best effort, reported.** The daemon must run on a developer's laptop without
//!   privileges as well as on the robot's real-time kernel. A request the kernel
//!   refuses (`EPERM` without root, `CAP_SYS_NICE` or `RLIMIT_RTPRIO`; `ENOMEM` when
//!   the process exceeds `RLIMIT_MEMLOCK`) is not an error: the call goes on with the
//!   other requests and the [`RtReport`] says, per request, whether it was applied or
//!   which errno refused it; [`RtReport::warnings`] gives one line for each refusal,
//!   with the remedy, for the daemon's log. A value that no kernel would accept (a
//!   priority outside `1..=99`, a CPU the machine does not have) is an
//!   [`RtError`]: it is a configuration mistake, reported before anything is applied.
//! * **Order:** CPU affinity first (so everything after runs on the chosen CPU), then
//!   the memory lock (which faults in the whole process and can take milliseconds:
//!   better done before the thread can starve others), then `SCHED_FIFO`.
//! * **`lock_memory` is process-wide.** `mlockall(MCL_CURRENT | MCL_FUTURE)` locks
//!   every page of the process, now and every page mapped later, so no thread of the
//!   daemon takes a major page fault; the scheduling and the affinity apply to the
//!   calling thread only (`pthread_setschedparam`, `pthread_setaffinity_np`), so the
//!   IO and publisher threads keep the default scheduler.
//! * **Priority range 1..=99**, Linux's `SCHED_FIFO` range. Priorities above 49 are
//!   above the kernel's threaded interrupt handlers on `PREEMPT_RT` (50): choose
//!   with care.
//! * **[`prefault_stack`]** touches the given number of bytes of the calling thread's
//!   stack (below the caller's frame), so that with memory locked the control cycle
//!   never faults in a new stack page. It checks the thread's stack bounds first and
//!   refuses ([`RtError::StackTooSmall`]) rather than overflowing.
//! * Linux only (`pthread_setaffinity_np`, `pthread_getattr_np`).
#![allow(unsafe_code)]

use std::mem::MaybeUninit;

use super::RtError;

/// The lowest `SCHED_FIFO` priority [`RtSettings::priority`] accepts.
pub const MIN_FIFO_PRIORITY: i32 = 1;
/// The highest `SCHED_FIFO` priority [`RtSettings::priority`] accepts.
pub const MAX_FIFO_PRIORITY: i32 = 99;
/// A stack pre-fault size that covers the control cycle with room to spare (bytes).
pub const DEFAULT_STACK_PREFAULT_BYTES: usize = 256 * 1024;
/// Stack that [`prefault_stack`] leaves untouched at the far end (guard pages, its own
/// frames) (bytes).
const STACK_MARGIN_BYTES: usize = 64 * 1024;
/// Stack touched per recursion level of [`prefault_stack`] (bytes).
const STACK_CHUNK_BYTES: usize = 4096;

/// What to ask of the kernel for the control thread. `Default`: nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RtSettings {
    /// `SCHED_FIFO` priority, `1..=99`; `None`: keep the default scheduler.
    pub priority: Option<i32>,
    /// Pin the thread to this CPU (0-based); `None`: any CPU.
    pub cpu: Option<usize>,
    /// Lock the whole process's memory, now and future (`mlockall`, process-wide).
    pub lock_memory: bool,
}

impl RtSettings {
    /// Checks the values against what any kernel accepts; applies nothing.
    ///
    /// # Errors
    /// [`RtError::Priority`] for a priority outside `1..=99`, [`RtError::Cpu`] for a
    /// CPU index this machine does not have.
    pub fn validate(&self) -> Result<(), RtError> {
        if let Some(priority) = self.priority
            && !(MIN_FIFO_PRIORITY..=MAX_FIFO_PRIORITY).contains(&priority)
        {
            return Err(RtError::Priority { priority });
        }
        if let Some(cpu) = self.cpu {
            let cpus = configured_cpus();
            if cpu >= cpus {
                return Err(RtError::Cpu { cpu, cpus });
            }
        }
        Ok(())
    }
}

/// CPUs configured on this machine, capped at what a `cpu_set_t` can name.
fn configured_cpus() -> usize {
    // SAFETY: `sysconf` has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    let set_size = usize::try_from(libc::CPU_SETSIZE).unwrap_or(0);
    usize::try_from(n).unwrap_or(1).clamp(1, set_size.max(1))
}

/// What happened to one request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RtOutcome {
    /// Not asked for.
    NotRequested,
    /// Applied.
    Applied,
    /// Refused by the kernel with this error number.
    Refused {
        /// The `errno` value (`libc::EPERM`, `libc::ENOMEM`, ...).
        errno: i32,
    },
}

impl RtOutcome {
    fn of(errno: i32) -> Self {
        if errno == 0 {
            Self::Applied
        } else {
            Self::Refused { errno }
        }
    }
}

/// What [`apply_to_current_thread`] achieved, per request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtReport {
    /// The settings that were applied.
    pub settings: RtSettings,
    /// `SCHED_FIFO` at `settings.priority`.
    pub scheduler: RtOutcome,
    /// Pinning to `settings.cpu`.
    pub affinity: RtOutcome,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub memory_lock: RtOutcome,
}

impl RtReport {
    /// Whether every request was applied (true when nothing was requested).
    pub fn all_applied(&self) -> bool {
        self.warnings().next().is_none()
    }

    /// One line for each request that was not applied: what, why (the errno name and
    /// the usual remedy) and what the daemon runs with instead. Empty when everything
    /// requested was applied.
    pub fn warnings(&self) -> impl Iterator<Item = String> {
        let scheduler = match (self.scheduler, self.settings.priority) {
            (RtOutcome::Refused { errno }, Some(p)) => Some(format!(
                "SCHED_FIFO priority {p} {} ({}); running with the default scheduler",
                verb(errno),
                match errno {
                    libc::EPERM => "EPERM: run as root, or grant CAP_SYS_NICE, or raise \
                         RLIMIT_RTPRIO; in a container the cgroup also needs real-time \
                         runtime"
                        .to_owned(),
                    e => describe(e),
                }
            )),
            _ => None,
        };
        let affinity = match (self.affinity, self.settings.cpu) {
            (RtOutcome::Refused { errno }, Some(cpu)) => Some(format!(
                "pinning to CPU {cpu} {} ({}); the thread may run on any allowed CPU",
                verb(errno),
                match errno {
                    libc::EINVAL => format!(
                        "EINVAL: CPU {cpu} is not in this process's allowed CPUs \
                         (see taskset and the cgroup's cpuset)"
                    ),
                    e => describe(e),
                }
            )),
            _ => None,
        };
        let memory = match self.memory_lock {
            RtOutcome::Refused { errno } => Some(format!(
                "locking memory (mlockall) {} ({}); page faults may add latency",
                verb(errno),
                match errno {
                    libc::EPERM => "EPERM: run as root, or grant CAP_IPC_LOCK, or raise \
                         RLIMIT_MEMLOCK"
                        .to_owned(),
                    libc::ENOMEM => "ENOMEM: the process needs more than RLIMIT_MEMLOCK; \
                         raise it (ulimit -l, systemd LimitMEMLOCK=) or grant CAP_IPC_LOCK"
                        .to_owned(),
                    e => describe(e),
                }
            )),
            _ => None,
        };
        [scheduler, affinity, memory].into_iter().flatten()
    }
}

/// "not permitted" for permission errors, "not applied" otherwise.
fn verb(errno: i32) -> &'static str {
    if errno == libc::EPERM {
        "not permitted"
    } else {
        "not applied"
    }
}

/// `NAME: description` of an errno.
fn describe(errno: i32) -> String {
    let name = match errno {
        libc::EPERM => "EPERM",
        libc::EINVAL => "EINVAL",
        libc::ENOMEM => "ENOMEM",
        libc::EAGAIN => "EAGAIN",
        libc::ESRCH => "ESRCH",
        libc::EFAULT => "EFAULT",
        libc::ENOSYS => "ENOSYS",
        _ => "errno",
    };
    format!("{name}: {}", std::io::Error::from_raw_os_error(errno))
}

/// Applies `settings` to the calling thread (the memory lock to the whole process),
/// each request independently; see the module docs.
///
/// # Errors
/// [`RtError::Priority`] or [`RtError::Cpu`] (from [`RtSettings::validate`]), before
/// anything is applied. A request the kernel refuses is not an error: it is in the
/// report.
pub fn apply_to_current_thread(settings: &RtSettings) -> Result<RtReport, RtError> {
    settings.validate()?;
    let affinity = match settings.cpu {
        None => RtOutcome::NotRequested,
        Some(cpu) => RtOutcome::of(pin_to_cpu(cpu)),
    };
    let memory_lock = if settings.lock_memory {
        // SAFETY: `mlockall` has no memory-safety preconditions.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        RtOutcome::of(if r == 0 { 0 } else { last_errno() })
    } else {
        RtOutcome::NotRequested
    };
    let scheduler = match settings.priority {
        None => RtOutcome::NotRequested,
        Some(priority) => RtOutcome::of(set_fifo(priority)),
    };
    Ok(RtReport {
        settings: *settings,
        scheduler,
        affinity,
        memory_lock,
    })
}

/// The calling thread's `errno`.
fn last_errno() -> i32 {
    std::io::Error::last_os_error()
        .raw_os_error()
        .unwrap_or(libc::EINVAL)
}

/// `SCHED_FIFO` at `priority` for the calling thread; 0 or the error number.
fn set_fifo(priority: i32) -> i32 {
    // SAFETY: `sched_param` is plain integers, for which all-zero bytes are valid.
    let mut param: libc::sched_param = unsafe { MaybeUninit::zeroed().assume_init() };
    param.sched_priority = priority;
    // SAFETY: `pthread_self` is the calling thread, alive; `param` is a valid
    // `sched_param`. The call returns an error number, it does not set errno.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) }
}

/// Pins the calling thread to `cpu` (`< CPU_SETSIZE`); 0 or the error number.
fn pin_to_cpu(cpu: usize) -> i32 {
    // SAFETY: `cpu_set_t` is a bit array, for which all-zero bytes are the empty set.
    let mut set: libc::cpu_set_t = unsafe { MaybeUninit::zeroed().assume_init() };
    // SAFETY: `cpu` was validated to be below `CPU_SETSIZE`, the set's capacity.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    // SAFETY: `set` is a valid `cpu_set_t` of the size given; `pthread_self` is the
    // calling thread. The call returns an error number, it does not set errno.
    unsafe {
        libc::pthread_setaffinity_np(
            libc::pthread_self(),
            std::mem::size_of::<libc::cpu_set_t>(),
            &set,
        )
    }
}

/// Keeps the calling thread (and the threads and processes it starts afterwards, which
/// inherit its mask) off `cpu`: its affinity becomes every configured CPU but `cpu`.
/// The daemon calls it on its main thread before it starts the simulator, the IO
/// thread and the operator, so that the CPU the control thread is pinned to stays the
/// control thread's (its caches stay warm between cycles).
///
/// # Errors
/// [`RtError::Cpu`] when `cpu` is not a CPU of this machine. A refusal by the system
/// (or a machine with one CPU, where nothing is left) is [`RtOutcome::Refused`] or
/// [`RtOutcome::NotRequested`], not an error.
pub fn exclude_cpu_from_current_thread(cpu: usize) -> Result<RtOutcome, RtError> {
    let cpus = configured_cpus();
    if cpu >= cpus {
        return Err(RtError::Cpu { cpu, cpus });
    }
    if cpus < 2 {
        return Ok(RtOutcome::NotRequested);
    }
    // SAFETY: `cpu_set_t` is a bit array, for which all-zero bytes are the empty set.
    let mut set: libc::cpu_set_t = unsafe { MaybeUninit::zeroed().assume_init() };
    for other in (0..cpus).filter(|&c| c != cpu) {
        // SAFETY: `other < cpus <= CPU_SETSIZE`, the set's capacity.
        unsafe { libc::CPU_SET(other, &mut set) };
    }
    // SAFETY: `set` is a valid `cpu_set_t` of the size given; `pthread_self` is the
    // calling thread. The call returns an error number, it does not set errno.
    let rc = unsafe {
        libc::pthread_setaffinity_np(
            libc::pthread_self(),
            std::mem::size_of::<libc::cpu_set_t>(),
            &set,
        )
    };
    Ok(if rc == 0 {
        RtOutcome::Applied
    } else {
        RtOutcome::Refused { errno: rc }
    })
}

/// Touches `bytes` of the calling thread's stack below the caller's frame, so that
/// those pages are present (and, after `mlockall`, locked) before the control loop
/// starts. Takes about a microsecond per 4 KB page.
///
/// # Errors
/// [`RtError::StackUnknown`] if the thread's stack bounds cannot be queried,
/// [`RtError::StackTooSmall`] if fewer than `bytes` (plus a 64 KB margin) are left
/// below the caller.
pub fn prefault_stack(bytes: usize) -> Result<(), RtError> {
    let available_bytes = stack_left_bytes()?.saturating_sub(STACK_MARGIN_BYTES);
    if bytes > available_bytes {
        return Err(RtError::StackTooSmall {
            requested_bytes: bytes,
            available_bytes,
        });
    }
    touch_stack(bytes.div_ceil(STACK_CHUNK_BYTES));
    Ok(())
}

/// Bytes of the calling thread's stack between a local of this function and the
/// stack's low end (stacks grow down on every Linux target this crate supports).
fn stack_left_bytes() -> Result<usize, RtError> {
    let marker = 0u8;
    let here = std::ptr::from_ref(&marker).addr();
    let mut attr = MaybeUninit::<libc::pthread_attr_t>::uninit();
    // SAFETY: `attr` is valid for writes; on success it is initialized and destroyed
    // below. Returns an error number.
    let r = unsafe { libc::pthread_getattr_np(libc::pthread_self(), attr.as_mut_ptr()) };
    if r != 0 {
        return Err(RtError::StackUnknown { errno: r });
    }
    let mut low: *mut libc::c_void = std::ptr::null_mut();
    let mut size: libc::size_t = 0;
    // SAFETY: `attr` was initialized by `pthread_getattr_np`; the out-pointers are
    // valid for writes.
    let r = unsafe { libc::pthread_attr_getstack(attr.as_ptr(), &mut low, &mut size) };
    // SAFETY: `attr` was initialized and is destroyed once.
    unsafe { libc::pthread_attr_destroy(attr.as_mut_ptr()) };
    if r != 0 {
        return Err(RtError::StackUnknown { errno: r });
    }
    let low = low.addr();
    if here < low || here > low.saturating_add(size) {
        // Not on the reported stack (an alternate signal stack?): do not guess.
        return Err(RtError::StackUnknown { errno: 0 });
    }
    Ok(here - low)
}

/// Recursion that keeps one `STACK_CHUNK_BYTES` array alive per level, `levels` deep,
/// written when it is created (so every page of it is touched).
#[inline(never)]
fn touch_stack(levels: usize) {
    let mut chunk = [0u8; STACK_CHUNK_BYTES];
    // The compiler must assume `black_box` reads and writes the array, so it cannot
    // skip the zeroing or reuse the frame across the recursive call.
    std::hint::black_box(&mut chunk);
    if levels > 1 {
        touch_stack(levels - 1);
    }
    std::hint::black_box(&chunk);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(scheduler: RtOutcome, affinity: RtOutcome, memory_lock: RtOutcome) -> RtReport {
        RtReport {
            settings: RtSettings {
                priority: Some(80),
                cpu: Some(1),
                lock_memory: true,
            },
            scheduler,
            affinity,
            memory_lock,
        }
    }

    #[test]
    fn one_warning_line_per_refusal() {
        let refused = |errno| RtOutcome::Refused { errno };
        let all = report(
            refused(libc::EPERM),
            refused(libc::EINVAL),
            refused(libc::ENOMEM),
        );
        let lines: Vec<String> = all.warnings().collect();
        assert_eq!(lines.len(), 3, "{lines:#?}");
        assert!(lines[0].starts_with("SCHED_FIFO priority 80 not permitted (EPERM: run as root"));
        assert!(lines[0].ends_with("running with the default scheduler"));
        assert!(lines[1].starts_with("pinning to CPU 1 not applied (EINVAL: CPU 1 is not"));
        assert!(lines[2].contains("ENOMEM") && lines[2].contains("RLIMIT_MEMLOCK"));
        assert!(lines.iter().all(|l| !l.contains('\n')));
        assert!(!all.all_applied());

        let ok = report(RtOutcome::Applied, RtOutcome::Applied, RtOutcome::Applied);
        assert_eq!(ok.warnings().count(), 0);
        assert!(ok.all_applied());

        let odd = report(
            refused(libc::ESRCH),
            RtOutcome::Applied,
            refused(libc::EPERM),
        );
        let lines: Vec<String> = odd.warnings().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].contains("not applied (ESRCH: "), "{}", lines[0]);
        assert!(lines[1].contains("CAP_IPC_LOCK"), "{}", lines[1]);
    }

    #[test]
    fn out_of_range_values_are_errors() {
        for priority in [0, 100, -1, i32::MIN, i32::MAX] {
            let s = RtSettings {
                priority: Some(priority),
                ..RtSettings::default()
            };
            assert_eq!(s.validate(), Err(RtError::Priority { priority }));
        }
        let cpus = configured_cpus();
        let s = RtSettings {
            cpu: Some(cpus),
            ..RtSettings::default()
        };
        assert_eq!(s.validate(), Err(RtError::Cpu { cpu: cpus, cpus }));
        assert_eq!(RtSettings::default().validate(), Ok(()));
    }

    #[test]
    #[cfg_attr(miri, ignore = "Miri does not support pthread_getattr_np")]
    fn the_stack_is_prefaulted_within_its_bounds() {
        assert_eq!(prefault_stack(DEFAULT_STACK_PREFAULT_BYTES), Ok(()));
        assert!(matches!(
            prefault_stack(usize::MAX),
            Err(RtError::StackTooSmall { .. })
        ));
    }
}
