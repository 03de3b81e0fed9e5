//! Loop statistics: fixed-bin histograms of wake-up lateness and tick
//! compute time. Allocated once; recording is O(1) and allocation-free.

/// A histogram of durations in 1 µs bins up to `bins` µs, plus overflow and
/// exact maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    counts: Box<[u64]>,
    overflow: u64,
    n: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Histogram {
    pub fn new(bins_us: usize) -> Self {
        Self { counts: vec![0; bins_us.max(1)].into_boxed_slice(), overflow: 0, n: 0, max_ns: 0, sum_ns: 0 }
    }

    /// Records one duration. Real-time safe.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let b = (ns / 1000) as usize;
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
    /// bound); the exact maximum if it falls in the overflow.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let target = ((self.n as f64) * q).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (b, c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                return (b + 1) as f64;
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
            .map(|(b, c)| ((b + 1) as f64, *c))
            .chain((self.overflow > 0).then_some((f64::INFINITY, self.overflow)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_bin_upper_edges() {
        let mut h = Histogram::new(100);
        for us in 0..100u64 {
            h.record(us * 1000 + 500);
        }
        assert_eq!(h.quantile_us(0.5), 50.0);
        assert_eq!(h.quantile_us(0.99), 99.0);
        h.record(5_000_000);
        assert_eq!(h.quantile_us(1.0), 5000.0);
        assert_eq!(h.max_us(), 5000.0);
        assert_eq!(h.count(), 101);
    }
}
