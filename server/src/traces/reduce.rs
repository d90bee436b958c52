//! The peak-preserving min/max reduction of a trace's columns.

/// Reduces columns (the first is time) to at most `max_points` samples, keeping each
/// channel's extremes: every bucket of consecutive samples yields its minimum and its
/// maximum in the order they occur, stamped with the bucket's first and last time.
pub fn min_max_reduce(columns: &[Vec<f64>], max_points: usize) -> Vec<Vec<f64>> {
    let n = columns.first().map_or(0, Vec::len);
    if n <= max_points || max_points < 2 {
        return columns.to_vec();
    }
    let buckets = max_points / 2;
    let bounds = |k: usize| (k * n / buckets, (k + 1) * n / buckets);
    columns
        .iter()
        .enumerate()
        .map(|(c, column)| {
            let mut reduced = Vec::with_capacity(buckets * 2);
            for k in 0..buckets {
                let (start, end) = bounds(k);
                let bucket = &column[start..end];
                if c == 0 {
                    reduced.extend([bucket[0], bucket[bucket.len() - 1]]);
                    continue;
                }
                let (mut lo, mut hi) = (0, 0);
                for (i, &v) in bucket.iter().enumerate() {
                    if v < bucket[lo] {
                        lo = i;
                    }
                    if v > bucket[hi] {
                        hi = i;
                    }
                }
                let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
                reduced.extend([bucket[first], bucket[second]]);
            }
            reduced
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_two_sample_spike_survives_reduction_to_1000_points() {
        let n = 40_001;
        let time: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let mut signal = vec![400.0; n];
        signal[23_456] = 450.0;
        signal[23_457] = 450.0;
        signal[30_000] = 350.0;
        let reduced = min_max_reduce(&[time, signal], 1000);
        assert_eq!(reduced[0].len(), 1000);
        assert!(reduced[1].contains(&450.0));
        assert!(reduced[1].contains(&350.0));
        assert!(reduced[0].windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn short_columns_are_returned_whole() {
        let columns = vec![vec![0.0, 1.0, 2.0], vec![5.0, 6.0, 7.0]];
        assert_eq!(min_max_reduce(&columns, 10), columns);
    }
}
