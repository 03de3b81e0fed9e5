//! Loop statistics: fixed-bin histograms of wake-up lateness and tick
//! compute time. Allocated once; recording is O(1) and allocation-free.

/// Bin width below [`FINE_LIMIT_NS`], ns: a tick's compute is a few µs,
/// and 1 µs bins (reported at their upper edge) overstated its p99 by up
/// to a quarter.
const FINE_NS: u64 = 100;
/// Where the fine bins end and 1 µs bins begin, ns.
const FINE_LIMIT_NS: u64 = 100_000;

/// A histogram of durations: 0.1 µs bins up to 100 µs, then 1 µs bins up
/// to `bins_us` µs, plus overflow and the exact maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    counts: Box<[u64]>,
    /// Bins of [`FINE_NS`] at the start of `counts`.
    fine_bins: usize,
    overflow: u64,
    n: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Histogram {
    /// Covers 0 to `bins_us` µs (at least 1 µs).
    pub fn new(bins_us: usize) -> Self {
        let range_us = bins_us.max(1);
        let fine_us = range_us.min((FINE_LIMIT_NS / 1000) as usize);
        let fine_bins = fine_us * (1000 / FINE_NS) as usize;
        let bins = fine_bins + (range_us - fine_us);
        Self { counts: vec![0; bins].into_boxed_slice(), fine_bins, overflow: 0, n: 0, max_ns: 0, sum_ns: 0 }
    }

    /// The bin a duration falls in (possibly past the last: overflow).
    #[inline]
    fn bin(&self, ns: u64) -> usize {
        if ns < FINE_LIMIT_NS {
            (ns / FINE_NS) as usize
        } else {
            self.fine_bins + ((ns - FINE_LIMIT_NS) / 1000) as usize
        }
    }

    /// A bin's upper edge, µs.
    fn upper_edge_us(&self, b: usize) -> f64 {
        if b < self.fine_bins {
            // Divided, not multiplied by 0.1: 44 / 10 is 4.4 exactly rounded.
            (b + 1) as f64 / (1000 / FINE_NS) as f64
        } else {
            (FINE_LIMIT_NS / 1000) as f64 + (b - self.fine_bins + 1) as f64
        }
    }

    /// Records one duration. Real-time safe.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let b = self.bin(ns);
        match self.counts.get_mut(b) {
            Some(c) => *c += 1,
            None => self.overflow += 1,
        }
        self.n += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 / 1000.0
    }

    pub fn mean_us(&self) -> f64 {
        if self.n == 0 { 0.0 } else { self.sum_ns as f64 / self.n as f64 / 1000.0 }
    }

    /// The `q`-quantile, µs, as the upper edge of its bin (a conservative
    /// bound, at most 0.1 µs high below 100 µs); the exact maximum if it
    /// falls in the overflow.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let target = ((self.n as f64) * q).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (b, c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                return self.upper_edge_us(b);
            }
        }
        self.max_us()
    }

    /// Clears the counts (keeps the allocation).
    pub fn reset(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        self.overflow = 0;
        self.n = 0;
        self.max_ns = 0;
        self.sum_ns = 0;
    }

    /// Non-empty bins as `(upper edge µs, count)`, then the overflow.
    pub fn bins(&self) -> impl Iterator<Item = (f64, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(b, c)| (self.upper_edge_us(b), *c))
            .chain((self.overflow > 0).then_some((f64::INFINITY, self.overflow)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_bin_upper_edges() {
        let mut h = Histogram::new(200);
        for us in 0..200u64 {
            h.record(us * 1000 + 500);
        }
        // 0.1 µs bins below 100 µs: 99.5 µs is in [99.5, 99.6).
        assert_eq!(h.quantile_us(0.5), 99.6);
        assert_eq!(h.quantile_us(0.25), 49.6);
        // 1 µs bins above: 199.5 µs is in [199, 200).
        assert_eq!(h.quantile_us(1.0), 200.0);
        h.record(5_000_000);
        assert_eq!(h.quantile_us(1.0), 5000.0);
        assert_eq!(h.max_us(), 5000.0);
        assert_eq!(h.count(), 201);
    }

    #[test]
    fn a_few_microsecond_p99_is_resolved_to_a_tenth_not_rounded_up_to_the_next_microsecond() {
        let mut h = Histogram::new(5_000);
        for k in 0..1000u64 {
            h.record(4_000 + k % 7 * 50 + u64::from(k >= 990) * 2_000);
        }
        // 99 % of the samples are at most 4.3 µs, in [4.3, 4.4); 1 µs bins said 5.
        assert_eq!(h.quantile_us(0.99), 4.4);
        assert_eq!(h.bins().map(|b| b.1).sum::<u64>(), 1000);
        let edges: Vec<f64> = h.bins().map(|b| b.0).collect();
        assert_eq!(edges.first(), Some(&4.1));
        assert_eq!(edges.last(), Some(&6.4));
    }

    #[test]
    fn a_range_below_the_fine_limit_is_all_fine_bins() {
        let mut h = Histogram::new(10);
        h.record(9_950);
        h.record(10_000);
        assert_eq!(h.bins().collect::<Vec<_>>(), vec![(10.0, 1), (f64::INFINITY, 1)]);
    }
}
