//! A small fixed-size log-linear histogram of durations (microsecond resolution below 128 µs,
//! then 64 sub-buckets per power of two: ≤ 1.6 % relative error), for latency and lateness
//! quantiles over a whole run without keeping every sample. About 9 KiB, no allocation after
//! construction.

use std::time::Duration;

const LINEAR: u64 = 128; // values below this (µs) have their own bucket
const SUB: u64 = 64; // sub-buckets per power of two above LINEAR
const MAX_SHIFT: u64 = 34; // up to ~2^40 µs (12 days); larger values land in the last bucket
const BUCKETS: usize = (LINEAR + MAX_SHIFT * SUB) as usize;

#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Box<[u64]>,
    total: u64,
    max_us: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket_of(us: u64) -> usize {
    if us < LINEAR {
        return us as usize;
    }
    let msb = 63 - u64::from(us.leading_zeros()); // >= 7
    let shift = msb - 6; // us >> shift is in [64, 128)
    if shift > MAX_SHIFT {
        return BUCKETS - 1;
    }
    let sub = (us >> shift) - SUB;
    (LINEAR + (shift - 1) * SUB + sub) as usize
}

/// Middle of a bucket, in µs.
fn bucket_mid(index: usize) -> f64 {
    let i = index as u64;
    if i < LINEAR {
        return i as f64;
    }
    let shift = (i - LINEAR) / SUB + 1;
    let sub = (i - LINEAR) % SUB;
    let lower = (SUB + sub) << shift;
    let width = 1u64 << shift;
    lower as f64 + (width as f64 - 1.0) / 2.0
}

impl Histogram {
    pub fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS].into_boxed_slice(),
            total: 0,
            max_us: 0,
        }
    }

    pub fn record(&mut self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
        if let Some(c) = self.counts.get_mut(bucket_of(us)) {
            *c += 1;
        }
        self.total += 1;
        self.max_us = self.max_us.max(us);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    pub fn max_ms(&self) -> f64 {
        self.max_us as f64 / 1000.0
    }

    /// The `q`-quantile (0..=1) in milliseconds, `None` when empty.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.total == 0 {
            return None;
        }
        let q = q.clamp(0.0, 1.0);
        // rank of the sample we want, 1-based
        let rank = ((q * self.total as f64).ceil() as u64).clamp(1, self.total);
        let mut seen = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let mid_us = bucket_mid(i).min(self.max_us as f64);
                return Some(mid_us / 1000.0);
            }
        }
        Some(self.max_ms())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_cover_their_values() {
        let mut last = 0usize;
        for us in 0..200_000u64 {
            let b = bucket_of(us);
            assert!(b >= last, "bucket order broken at {us}");
            last = b;
            let mid = bucket_mid(b);
            let err = (mid - us as f64).abs() / (us.max(1) as f64);
            assert!(err <= 1.0 / 64.0 + 1e-9, "{us} µs -> mid {mid}, err {err}");
        }
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn quantiles_of_a_uniform_spread() {
        let mut h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(Duration::from_micros(us));
        }
        let p50 = h.quantile_ms(0.5).unwrap();
        let p99 = h.quantile_ms(0.99).unwrap();
        assert!((p50 - 0.5).abs() < 0.01, "p50 {p50}");
        assert!((p99 - 0.99).abs() < 0.02, "p99 {p99}");
        assert_eq!(h.count(), 1000);
        assert!((h.max_ms() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn empty_has_no_quantile() {
        let mut h = Histogram::new();
        assert!(h.quantile_ms(0.5).is_none());
        h.record(Duration::from_millis(3));
        assert!(h.quantile_ms(0.5).is_some());
    }

    #[test]
    fn one_outlier_shows_in_p99_only_when_frequent() {
        let mut h = Histogram::new();
        for _ in 0..999 {
            h.record(Duration::from_micros(100));
        }
        h.record(Duration::from_millis(50));
        assert!(h.quantile_ms(0.99).unwrap() < 0.11);
        assert!((h.max_ms() - 50.0).abs() < 1e-9);
        assert!((h.quantile_ms(1.0).unwrap() - 50.0).abs() < 1.0);
    }
}
