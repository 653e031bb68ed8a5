//! [`LatenessHistogram`]: a fixed log2 histogram of durations (ns); [`CycleStats`]:
//! the control loop's timing record (cycles, overruns, worst cases, two histograms).
//!
//! Both are `Copy`, `#[repr(C)]` of `u64`s and never allocate, so the control thread
//! updates them every cycle and hands a copy to the publisher through the ring.
//!
//! # Decisions
//!
//! * **Bins by powers of two of microseconds**: bin 0 holds `[0, 1)` µs, bin `k`
//!   (`1 <= k <= 30`) holds `[2^(k-1), 2^k)` µs, and the last bin (31) everything
//!   from `2^30` µs (about 18 minutes) up. Relative resolution is a factor of two at
//!   every scale, from wake-up jitter (µs) to a stalled cycle (ms, s), in 32 counters.
//!   The bin of a value is one division and one `leading_zeros`.
//! * **Quantiles are upper bounds**: [`LatenessHistogram::quantile_ns`] returns the
//!   upper edge of the bin that holds the q-quantile, or the largest value recorded
//!   if that is smaller (always so in the last bin, which has no upper edge). The
//!   true quantile is in `[bin_lower_edge_ns(k), quantile_ns(q)]`. The q-quantile is
//!   the sample of rank `ceil(q * count)` (at least 1) in sorted order.
//! * **What an overrun is** (in [`CycleStats::record`]): a cycle whose work ended
//!   *after the next deadline* (`compute_end_ns > deadline_ns + period_ns`), i.e. one
//!   that makes the timer skip at least one deadline. A wake-up later than the
//!   threshold given to [`CycleStats::new`] is counted separately as a *late
//!   wake-up*: it is the kernel's latency, not the cycle's, and need not cost a
//!   deadline. The deadlines the timer skipped ([`Tick::missed`]) are summed too.
//! * Counters saturate at `u64::MAX` instead of wrapping (out of reach at 4 kHz).

use super::Tick;

/// Bins of a [`LatenessHistogram`].
pub const HISTOGRAM_BINS: usize = 32;

const NS_PER_US: u64 = 1_000;

/// A log2 histogram of durations (ns) with [`HISTOGRAM_BINS`] fixed bins; see the
/// module docs for the bin edges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct LatenessHistogram {
    bins: [u64; HISTOGRAM_BINS],
    count: u64,
    sum_ns: u64,
    max_ns: u64,
}

impl Default for LatenessHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatenessHistogram {
    /// An empty histogram.
    pub const fn new() -> Self {
        Self {
            bins: [0; HISTOGRAM_BINS],
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    /// The bin that holds `ns`.
    pub const fn bin_index(ns: u64) -> usize {
        let us = ns / NS_PER_US;
        if us == 0 {
            return 0;
        }
        // floor(log2(us)) + 1: `us` in [2^(k-1), 2^k) gives k.
        let k = (u64::BITS - us.leading_zeros()) as usize;
        if k < HISTOGRAM_BINS {
            k
        } else {
            HISTOGRAM_BINS - 1
        }
    }

    /// The smallest value bin `i` holds (ns); the last bin's for `i` beyond it.
    pub const fn bin_lower_edge_ns(i: usize) -> u64 {
        let i = if i < HISTOGRAM_BINS {
            i
        } else {
            HISTOGRAM_BINS - 1
        };
        if i == 0 { 0 } else { NS_PER_US << (i - 1) }
    }

    /// The end (exclusive) of bin `i` (ns); `u64::MAX` for the last bin, which has no
    /// upper edge, and for `i` beyond it.
    pub const fn bin_upper_edge_ns(i: usize) -> u64 {
        if i >= HISTOGRAM_BINS - 1 {
            u64::MAX
        } else {
            NS_PER_US << i
        }
    }

    /// Adds one value (ns).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let k = Self::bin_index(ns);
        self.bins[k] = self.bins[k].saturating_add(1);
        self.count = self.count.saturating_add(1);
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Adds every value of `other`, as if each had been recorded here.
    pub fn merge(&mut self, other: &Self) {
        for (a, b) in self.bins.iter_mut().zip(&other.bins) {
            *a = a.saturating_add(*b);
        }
        self.count = self.count.saturating_add(other.count);
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Values recorded.
    pub const fn count(&self) -> u64 {
        self.count
    }

    /// The largest value recorded (ns); 0 if none.
    pub const fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The sum of the values recorded (ns, saturating).
    pub const fn sum_ns(&self) -> u64 {
        self.sum_ns
    }

    /// The mean of the values recorded (ns); `None` if none.
    pub fn mean_ns(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ns as f64 / self.count as f64)
    }

    /// The counts per bin.
    pub const fn bins(&self) -> &[u64; HISTOGRAM_BINS] {
        &self.bins
    }

    /// An upper bound of the `q`-quantile (ns): the upper edge of the bin that holds
    /// the sample of rank `ceil(q * count)`, or the largest value recorded if smaller.
    /// `None` if the histogram is empty or `q` is not in `[0, 1]` (NaN included).
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        if self.count == 0 || !(0.0..=1.0).contains(&q) {
            return None;
        }
        // Rank in 1..=count (the float product is exact enough: counts far below 2^53).
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        for (i, n) in self.bins.iter().enumerate() {
            seen = seen.saturating_add(*n);
            if seen >= rank {
                return Some(Self::bin_upper_edge_ns(i).min(self.max_ns));
            }
        }
        // Unreachable (the bins sum to `count`), but never panic.
        Some(self.max_ns)
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        *self = Self::new();
    }
}

/// The control loop's timing record: cycles, overruns (see the module docs for the
/// exact definition), late wake-ups, missed deadlines, worst cases, and histograms of
/// wake-up lateness and compute time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct CycleStats {
    period_ns: u64,
    late_threshold_ns: u64,
    cycles: u64,
    overruns: u64,
    late_wakeups: u64,
    missed_deadlines: u64,
    worst_lateness_ns: u64,
    worst_compute_ns: u64,
    lateness: LatenessHistogram,
    compute: LatenessHistogram,
}

impl CycleStats {
    /// Empty statistics for a loop of period `period_ns` that counts a wake-up later
    /// than `late_threshold_ns` as late.
    pub const fn new(period_ns: u64, late_threshold_ns: u64) -> Self {
        Self {
            period_ns,
            late_threshold_ns,
            cycles: 0,
            overruns: 0,
            late_wakeups: 0,
            missed_deadlines: 0,
            worst_lateness_ns: 0,
            worst_compute_ns: 0,
            lateness: LatenessHistogram::new(),
            compute: LatenessHistogram::new(),
        }
    }

    /// Records one cycle: it woke at `tick` and its work ended at `compute_end_ns`
    /// (`CLOCK_MONOTONIC`, ns: [`now_ns`](super::now_ns) at the end of the work).
    /// Compute time is `compute_end_ns - tick.woke_ns` (0 if the clock reads earlier).
    #[inline]
    pub fn record(&mut self, tick: &Tick, compute_end_ns: u64) {
        let compute_ns = compute_end_ns.saturating_sub(tick.woke_ns);
        let next_deadline_ns = tick.deadline_ns.saturating_add(self.period_ns);
        self.cycles = self.cycles.saturating_add(1);
        if compute_end_ns > next_deadline_ns {
            self.overruns = self.overruns.saturating_add(1);
        }
        if tick.lateness_ns > self.late_threshold_ns {
            self.late_wakeups = self.late_wakeups.saturating_add(1);
        }
        self.missed_deadlines = self.missed_deadlines.saturating_add(tick.missed);
        self.worst_lateness_ns = self.worst_lateness_ns.max(tick.lateness_ns);
        self.worst_compute_ns = self.worst_compute_ns.max(compute_ns);
        self.lateness.record(tick.lateness_ns);
        self.compute.record(compute_ns);
    }

    /// Adds `other`'s counts and histograms (worst cases: the larger). The period and
    /// threshold stay this record's.
    pub fn merge(&mut self, other: &Self) {
        self.cycles = self.cycles.saturating_add(other.cycles);
        self.overruns = self.overruns.saturating_add(other.overruns);
        self.late_wakeups = self.late_wakeups.saturating_add(other.late_wakeups);
        self.missed_deadlines = self.missed_deadlines.saturating_add(other.missed_deadlines);
        self.worst_lateness_ns = self.worst_lateness_ns.max(other.worst_lateness_ns);
        self.worst_compute_ns = self.worst_compute_ns.max(other.worst_compute_ns);
        self.lateness.merge(&other.lateness);
        self.compute.merge(&other.compute);
    }

    /// The loop's period (ns).
    pub const fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The lateness above which a wake-up counts as late (ns).
    pub const fn late_threshold_ns(&self) -> u64 {
        self.late_threshold_ns
    }

    /// Cycles recorded.
    pub const fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Cycles whose work ended after the next deadline.
    pub const fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Cycles that woke more than the threshold after their deadline.
    pub const fn late_wakeups(&self) -> u64 {
        self.late_wakeups
    }

    /// Deadlines the timer skipped (the sum of [`Tick::missed`]).
    pub const fn missed_deadlines(&self) -> u64 {
        self.missed_deadlines
    }

    /// The largest wake-up lateness (ns).
    pub const fn worst_lateness_ns(&self) -> u64 {
        self.worst_lateness_ns
    }

    /// The largest compute time (ns).
    pub const fn worst_compute_ns(&self) -> u64 {
        self.worst_compute_ns
    }

    /// Wake-up lateness (ns) of every cycle.
    pub const fn lateness(&self) -> &LatenessHistogram {
        &self.lateness
    }

    /// Compute time (ns) of every cycle.
    pub const fn compute(&self) -> &LatenessHistogram {
        &self.compute
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bin_edges_follow_powers_of_two_of_microseconds() {
        assert_eq!(LatenessHistogram::bin_index(0), 0);
        assert_eq!(LatenessHistogram::bin_index(999), 0);
        assert_eq!(LatenessHistogram::bin_index(1_000), 1);
        assert_eq!(LatenessHistogram::bin_index(1_999), 1);
        assert_eq!(LatenessHistogram::bin_index(2_000), 2);
        assert_eq!(LatenessHistogram::bin_index(1_000_000), 10); // 1 ms in [512, 1024) µs
        assert_eq!(LatenessHistogram::bin_index(u64::MAX), HISTOGRAM_BINS - 1);
        for i in 0..HISTOGRAM_BINS {
            let lo = LatenessHistogram::bin_lower_edge_ns(i);
            let hi = LatenessHistogram::bin_upper_edge_ns(i);
            assert_eq!(LatenessHistogram::bin_index(lo), i);
            assert_eq!(LatenessHistogram::bin_index(hi - 1), i);
            if i + 1 < HISTOGRAM_BINS {
                assert_eq!(LatenessHistogram::bin_lower_edge_ns(i + 1), hi);
            }
        }
        assert_eq!(LatenessHistogram::bin_upper_edge_ns(usize::MAX), u64::MAX);
        assert_eq!(
            LatenessHistogram::bin_lower_edge_ns(usize::MAX),
            LatenessHistogram::bin_lower_edge_ns(HISTOGRAM_BINS - 1)
        );
    }

    #[test]
    fn empty_histograms_and_bad_quantiles_give_none() {
        let mut h = LatenessHistogram::new();
        assert_eq!(h.quantile_ns(0.5), None);
        assert_eq!(h.mean_ns(), None);
        h.record(1_500);
        for q in [f64::NAN, -0.1, 1.1, f64::INFINITY] {
            assert_eq!(h.quantile_ns(q), None);
        }
        assert_eq!(h.quantile_ns(0.0), Some(1_500));
        assert_eq!(h.quantile_ns(1.0), Some(1_500));
        h.record(u64::MAX);
        assert_eq!(h.quantile_ns(1.0), Some(u64::MAX));
        assert_eq!(h.sum_ns(), u64::MAX, "the sum saturates");
        h.clear();
        assert_eq!(h, LatenessHistogram::default());
    }

    #[test]
    fn an_overrun_is_a_cycle_that_ends_after_the_next_deadline() {
        let period = 1_000_000;
        let mut s = CycleStats::new(period, 50_000);
        let tick = |index: u64, lateness_ns: u64, missed: u64| Tick {
            index,
            deadline_ns: index * period,
            woke_ns: index * period + lateness_ns,
            lateness_ns,
            missed,
        };
        // On time, short.
        s.record(&tick(1, 10_000, 0), period + 200_000);
        // Ends exactly at the next deadline: not an overrun.
        s.record(&tick(2, 10_000, 0), 3 * period);
        // Ends 1 ns after it: an overrun.
        s.record(&tick(3, 10_000, 0), 4 * period + 1);
        // Woke late (above the threshold) after two skipped deadlines.
        s.record(&tick(6, 80_000, 2), 6 * period + 100_000);
        assert_eq!(s.cycles(), 4);
        assert_eq!(s.overruns(), 1);
        assert_eq!(s.late_wakeups(), 1);
        assert_eq!(s.missed_deadlines(), 2);
        assert_eq!(s.worst_lateness_ns(), 80_000);
        assert_eq!(s.worst_compute_ns(), period - 10_000 + 1);
        assert_eq!(s.lateness().count(), 4);
        assert_eq!(s.compute().max_ns(), period - 10_000 + 1);
        let mut twice = s;
        twice.merge(&s);
        assert_eq!(twice.cycles(), 8);
        assert_eq!(twice.overruns(), 2);
        assert_eq!(twice.worst_compute_ns(), s.worst_compute_ns());
        assert_eq!(twice.compute().count(), 8);
    }
}
