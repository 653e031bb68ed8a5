//! [`PeriodicTimer`]: the control thread's fixed period, on absolute deadlines of
//! `CLOCK_MONOTONIC`; [`now_ns`]: that clock in nanoseconds.
//!
//! # Decisions
//!
//! * **Absolute deadlines.** Deadline `k` is `start_ns + k * period_ns`, and the
//!   thread sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` until it. A
//!   relative sleep of "period minus the time the cycle took" drifts by the wake-up
//!   latency every cycle; absolute deadlines do not drift. `CLOCK_MONOTONIC` does not
//!   jump when the wall clock is set (NTP slews its rate, which is what we want).
//! * **Keep phase, skip missed deadlines.** [`PeriodicTimer::wait`] first looks at the
//!   clock: every deadline that is already in the past (strictly before now) was
//!   missed, because the previous cycle (or whatever ran between two waits) ended
//!   after it. Those deadlines are skipped, counted in [`Tick::missed`], and the
//!   thread sleeps until the first deadline not yet past. A cycle that sleeps 3.5
//!   periods therefore costs 3 missed deadlines and the next tick is on the original
//!   grid. The alternative, running the missed cycles late back to back to catch up,
//!   feeds the robot a burst of stale setpoints and delays every later cycle; the
//!   controller integrates with the real time that passed, so skipping loses nothing
//!   but the skipped cycles. A deadline exactly at "now" is not missed.
//! * **[`Tick::index`] is the deadline's number** since the start (1 for the first),
//!   so `deadline_ns == start_ns + index * period_ns` always, and the index jumps by
//!   `missed + 1` from one tick to the next.
//! * **Signals:** `clock_nanosleep` interrupted by a signal (`EINTR`) is restarted on
//!   the same absolute deadline. The sleep repeats until the clock reads at least the
//!   deadline, so [`Tick::woke_ns`] `>=` [`Tick::deadline_ns`] always, and a failure
//!   that cannot happen with a valid deadline (`EINVAL`) falls back to a relative
//!   sleep rather than returning early.
//! * **Periods from 10 µs to 10 s** ([`MIN_PERIOD_NS`], [`MAX_PERIOD_NS`]): shorter
//!   is below what a Linux thread can be woken for reliably (the daemon runs at 1 to
//!   4 kHz), longer is a configuration mistake (seconds for milliseconds).
//! * No allocation after [`PeriodicTimer::new`]: the state is three integers and the
//!   calls are `clock_gettime` and `clock_nanosleep`.
//! * Linux (glibc or musl): `clock_nanosleep` with `TIMER_ABSTIME` on
//!   `CLOCK_MONOTONIC` is POSIX but macOS lacks it; the daemon targets Linux.
#![allow(unsafe_code)]

use std::mem::MaybeUninit;

use super::RtError;

/// The shortest period [`PeriodicTimer::new`] accepts (ns): 10 µs.
pub const MIN_PERIOD_NS: u64 = 10_000;
/// The longest period [`PeriodicTimer::new`] accepts (ns): 10 s.
pub const MAX_PERIOD_NS: u64 = 10_000_000_000;

const NS_PER_S: u64 = 1_000_000_000;

/// `CLOCK_MONOTONIC` now (ns since an arbitrary point before the process started,
/// typically the boot). Never allocates.
pub fn now_ns() -> u64 {
    let mut ts = MaybeUninit::<libc::timespec>::uninit();
    // SAFETY: `ts` is valid for writes of a `timespec`; `clock_gettime` writes it
    // completely when it returns 0.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, ts.as_mut_ptr()) };
    if r != 0 {
        // Only for an invalid clock id or pointer, neither of which this is.
        return 0;
    }
    // SAFETY: `clock_gettime` returned 0, so it initialized `ts`.
    let ts = unsafe { ts.assume_init() };
    let s = u64::try_from(ts.tv_sec).unwrap_or(0);
    let ns = u64::try_from(ts.tv_nsec).unwrap_or(0);
    s.saturating_mul(NS_PER_S).saturating_add(ns)
}

/// `ns` of `CLOCK_MONOTONIC` as a `timespec`.
fn timespec_of(ns: u64) -> libc::timespec {
    // Zeroed rather than a struct literal: on some 32-bit targets `timespec` has
    // private padding fields.
    // SAFETY: `timespec` is plain integers, for which all-zero bytes are valid.
    let mut ts: libc::timespec = unsafe { MaybeUninit::zeroed().assume_init() };
    // Seconds since boot fit in `time_t` (even a 32-bit one, for 68 years).
    ts.tv_sec = (ns / NS_PER_S) as libc::time_t;
    // < 1e9, which fits in every `c_long`.
    ts.tv_nsec = (ns % NS_PER_S) as libc::c_long;
    ts
}

/// Sleeps until `CLOCK_MONOTONIC` reads at least `deadline_ns`; returns the reading.
fn sleep_until(deadline_ns: u64) -> u64 {
    let ts = timespec_of(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid `timespec`; the remaining-time pointer may be null
        // with `TIMER_ABSTIME` (it is not written for absolute sleeps).
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        let now = now_ns();
        if now >= deadline_ns {
            return now;
        }
        if r != 0 && r != libc::EINTR {
            // Cannot happen for a valid deadline; do not return early if it does.
            std::thread::sleep(std::time::Duration::from_nanos(deadline_ns - now));
        }
        // r == 0 before the deadline (it does not happen) or EINTR: sleep again.
    }
}

/// One wake-up of a [`PeriodicTimer`]. All times are `CLOCK_MONOTONIC` (ns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// The deadline's number since the start (1 for the first deadline):
    /// `deadline_ns == start_ns + index * period_ns`.
    pub index: u64,
    /// The deadline this wake-up was for (ns).
    pub deadline_ns: u64,
    /// When the thread woke (ns); `>= deadline_ns`.
    pub woke_ns: u64,
    /// `woke_ns - deadline_ns` (ns).
    pub lateness_ns: u64,
    /// Deadlines skipped just before this one because they had passed before the wait
    /// began (the previous cycle overran); `index` is the previous tick's index plus
    /// `missed + 1`.
    pub missed: u64,
}

/// A fixed period on absolute `CLOCK_MONOTONIC` deadlines (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PeriodicTimer {
    period_ns: u64,
    start_ns: u64,
    /// The number of the next deadline to wait for.
    next_index: u64,
}

impl PeriodicTimer {
    /// A timer whose deadline 0 is now; the first [`wait`](Self::wait) returns at
    /// deadline 1, one period from now. Create it (or [`restart`](Self::restart) it)
    /// right before the loop, or the first wait reports the time since as missed
    /// deadlines.
    ///
    /// # Errors
    /// [`RtError::Period`] if `period_ns` is outside
    /// [[`MIN_PERIOD_NS`], [`MAX_PERIOD_NS`]] (0 included).
    pub fn new(period_ns: u64) -> Result<Self, RtError> {
        if !(MIN_PERIOD_NS..=MAX_PERIOD_NS).contains(&period_ns) {
            return Err(RtError::Period {
                period_ns,
                min_ns: MIN_PERIOD_NS,
                max_ns: MAX_PERIOD_NS,
            });
        }
        Ok(Self {
            period_ns,
            start_ns: now_ns(),
            next_index: 1,
        })
    }

    /// Moves deadline 0 to now (a new phase), as if the timer were created now.
    pub fn restart(&mut self) {
        self.start_ns = now_ns();
        self.next_index = 1;
    }

    /// The period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Deadline 0 (ns, `CLOCK_MONOTONIC`): when the timer was created or restarted.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// The deadline the next [`wait`](Self::wait) sleeps until if it is not already
    /// past (ns).
    pub fn next_deadline_ns(&self) -> u64 {
        self.deadline_of(self.next_index)
    }

    fn deadline_of(&self, index: u64) -> u64 {
        self.start_ns
            .saturating_add(index.saturating_mul(self.period_ns))
    }

    /// Sleeps until the next deadline that is not already past and returns its tick.
    /// Deadlines already past are skipped and counted in [`Tick::missed`]. Never
    /// allocates.
    pub fn wait(&mut self) -> Tick {
        self.wait_with(false)
    }

    /// [`PeriodicTimer::wait`], spinning on the clock instead of sleeping (the CPU
    /// never idles). For a control thread on a CPU of its own: an idle CPU (a virtual
    /// machine's vCPU above all) loses its caches and takes longer to wake, which a
    /// busy wait avoids at the price of that CPU's time.
    pub fn wait_busy(&mut self) -> Tick {
        self.wait_with(true)
    }

    fn wait_with(&mut self, busy: bool) -> Tick {
        let now = now_ns();
        let mut index = self.next_index;
        let mut deadline_ns = self.deadline_of(index);
        let mut missed = 0;
        if now > deadline_ns {
            // The first deadline at or after now: ceil((now - start) / period).
            let first = (now - self.start_ns).div_ceil(self.period_ns);
            missed = first - index;
            index = first;
            deadline_ns = self.deadline_of(index);
        }
        let woke_ns = if busy {
            loop {
                let t = now_ns();
                if t >= deadline_ns {
                    break t;
                }
                std::hint::spin_loop();
            }
        } else {
            sleep_until(deadline_ns)
        };
        self.next_index = index + 1;
        Tick {
            index,
            deadline_ns,
            woke_ns,
            lateness_ns: woke_ns - deadline_ns,
            missed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_wait_keeps_the_same_deadlines_as_sleeping() {
        let mut t = PeriodicTimer::new(1_000_000).expect("1 ms");
        let mut last = 0;
        for _ in 0..50 {
            let tick = t.wait_busy();
            assert!(tick.index > last);
            assert_eq!(tick.deadline_ns, t.start_ns() + tick.index * t.period_ns());
            assert!(tick.woke_ns >= tick.deadline_ns);
            last = tick.index;
        }
    }

    #[test]
    fn periods_out_of_range_are_refused() {
        for p in [0, 1, MIN_PERIOD_NS - 1, MAX_PERIOD_NS + 1, u64::MAX] {
            assert_eq!(
                PeriodicTimer::new(p),
                Err(RtError::Period {
                    period_ns: p,
                    min_ns: MIN_PERIOD_NS,
                    max_ns: MAX_PERIOD_NS
                })
            );
        }
        assert!(PeriodicTimer::new(MIN_PERIOD_NS).is_ok());
        assert!(PeriodicTimer::new(MAX_PERIOD_NS).is_ok());
    }

    #[test]
    fn timespec_splits_seconds_and_nanoseconds() {
        let ts = timespec_of(12 * NS_PER_S + 345);
        assert_eq!((ts.tv_sec, ts.tv_nsec), (12, 345));
    }

    #[test]
    fn the_clock_does_not_go_back() {
        let mut last = now_ns();
        assert!(last > 0);
        for _ in 0..1000 {
            let t = now_ns();
            assert!(t >= last);
            last = t;
        }
    }

    #[test]
    fn a_deadline_long_past_is_skipped_with_its_count() {
        let mut timer = PeriodicTimer::new(MIN_PERIOD_NS).expect("period");
        // Pretend the timer started 10.5 periods ago.
        timer.start_ns -= 10 * MIN_PERIOD_NS + MIN_PERIOD_NS / 2;
        let tick = timer.wait();
        // Deadlines 1..=10 (at least) had passed.
        assert!(tick.missed >= 10, "{tick:?}");
        assert_eq!(tick.index, tick.missed + 1);
        assert_eq!(
            tick.deadline_ns,
            timer.start_ns + tick.index * MIN_PERIOD_NS
        );
        assert!(tick.woke_ns >= tick.deadline_ns);
    }
}
