//! Breakpoint profiles (MODEL.md §2): linear between points, held before the first and
//! after the last, right-continuous at steps (the later of two points at one time wins).

mod schedule;

pub use schedule::{InputLines, InputSchedule, LineLanes, STEP_SLACK};

/// A validated breakpoint list with its segment slopes precomputed.
#[derive(Debug, Clone)]
pub struct Profile {
    times: Vec<f64>,
    values: Vec<f64>,
    /// `slopes[i]` is the slope of the segment from point i to point i + 1 (0 for a step).
    slopes: Vec<f64>,
}

impl Profile {
    /// Builds a profile from `[[t, value], ...]`; the points must be non-empty with
    /// non-decreasing times (validation guarantees it).
    pub fn new(points: &[[f64; 2]]) -> Profile {
        let times: Vec<f64> = points.iter().map(|p| p[0]).collect();
        let values: Vec<f64> = points.iter().map(|p| p[1]).collect();
        let slopes = points
            .windows(2)
            .map(|w| {
                let dt = w[1][0] - w[0][0];
                if dt > 0.0 {
                    (w[1][1] - w[0][1]) / dt
                } else {
                    0.0
                }
            })
            .collect();
        Profile {
            times,
            values,
            slopes,
        }
    }

    /// The value at time `t` (random access; the simulator uses a [`Cursor`]).
    pub fn value(&self, t: f64) -> f64 {
        self.at(self.segment(t), t).0
    }

    /// The index of the last point at or before `t`, or `None` before the first point.
    fn segment(&self, t: f64) -> Option<usize> {
        self.times.partition_point(|&ti| ti <= t).checked_sub(1)
    }

    /// Value and slope at `t`, given the segment index of `t`.
    #[inline]
    fn at(&self, segment: Option<usize>, t: f64) -> (f64, f64) {
        match segment {
            None => (self.values[0], 0.0),
            Some(i) if i + 1 == self.times.len() => (self.values[i], 0.0),
            Some(i) => {
                let slope = self.slopes[i];
                (self.values[i] + slope * (t - self.times[i]), slope)
            }
        }
    }

    /// Whether `segment` is what [`Profile::segment`] would find for `t`, without searching.
    /// The tests negate the search's own predicate `ti <= t`, so a NaN `t` agrees too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline]
    fn in_segment(&self, segment: Option<usize>, t: f64) -> bool {
        let times = &self.times;
        match segment {
            None => !(times[0] <= t),
            Some(i) => times[i] <= t && times.get(i + 1).is_none_or(|&next| !(next <= t)),
        }
    }

    /// Random access that remembers the segment of the previous call (see [`Lookup`]).
    pub fn lookup(&self) -> Lookup<'_> {
        Lookup {
            profile: self,
            segment: None,
        }
    }

    /// A cursor for evaluation at non-decreasing times in constant amortised cost.
    pub fn cursor(&self) -> Cursor<'_> {
        let mut cursor = Cursor {
            profile: self,
            segment: None,
            from: f64::INFINITY,
            until: f64::NEG_INFINITY,
            origin: 0.0,
            base: 0.0,
            slope: 0.0,
        };
        cursor.seek(f64::NEG_INFINITY);
        cursor
    }

    /// The times strictly inside `(0, end)` at which the value jumps or the slope changes:
    /// the disturbances this profile causes (MODEL.md §8).
    pub fn kinks(&self, end: f64) -> Vec<f64> {
        let mut kinks = Vec::new();
        let n = self.times.len();
        let mut i = 0;
        while i < n {
            // The group of points that share the time of point i.
            let mut j = i;
            while j + 1 < n && self.times[j + 1] == self.times[i] {
                j += 1;
            }
            let t = self.times[i];
            let slope_in = if i > 0 { self.slopes[i - 1] } else { 0.0 };
            let slope_out = if j + 1 < n { self.slopes[j] } else { 0.0 };
            let jumps = self.values[j] != self.values[i];
            let bends = (slope_out - slope_in).abs() > 1e-12 * slope_in.abs().max(slope_out.abs());
            if t > 0.0 && t < end && (jumps || bends) {
                kinks.push(t);
            }
            i = j + 1;
        }
        kinks
    }
}

/// Evaluates a [`Profile`] at times that mostly increase, without searching: it keeps
/// the segment that applies on [from, until) as a line, so an evaluation inside it is a
/// compare and a multiply-add, whatever the number of breakpoints.
#[derive(Debug, Clone)]
pub struct Cursor<'a> {
    profile: &'a Profile,
    segment: Option<usize>,
    from: f64,
    until: f64,
    origin: f64,
    base: f64,
    slope: f64,
}

impl Cursor<'_> {
    /// Value and slope at `t`: the slope is that of the segment containing `t`.
    #[inline(always)]
    pub fn eval(&mut self, t: f64) -> (f64, f64) {
        if !(t >= self.from && t < self.until) {
            self.seek(t);
        }
        self.line(t)
    }

    /// Value and slope at t0 and at t1 ≥ t0 (the middle and the end of a step): when both
    /// lie in the current segment, which is nearly always, one range check serves both.
    #[inline(always)]
    pub fn eval_pair(&mut self, t0: f64, t1: f64) -> ((f64, f64), (f64, f64)) {
        debug_assert!(t0 <= t1);
        if t0 >= self.from && t1 < self.until {
            (self.line(t0), self.line(t1))
        } else {
            (self.eval(t0), self.eval(t1))
        }
    }

    /// The times [from, until) on which the current segment's line holds.
    pub fn span(&self) -> (f64, f64) {
        (self.from, self.until)
    }

    /// The current segment's line at t.
    #[inline(always)]
    fn line(&self, t: f64) -> (f64, f64) {
        (self.base + self.slope * (t - self.origin), self.slope)
    }

    /// Moves to the segment containing `t`: forwards by walking, backwards by searching.
    #[inline(never)]
    fn seek(&mut self, t: f64) {
        let times = &self.profile.times;
        let behind = self.segment.is_some_and(|i| t < times[i]);
        if behind {
            self.segment = self.profile.segment(t);
        } else {
            let mut next = self.segment.map_or(0, |i| i + 1);
            while next < times.len() && times[next] <= t {
                next += 1;
            }
            self.segment = next.checked_sub(1);
        }
        let values = &self.profile.values;
        let last = times.len() - 1;
        (self.from, self.until, self.origin, self.base, self.slope) = match self.segment {
            None => (f64::NEG_INFINITY, times[0], 0.0, values[0], 0.0),
            Some(i) if i == last => (times[i], f64::INFINITY, 0.0, values[i], 0.0),
            Some(i) => (
                times[i],
                times[i + 1],
                times[i],
                values[i],
                self.profile.slopes[i],
            ),
        };
    }
}

/// [`Profile::value`] with memory: it first tries the segment of the previous call, so
/// arguments that wander slowly (the GCU's feedforward input speed) skip the binary
/// search. The value is computed by the same expression, so it is bit-identical.
#[derive(Debug, Clone)]
pub struct Lookup<'a> {
    profile: &'a Profile,
    segment: Option<usize>,
}

impl Lookup<'_> {
    /// The value at `t`, exactly as [`Profile::value`] gives it.
    #[inline]
    pub fn value(&mut self, t: f64) -> f64 {
        if !self.profile.in_segment(self.segment, t) {
            self.segment = self.profile.segment(t);
        }
        self.profile.at(self.segment, t).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn holds_outside_and_interpolates_inside() {
        let p = Profile::new(&[[1.0, 10.0], [3.0, 30.0]]);
        assert_eq!(p.value(0.0), 10.0);
        assert_eq!(p.value(2.0), 20.0);
        assert_eq!(p.value(5.0), 30.0);
    }

    #[test]
    fn a_step_is_right_continuous() {
        let p = Profile::new(&[[0.0, 20.0], [10.0, 20.0], [10.0, 40.0], [20.0, 40.0]]);
        assert_eq!(p.value(9.999), 20.0);
        assert_eq!(p.value(10.0), 40.0);
        assert_eq!(p.kinks(30.0), vec![10.0]);
    }

    #[test]
    fn kinks_are_ramp_ends_and_steps_inside_the_run() {
        // b737-mission engine profile: every interior point bends the profile.
        let p = Profile::new(&[
            [0.0, 8500.0],
            [3.0, 8500.0],
            [8.0, 12000.0],
            [14.0, 12000.0],
            [40.0, 12000.0],
        ]);
        assert_eq!(p.kinks(40.0), vec![3.0, 8.0]);
    }

    proptest! {
        /// A cursor walking forward agrees with random access, whatever the breakpoints.
        #[test]
        fn cursor_matches_random_access(
            mut times in proptest::collection::vec(0.0f64..10.0, 1..12),
            values in proptest::collection::vec(-100.0f64..100.0, 12),
            probes in proptest::collection::vec(-1.0f64..11.0, 1..50),
        ) {
            times.sort_by(f64::total_cmp);
            let points: Vec<[f64; 2]> = times.iter().zip(&values).map(|(&t, &v)| [t, v]).collect();
            let p = Profile::new(&points);
            let mut sorted = probes.clone();
            sorted.sort_by(f64::total_cmp);
            let mut c = p.cursor();
            for t in sorted {
                prop_assert_eq!(c.eval(t).0, p.value(t));
            }
            // Going backwards falls back to a search and stays right.
            let mut c = p.cursor();
            for t in probes {
                prop_assert_eq!(c.eval(t).0, p.value(t));
            }
        }

        /// A lookup agrees bit for bit with random access, in any order of arguments.
        #[test]
        fn lookup_matches_random_access(
            mut times in proptest::collection::vec(0.0f64..10.0, 1..12),
            values in proptest::collection::vec(-100.0f64..100.0, 12),
            probes in proptest::collection::vec(-1.0f64..11.0, 1..50),
        ) {
            times.sort_by(f64::total_cmp);
            // Repeated times make steps, which the lookup must handle like the search.
            if times.len() > 3 {
                times[2] = times[1];
            }
            let points: Vec<[f64; 2]> = times.iter().zip(&values).map(|(&t, &v)| [t, v]).collect();
            let p = Profile::new(&points);
            let mut lookup = p.lookup();
            let mut probes = probes;
            probes.extend(times.iter().copied());
            probes.push(f64::NAN);
            for t in probes {
                prop_assert_eq!(lookup.value(t).to_bits(), p.value(t).to_bits());
            }
        }

        /// Linear interpolation stays within the values of the segment's ends.
        #[test]
        fn values_stay_between_neighbours(
            mut times in proptest::collection::vec(0.0f64..10.0, 2..8),
            values in proptest::collection::vec(0.0f64..100.0, 8),
            t in 0.0f64..10.0,
        ) {
            times.sort_by(f64::total_cmp);
            let points: Vec<[f64; 2]> = times.iter().zip(&values).map(|(&t, &v)| [t, v]).collect();
            let p = Profile::new(&points);
            let lo = values[..points.len()].iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values[..points.len()].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let v = p.value(t);
            prop_assert!(v >= lo - 1e-9 && v <= hi + 1e-9);
        }
    }
}
