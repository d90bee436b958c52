//! The run's input schedule: the engine and load profiles as the drive sees them, one
//! span check a step between breakpoints, for one run and for the lanes of an ensemble.

use super::{Cursor, Profile};

/// A time within this fraction of a step of a step point is on it: the run's clock counts
/// n·h in floating point, which lands a rounding error off a profile's breakpoint or a
/// disturbance's time that is a whole number of steps.
pub const STEP_SLACK: f64 = 1e-6;
use crate::drive::RPM_PER_RAD_S;
use crate::numerics::f64s::{F64s, Mask};
use crate::numerics::lanes::MulAdd;

/// The run's inputs from its profiles, as the drive sees them: N2 with the CSD input speed
/// ω_in and its slope α_in, and the load P_L in W, at any time of a run that mostly moves
/// forward. Between breakpoints every input is a line in t ([`InputLines`], one span
/// check for all); at a breakpoint the profiles' cursors give the values and the next
/// lines.
pub struct InputSchedule<'a> {
    n2: Cursor<'a>,
    load: Cursor<'a>,
    /// The accessory gearbox's ratio: ω_in = ratio·N2 (rpm → rad/s).
    gearbox_ratio: f64,
    /// [`STEP_SLACK`] of the step: a step's end this close to a breakpoint is on it.
    slack: f64,
    /// Both profiles are linear on [from, until), so there every input is a line in t.
    lines: InputLines,
}

/// N2, ω_in and P_L (W) as value + slope·(t − origin) on [from, until), `until` a
/// millionth of a step short of the breakpoint that ends the span; α_in is the
/// slope of ω_in. Built where a step leaves the previous span: each value at the origin
/// is the one the cursors gave there.
#[derive(Debug, Clone, Copy)]
pub struct InputLines {
    pub from: f64,
    pub until: f64,
    pub origin: f64,
    pub n2: (f64, f64),
    pub omega_in: (f64, f64),
    pub power: (f64, f64),
}

impl InputLines {
    /// A span that holds no time, so that the first step builds the lines.
    pub const NONE: InputLines = InputLines {
        from: f64::INFINITY,
        until: f64::NEG_INFINITY,
        origin: 0.0,
        n2: (0.0, 0.0),
        omega_in: (0.0, 0.0),
        power: (0.0, 0.0),
    };

    /// (N2, ω_in, α_in, P_L) at t in [from, until).
    #[inline(always)]
    fn at<M: MulAdd>(&self, m: M, t: f64) -> (f64, f64, f64, f64) {
        let d = t - self.origin;
        let line = |(value, slope): (f64, f64)| m.mul_add(slope, d, value);
        (
            line(self.n2),
            line(self.omega_in),
            self.omega_in.1,
            line(self.power),
        )
    }
}

/// [`InputLines`] of L scenarios, lane by lane: within every lane's span, the
/// ensemble's inputs come from these by the same multiply-adds as the single run's.
#[derive(Debug, Clone, Copy)]
pub struct LineLanes<const L: usize> {
    from: F64s<L>,
    until: F64s<L>,
    origin: F64s<L>,
    n2: (F64s<L>, F64s<L>),
    omega_in: (F64s<L>, F64s<L>),
    power: (F64s<L>, F64s<L>),
}

impl<const L: usize> LineLanes<L> {
    /// Every lane [`InputLines::NONE`].
    pub fn none() -> LineLanes<L> {
        let mut lanes = LineLanes {
            from: F64s::ZERO,
            until: F64s::ZERO,
            origin: F64s::ZERO,
            n2: (F64s::ZERO, F64s::ZERO),
            omega_in: (F64s::ZERO, F64s::ZERO),
            power: (F64s::ZERO, F64s::ZERO),
        };
        for i in 0..L {
            lanes.set(i, &InputLines::NONE);
        }
        lanes
    }

    /// Puts `lines` in lane i.
    pub fn set(&mut self, i: usize, lines: &InputLines) {
        self.from.0[i] = lines.from;
        self.until.0[i] = lines.until;
        self.origin.0[i] = lines.origin;
        for (lanes, (value, slope)) in [
            (&mut self.n2, lines.n2),
            (&mut self.omega_in, lines.omega_in),
            (&mut self.power, lines.power),
        ] {
            lanes.0.0[i] = value;
            lanes.1.0[i] = slope;
        }
    }

    /// Whether t_mid and t_end lie in the lane's span, lane by lane.
    #[inline(always)]
    pub fn cover(&self, t_mid: F64s<L>, t_end: F64s<L>) -> Mask<L> {
        t_mid.ge(self.from).and(t_end.lt(self.until))
    }

    /// `InputLines::at` in every lane: (N2, ω_in, α_in, P_L).
    #[inline(always)]
    pub fn at<M: MulAdd>(&self, m: M, t: F64s<L>) -> [F64s<L>; 4] {
        let d = t - self.origin;
        let line = |(value, slope): (F64s<L>, F64s<L>)| slope.mul_add(m, d, value);
        [
            line(self.n2),
            line(self.omega_in),
            self.omega_in.1,
            line(self.power),
        ]
    }
}

impl<'a> InputSchedule<'a> {
    /// The schedule of an engine N2 profile (rpm) and a load profile (kW) through a
    /// gearbox of this ratio, for a run of step `step_s`.
    pub fn new(
        n2: &'a Profile,
        load: &'a Profile,
        gearbox_ratio: f64,
        step_s: f64,
    ) -> InputSchedule<'a> {
        InputSchedule {
            n2: n2.cursor(),
            load: load.cursor(),
            gearbox_ratio,
            slack: STEP_SLACK * step_s,
            lines: InputLines::NONE,
        }
    }

    /// The lines in force: where both profiles are linear, and every input on them.
    pub fn lines(&self) -> &InputLines {
        &self.lines
    }

    /// ω_in for an N2 (or its slope), rad/s: [`Plant::input_omega`](crate::drive::Plant::input_omega).
    #[inline(always)]
    fn input_omega(&self, n2_rpm: f64) -> f64 {
        self.gearbox_ratio * n2_rpm / RPM_PER_RAD_S
    }

    /// (N2 rpm, ω_in, α_in, P_L in W) from N2 and its slope and the load in kW.
    #[inline(always)]
    fn converted(&self, (n2, slope): (f64, f64), kw: f64) -> (f64, f64, f64, f64) {
        (n2, self.input_omega(n2), self.input_omega(slope), kw * 1e3)
    }

    /// (N2 rpm, ω_in, α_in, P_L in W) at t.
    #[inline(always)]
    pub fn at(&mut self, t: f64) -> (f64, f64, f64, f64) {
        let n2 = self.n2.eval(t);
        let (kw, _) = self.load.eval(t);
        self.converted(n2, kw)
    }

    /// The time from t to the first breakpoint of either profile inside the step from t
    /// to t_end (more than [`STEP_SLACK`] of a step from either end), or h when there is
    /// none: a profile's kink (or a load step) inside a step makes the step, and with it
    /// the run, first order in h, so the run splits the step there
    /// (`sim::split_step`). One compare while the step lies in the lines' span.
    #[inline(always)]
    pub fn breakpoint_within(&mut self, t: f64, t_end: f64, h: f64) -> f64 {
        let l = &self.lines;
        if t >= l.from && t_end < l.until {
            h
        } else {
            self.breakpoint_by_cursors(t, t_end, h)
        }
    }

    #[inline(never)]
    fn breakpoint_by_cursors(&mut self, t: f64, t_end: f64, h: f64) -> f64 {
        self.n2.eval(t);
        self.load.eval(t);
        let breakpoint = self.n2.span().1.min(self.load.span().1);
        if breakpoint > t + self.slack && breakpoint < t_end - self.slack {
            breakpoint - t
        } else {
            h
        }
    }

    /// The inputs over a step from t to t_end: at its middle, at its end, and at the next
    /// step's start, each (N2 rpm, ω_in, α_in, P_L in W). RK4 integrates the step on its
    /// own segment of the profiles, so the end is the profiles' left limit at t_end; the
    /// next step starts from their value there (right-continuous, MODEL.md §2). The two
    /// differ only where t_end is a breakpoint: a kink's slope or a load step's value
    /// taken at the end of the step before it would make the whole run first order in h.
    /// From the lines when both times lie inside their span, which is nearly always.
    #[inline(always)]
    pub fn step<M: MulAdd>(&mut self, m: M, t_mid: f64, t_end: f64) -> [(f64, f64, f64, f64); 3] {
        let l = &self.lines;
        if t_mid >= l.from && t_end < l.until {
            let end = l.at(m, t_end);
            [l.at(m, t_mid), end, end]
        } else {
            self.step_by_cursors(m, t_mid, t_end)
        }
    }

    /// [`InputSchedule::step`] from the cursors, which also give the lines of the span
    /// the step's middle lies in.
    #[inline(never)]
    fn step_by_cursors<M: MulAdd>(
        &mut self,
        m: M,
        t_mid: f64,
        t_end: f64,
    ) -> [(f64, f64, f64, f64); 3] {
        let n2_mid = self.n2.eval(t_mid);
        let (kw_mid, kw_slope) = self.load.eval(t_mid);
        let mid = self.converted(n2_mid, kw_mid);
        let (n2_from, n2_until) = self.n2.span();
        let (load_from, load_until) = self.load.span();
        let (n2, omega_in, alpha_in, power) = mid;
        let breakpoint = n2_until.min(load_until);
        self.lines = InputLines {
            from: n2_from.max(load_from),
            // The lines serve a step only if it ends clear of the breakpoint.
            until: breakpoint - self.slack,
            origin: t_mid,
            n2: (n2, n2_mid.1),
            omega_in: (omega_in, alpha_in),
            power: (power, kw_slope * 1e3),
        };
        let l = self.lines;
        if t_end < l.until {
            let end = l.at(m, t_end);
            [mid, end, end]
        } else if t_end <= breakpoint + self.slack {
            // The step ends on a breakpoint: its own segment up to it, the next from it.
            [mid, l.at(m, t_end), self.at(t_end.max(breakpoint))]
        } else {
            // A breakpoint inside the step, which then has a kink RK4 sees at its end.
            let end = self.at(t_end);
            [mid, end, end]
        }
    }
}
