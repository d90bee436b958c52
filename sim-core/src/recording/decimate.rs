//! The fewest-breakpoints line through a recording that stays within a tolerance of every
//! sample: Ramer–Douglas–Peucker on the vertical deviation (a profile is a function of
//! time, so the distance that matters is |value − line(t)|, not the perpendicular one).

use crate::profile::Profile;
use crate::scenario::Breakpoints;

/// The samples split where two share a time (a load step): each run is a function of
/// time, decimated on its own; the step stays a step.
fn runs(points: &[[f64; 2]]) -> impl Iterator<Item = &[[f64; 2]]> {
    points.chunk_by(|a, b| a[0] != b[0])
}

/// The line from `a` to `b` at `t`, computed as [`Profile`] computes it.
fn line(a: [f64; 2], b: [f64; 2], t: f64) -> f64 {
    a[1] + (b[1] - a[1]) / (b[0] - a[0]) * (t - a[0])
}

/// Breakpoints whose line is within `tolerance` of every sample (times non-decreasing; two
/// at one time are a step, kept). The first and last sample are always kept.
pub fn decimate(samples: &[[f64; 2]], tolerance: f64) -> Breakpoints {
    let mut out = Vec::new();
    for run in runs(samples) {
        let n = run.len();
        let mut keep = vec![false; n];
        keep[0] = true;
        keep[n - 1] = true;
        let mut spans = vec![(0, n - 1)];
        while let Some((a, b)) = spans.pop() {
            let (mut worst, mut at) = (0.0, a);
            for (i, p) in run.iter().enumerate().take(b).skip(a + 1) {
                let deviation = (p[1] - line(run[a], run[b], p[0])).abs();
                if deviation > worst {
                    (worst, at) = (deviation, i);
                }
            }
            if worst > tolerance {
                keep[at] = true;
                spans.push((a, at));
                spans.push((at, b));
            }
        }
        out.extend(run.iter().zip(&keep).filter(|(_, k)| **k).map(|(p, _)| *p));
    }
    out
}

/// The largest |profile(t) − value| over `samples`, the profile being `breakpoints` as the
/// simulator reads them, run by run (at a step both samples belong to their own side).
pub fn max_deviation(samples: &[[f64; 2]], breakpoints: &[[f64; 2]]) -> f64 {
    runs(samples)
        .zip(runs(breakpoints))
        .map(|(samples, points)| {
            let profile = Profile::new(points);
            samples
                .iter()
                .map(|[t, v]| (profile.value(*t) - v).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// At most `max_points` of `samples` for a plot: per bucket of time-ordered samples its
/// lowest and highest, in time order, so every peak shows.
pub fn thin(samples: &[[f64; 2]], max_points: usize) -> Breakpoints {
    if samples.len() <= max_points || max_points < 2 {
        return samples.to_vec();
    }
    let buckets = max_points / 2;
    let size = samples.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(max_points);
    for bucket in samples.chunks(size) {
        let by_value = |a: &&[f64; 2], b: &&[f64; 2]| a[1].total_cmp(&b[1]);
        let (low, high) = (
            bucket
                .iter()
                .enumerate()
                .min_by(|a, b| by_value(&a.1, &b.1)),
            bucket
                .iter()
                .enumerate()
                .max_by(|a, b| by_value(&a.1, &b.1)),
        );
        let (Some((i, low)), Some((j, high))) = (low, high) else {
            continue;
        };
        match i.cmp(&j) {
            std::cmp::Ordering::Less => out.extend([*low, *high]),
            std::cmp::Ordering::Greater => out.extend([*high, *low]),
            std::cmp::Ordering::Equal => out.push(*low),
        }
    }
    out
}
