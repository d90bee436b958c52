//! The pieces a transient run is made of, apart from the drive's step and its input
//! schedule (`profile::InputSchedule`): its clock, its start, the parts of a step split at
//! the ripple's cusps, the GCU's tick, the trace rows and the end. The single run's loop
//! (`mod.rs`) and the ensemble's (`ensemble.rs`) are both built of them.

use std::f64::consts::PI;

use super::{Outcome, PROGRESS_STEPS, SimError};
use crate::drive::{self, Inputs, Load, Plant, RPM_PER_RAD_S, State};
use crate::gcu::{FeedforwardLookup, FeedforwardMap, Pid};
use crate::metrics::{DisturbanceKind, Monitor, Schedule, Stats};
use crate::profile::{InputSchedule, Profile};
use crate::trace::{CHANNELS, TraceRow, idx};
use crate::validate::{ValidScenario, whole_steps};
use crate::{Flow, Observer};

/// What a run derives from its scenario before its first step.
pub(super) struct Prepared {
    pub plant: Plant,
    pub steps: Steps,
    pub n2: Profile,
    pub load: Profile,
    pub feedforward: FeedforwardMap,
}

impl Prepared {
    pub fn new(scenario: &ValidScenario) -> Prepared {
        let s = scenario.scenario();
        let plant = Plant::new(s);
        Prepared {
            feedforward: FeedforwardMap::new(s, &plant),
            plant,
            steps: Steps::new(scenario),
            n2: Profile::new(&s.engine.n2_rpm),
            load: Profile::new(&s.load.power_kw),
        }
    }

    pub fn profile_inputs(&self) -> InputSchedule<'_> {
        InputSchedule::new(&self.n2, &self.load, self.plant.gearbox_ratio, self.steps.h)
    }
}

/// Where a run starts (MODEL.md §5): on speed at t = 0, the PID holding the position
/// the on-speed state needs, the judges ready.
pub(super) struct Start<'a> {
    pub y: State,
    pub gcu: Gcu<'a>,
    pub monitor: Monitor,
    pub stats: Stats,
    /// (N2, ω_in, α_in, P_L) at t = 0.
    pub inputs: (f64, f64, f64, f64),
}

impl<'a> Start<'a> {
    pub fn new(
        scenario: &ValidScenario,
        prepared: &'a Prepared,
        profiles: &mut InputSchedule,
    ) -> Start<'a> {
        let s = scenario.scenario();
        let plant = &prepared.plant;
        let steps = prepared.steps;
        let mut feedforward = prepared.feedforward.lookup();
        let (n2_0, omega_in_0, _, power_0) = profiles.at(0.0);
        let on_speed = plant.on_speed(omega_in_0, Load::Power(power_0));
        let y = plant.initial_state(&on_speed);
        let stroke = plant.servo.stroke;
        let mut pid = Pid::new(
            s,
            stroke,
            feedforward.position_m(plant.input_rpm(n2_0)),
            on_speed.actuator_m,
        );
        let schedule =
            disturbance_schedule(scenario, &prepared.n2, &prepared.load, steps.h, steps.total);
        let mut cutouts = CutoutCursor::new(schedule.cutouts.clone());
        pid.active = !cutouts.covers(0);
        let monitor = Monitor::new(
            schedule,
            s.generator.frequency_hz,
            plant.omega_ref,
            plant.servo,
            plant.stored_energy(&y, omega_in_0),
        );
        Start {
            y,
            gcu: Gcu {
                pid,
                feedforward,
                cutouts,
                x_cmd: on_speed.actuator_m,
                theta_out_at_tick: 0.0,
                period: s.controller.sample_s,
                hz_per_rad: plant.pole_pairs / (2.0 * PI),
                frequency_hz: s.generator.frequency_hz,
                stroke,
            },
            monitor,
            stats: Stats::new(steps.h),
            inputs: profiles.at(0.0),
        }
    }
}

/// The parts of the step of length h from t to t_end split at the kinks within it
/// (`cuts`, the times from t, ascending, h where there is none: the ripple's cusps and a
/// profile breakpoint, `sim::cuts_within`): the first `count` of four, each as (its
/// start, its end) in time from t and its end's clock time. The last ends on the clock's t_end, whatever h's
/// rounding. The single run's split step and the ensemble's parts are these.
#[inline(always)]
pub(super) fn step_parts(
    cuts: [f64; 3],
    (t, t_end, h): (f64, f64, f64),
) -> ([(f64, f64, f64); 4], usize) {
    let mut parts = [(0.0, 0.0, 0.0); 4];
    let mut count = 0;
    let mut from = 0.0;
    for until in [cuts[0], cuts[1], cuts[2], f64::INFINITY] {
        let (until, until_t) = if until < h {
            (until, t + until)
        } else {
            (h, t_end)
        };
        if until <= from {
            continue;
        }
        parts[count] = (from, until, until_t);
        count += 1;
        from = until;
        if until_t == t_end {
            break;
        }
    }
    (parts, count)
}

/// The GCU between its ticks: the PID, the feedforward, the cut-outs and the held
/// command.
pub(super) struct Gcu<'a> {
    pub pid: Pid,
    feedforward: FeedforwardLookup<'a>,
    cutouts: CutoutCursor,
    /// The held actuator command, m.
    pub x_cmd: f64,
    theta_out_at_tick: f64,
    period: f64,
    pub hz_per_rad: f64,
    /// f_ref, Hz.
    pub frequency_hz: f64,
    stroke: f64,
}

impl Gcu<'_> {
    /// The tick at step n (MODEL.md §4): the PID on the mean frequency over the last
    /// period, from θ_out, plus the feedforward at N2, clamped to the stroke. Returns
    /// whether the command asked for more than the stroke (for
    /// [`Monitor::command_saturated`]).
    #[inline(always)]
    pub fn tick(
        &mut self,
        n: u64,
        theta_out: f64,
        n2: f64,
        plant: &Plant,
        t: f64,
    ) -> Result<bool, SimError> {
        // Mean frequency over the last period (MODEL.md §4 step 1).
        let measured = (theta_out - self.theta_out_at_tick) / self.period * self.hz_per_rad;
        self.theta_out_at_tick = theta_out;
        let error = self.frequency_hz - measured;
        let x_ff = self.feedforward.position_m(plant.input_rpm(n2));
        let connected = !self.cutouts.covers(n);
        let command = self.pid.tick(error, x_ff, connected);
        if !command.is_finite() {
            return Err(non_finite(
                "the GCU command (x_ff + PID output)",
                command,
                t,
            ));
        }
        let saturated = command.abs() > self.stroke;
        self.x_cmd = command.clamp(-self.stroke, self.stroke);
        Ok(saturated)
    }

    /// The trace row at step n (time t, state y, inputs at t) to the observer; a
    /// non-finite output ends the run instead, so no NaN or ∞ reaches a trace.
    #[inline(always)]
    pub fn sample(
        &self,
        plant: &Plant,
        y: &State,
        (n2, omega_in, alpha_in, power): (f64, f64, f64, f64),
        t: f64,
        observer: &mut impl Observer,
    ) -> Result<(), SimError> {
        let inputs = Inputs {
            omega_in,
            alpha_in,
            load: Load::Power(power),
            x_cmd: self.x_cmd,
        };
        let row = trace_row(plant, y, &inputs, t, n2, power, &self.pid, self.x_cmd);
        if let Some(channel) = row.iter().position(|v| !v.is_finite()) {
            return Err(non_finite(CHANNELS[channel].name, row[channel], t));
        }
        observer.sample(&row);
        Ok(())
    }
}

/// The end of a run at time t with state y and input speed ω_in: the metrics, the
/// disturbances and the verdicts, unless a metric is not finite.
pub(super) fn finish(
    monitor: Monitor,
    stats: &Stats,
    plant: &Plant,
    y: &State,
    omega_in: f64,
    t: f64,
) -> Result<Outcome, SimError> {
    let (metrics, disturbances, verdicts) = monitor.finish(stats, plant.stored_energy(y, omega_in));
    if let Some((name, value)) = metrics.values().into_iter().find(|(_, v)| !v.is_finite()) {
        return Err(non_finite(&format!("the metric {name}"), value, t));
    }
    Ok(Outcome {
        metrics,
        verdicts,
        disturbances,
        accuracy: None,
    })
}

/// How often a run of this length reports progress (and polls cancellation): every
/// 0.1 % of its steps, at most every [`PROGRESS_STEPS`].
pub(super) fn progress_every(steps: &Steps) -> u64 {
    PROGRESS_STEPS.min(steps.total.div_ceil(1000).max(1))
}

/// Reports progress after n of the run's steps: whether the observer stops the run.
#[inline(always)]
pub(super) fn report(observer: &mut impl Observer, n: u64, steps: &Steps) -> Result<(), SimError> {
    if observer.progress(n as f64 / steps.total as f64) == Flow::Stop {
        Err(SimError::Cancelled)
    } else {
        Ok(())
    }
}

/// The run's clock in whole steps.
#[derive(Debug, Clone, Copy)]
pub(super) struct Steps {
    pub h: f64,
    pub total: u64,
    pub output: u64,
    pub gcu: u64,
}

impl Steps {
    pub fn new(scenario: &ValidScenario) -> Steps {
        let s = scenario.scenario();
        let h = scenario.step_s();
        let whole = |v: f64| whole_steps(v, h).expect("validated as a whole multiple of step_s");
        Steps {
            h,
            total: whole(s.duration_s),
            output: whole(s.solver.output_interval_s),
            gcu: whole(s.controller.sample_s),
        }
    }
}

/// The steps at which the loop does more than integrate: GCU ticks, trace samples and
/// progress reports. The loop compares the step with `next` alone.
pub(super) struct Events {
    pub next: u64,
    pub tick: u64,
    pub sample: u64,
    pub progress: u64,
}

impl Events {
    /// The first tick at step `gcu`, the first sample at step 0, a progress report after
    /// every `progress_every` steps.
    pub fn new(steps: &Steps, progress_every: u64) -> Events {
        let mut events = Events {
            next: 0,
            tick: steps.gcu,
            sample: 0,
            progress: progress_every,
        };
        events.update();
        events
    }

    pub fn update(&mut self) {
        self.next = self.tick.min(self.sample).min(self.progress);
    }
}

/// Walks the PID cut-out windows (disjoint, sorted step ranges) with the run's clock.
pub(super) struct CutoutCursor {
    windows: Vec<(u64, u64)>,
    next: usize,
}

impl CutoutCursor {
    fn new(windows: Vec<(u64, u64)>) -> CutoutCursor {
        CutoutCursor { windows, next: 0 }
    }

    /// Whether step n lies in a window; n must not decrease between calls.
    #[inline]
    fn covers(&mut self, n: u64) -> bool {
        while self.next < self.windows.len() && self.windows[self.next].1 <= n {
            self.next += 1;
        }
        self.next < self.windows.len() && self.windows[self.next].0 <= n
    }
}

/// A non-finite state or a pressure beyond ten relief settings ends the run (MODEL.md §6).
#[inline]
pub(crate) fn check_stable(y: &State, plant: &Plant, t: f64) -> Result<(), SimError> {
    if is_stable(y, 10.0 * plant.hydraulics.relief_pressure) {
        Ok(())
    } else {
        Err(unstable(y, t))
    }
}

/// Whether every state variable is finite and |p| ≤ limit, after a step. Every step
/// asks, so this tests p and ω_m alone; the step makes the others finite, or leaves
/// them non-finite only with p:
/// - x is clamped to the stroke, which turns a NaN into a stop;
/// - θ_p and θ_m are wrapped into the ripple period, which turns a NaN or ±∞ into 0;
/// - θ_out integrates ω_out = k_c·ω_in + k_r·ω_m at the stages, and a non-finite stage
///   ω_m makes that stage's dp/dt, and so p, non-finite too (through the motor flow).
///
/// |p| ≤ limit fails for ±∞ and NaN; ω_m − ω_m is 0 when ω_m is finite, NaN otherwise.
#[allow(clippy::eq_op)] // v − v is the finiteness test
#[inline(always)]
fn is_stable(y: &State, limit: f64) -> bool {
    (y[drive::P].abs() <= limit) & (y[drive::OMEGA_M] - y[drive::OMEGA_M] == 0.0)
}

/// The error for an unstable state at t (cold: the run ends here).
#[cold]
#[inline(never)]
pub(super) fn unstable(y: &State, t: f64) -> SimError {
    let message = if y[drive::P].is_finite() && y[drive::OMEGA_M].is_finite() {
        format!(
            "the loop pressure reached {:.0} MPa, ten times the relief setting; the step \
             (solver.step_s) is likely too large for these parameters, or the PID gains too high",
            y[drive::P] * 1e-6
        )
    } else {
        "the state became non-finite; the step (solver.step_s) is likely too large for these \
         parameters, or the PID gains too high"
            .to_owned()
    };
    SimError::Unstable { time_s: t, message }
}

/// The error for a quantity that turned non-finite at t while the state stayed finite
/// (cold: the run ends here).
#[cold]
#[inline(never)]
pub(super) fn non_finite(quantity: &str, value: f64, t: f64) -> SimError {
    SimError::Unstable {
        time_s: t,
        message: format!(
            "{quantity} became {value}, not a finite number; the PID gains (controller.pid) \
             are likely too high, or the step (solver.step_s) too large for these parameters"
        ),
    }
}

/// The disturbances of MODEL.md §8 and the PID cut-outs, in steps.
fn disturbance_schedule(
    scenario: &ValidScenario,
    n2: &Profile,
    load: &Profile,
    h: f64,
    total_steps: u64,
) -> Schedule {
    let s = scenario.scenario();
    let duration = total_steps as f64 * h;
    let mut events: Vec<(f64, DisturbanceKind)> = Vec::new();
    events.extend(
        n2.kinks(duration)
            .into_iter()
            .map(|t| (t, DisturbanceKind::Engine)),
    );
    events.extend(
        load.kinks(duration)
            .into_iter()
            .map(|t| (t, DisturbanceKind::Load)),
    );
    for [t0, t1] in &s.controller.pid_disconnected {
        for (t, kind) in [
            (*t0, DisturbanceKind::PidDisconnect),
            (*t1, DisturbanceKind::PidReconnect),
        ] {
            if t > 0.0 && t < duration {
                events.push((t, kind));
            }
        }
    }
    Schedule::new(
        h,
        total_steps,
        events,
        &s.controller.pid_disconnected,
        s.controller.sample_s,
    )
}

/// One trace row of MODEL.md §7 at the step point.
#[allow(clippy::too_many_arguments)]
fn trace_row(
    plant: &Plant,
    y: &State,
    inputs: &Inputs,
    t: f64,
    n2: f64,
    power: f64,
    pid: &Pid,
    x_cmd: f64,
) -> TraceRow {
    let (_, sig, _) = plant.derivative(y, inputs);
    let lpm = 60_000.0;
    let mut row = [0.0; crate::trace::CHANNEL_COUNT];
    row[idx::TIME] = t;
    row[idx::N2] = n2;
    row[idx::INPUT_RPM] = inputs.omega_in * RPM_PER_RAD_S;
    row[idx::OUTPUT_RPM] = sig.omega_out * RPM_PER_RAD_S;
    row[idx::FREQUENCY] = plant.frequency_hz(sig.omega_out);
    row[idx::SWASHPLATE_DEG] = plant.servo.angle_deg(y[drive::X]);
    row[idx::ACTUATOR_MM] = y[drive::X] * 1e3;
    row[idx::ACTUATOR_CMD_MM] = x_cmd * 1e3;
    row[idx::PRESSURE_MPA] = y[drive::P] * 1e-6;
    row[idx::PUMP_FLOW] = sig.pump_flow * lpm;
    row[idx::MOTOR_FLOW] = sig.motor_flow * lpm;
    row[idx::LEAKAGE] = sig.leakage_flow * lpm;
    row[idx::MOTOR_RPM] = y[drive::OMEGA_M] * RPM_PER_RAD_S;
    row[idx::LOAD_KW] = power * 1e-3;
    row[idx::LOAD_TORQUE] = sig.load_torque;
    row[idx::MOTOR_TORQUE] = sig.motor_torque;
    row[idx::INPUT_POWER_KW] = sig.input_torque * inputs.omega_in * 1e-3;
    row[idx::PID_OUTPUT_MM] = pid.output * 1e3;
    row[idx::PID_ACTIVE] = if pid.active { 1.0 } else { 0.0 };
    row
}
