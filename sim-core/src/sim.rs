//! The transient run (MODEL.md §4–§6): fixed-step RK4 on the drive, the GCU ticking every
//! `controller.sample_s`, trace samples every `solver.output_interval_s`, metrics every step.

use std::f64::consts::PI;

use serde::Serialize;

use crate::drive::{self, Inputs, Load, Plant, RPM_PER_RAD_S, State};
use crate::gcu::{FeedforwardMap, Pid};
use crate::metrics::{Disturbance, DisturbanceKind, Metrics, Monitor, Schedule, Stats, Verdict};
pub use crate::numerics::kernel::{Kernel, kernel_name};
use crate::numerics::lanes::{Fused, MulAdd, Separate};
use crate::profile::{Cursor, Profile};
use crate::trace::{CHANNELS, TraceRow, idx};
use crate::validate::{ValidScenario, whole_steps};
use crate::{Flow, Observer};

/// What a transient run computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    pub metrics: Metrics,
    pub verdicts: Vec<Verdict>,
    pub disturbances: Vec<Disturbance>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("numerically unstable at t = {time_s:.6} s: {message}")]
    Unstable { time_s: f64, message: String },
    #[error("the run was cancelled")]
    Cancelled,
}

/// Progress is reported (and cancellation polled) every this many steps at most.
pub(crate) const PROGRESS_STEPS: u64 = 4096;

/// How many trace rows a transient run of this scenario emits.
pub fn sample_count(scenario: &ValidScenario) -> usize {
    let steps = Steps::new(scenario);
    (steps.total / steps.output + 1) as usize
}

/// The run's clock in whole steps.
struct Steps {
    h: f64,
    total: u64,
    output: u64,
    gcu: u64,
}

impl Steps {
    fn new(scenario: &ValidScenario) -> Steps {
        let s = scenario.scenario();
        let h = s.solver.step_s;
        let whole = |v: f64| whole_steps(v, h).expect("validated as a whole multiple of step_s");
        Steps {
            h,
            total: whole(s.duration_s),
            output: whole(s.solver.output_interval_s),
            gcu: whole(s.controller.sample_s),
        }
    }
}

/// The profiles as the drive sees them: N2 with the CSD input speed and its slope,
/// and the load.
struct ProfileInputs<'a> {
    n2: Cursor<'a>,
    load: Cursor<'a>,
    plant: &'a Plant,
    /// Both profiles are linear on [from, until), so there every input is a line in t.
    lines: InputLines,
}

/// N2, ω_in and P_L (W) as value + slope·(t − origin) on [from, until); α_in is the
/// slope of ω_in. Built where a step leaves the previous span: each value at the origin
/// is the one the cursors gave there.
#[derive(Debug, Clone, Copy)]
struct InputLines {
    from: f64,
    until: f64,
    origin: f64,
    n2: (f64, f64),
    omega_in: (f64, f64),
    power: (f64, f64),
}

impl InputLines {
    /// A span that holds no time, so that the first step builds the lines.
    const NONE: InputLines = InputLines {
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

impl ProfileInputs<'_> {
    /// (N2 rpm, ω_in, α_in, P_L in W) from N2 and its slope and the load in kW, converted
    /// by [`Plant::input_omega`].
    #[inline(always)]
    fn converted(&self, (n2, slope): (f64, f64), kw: f64) -> (f64, f64, f64, f64) {
        let plant = self.plant;
        (
            n2,
            plant.input_omega(n2),
            plant.input_omega(slope),
            kw * 1e3,
        )
    }

    /// (N2 rpm, ω_in, α_in, P_L in W) at t.
    #[inline(always)]
    fn at(&mut self, t: f64) -> (f64, f64, f64, f64) {
        let n2 = self.n2.eval(t);
        let (kw, _) = self.load.eval(t);
        self.converted(n2, kw)
    }

    /// [`ProfileInputs::at`] at the middle and at the end of a step: from the lines
    /// when both times lie in their span, which is nearly always.
    #[inline(always)]
    fn step<M: MulAdd>(&mut self, m: M, t_mid: f64, t_end: f64) -> [(f64, f64, f64, f64); 2] {
        let l = &self.lines;
        if t_mid >= l.from && t_end < l.until {
            [l.at(m, t_mid), l.at(m, t_end)]
        } else {
            self.step_by_cursors(t_mid, t_end)
        }
    }

    /// [`ProfileInputs::step`] from the cursors, which then also give the next lines.
    #[inline(never)]
    fn step_by_cursors(&mut self, t_mid: f64, t_end: f64) -> [(f64, f64, f64, f64); 2] {
        let (n2_mid, n2_end) = self.n2.eval_pair(t_mid, t_end);
        let ((kw_mid, _), (kw_end, kw_slope)) = self.load.eval_pair(t_mid, t_end);
        let mid = self.converted(n2_mid, kw_mid);
        let end = self.converted(n2_end, kw_end);
        let (n2_from, n2_until) = self.n2.span();
        let (load_from, load_until) = self.load.span();
        let (n2, omega_in, alpha_in, power) = end;
        self.lines = InputLines {
            from: n2_from.max(load_from),
            until: n2_until.min(load_until),
            origin: t_end,
            n2: (n2, n2_end.1),
            omega_in: (omega_in, alpha_in),
            power: (power, kw_slope * 1e3),
        };
        [mid, end]
    }
}

/// The steps at which the loop does more than integrate: GCU ticks, trace samples and
/// progress reports. The loop compares the step with `next` alone.
struct Events {
    next: u64,
    tick: u64,
    sample: u64,
    progress: u64,
}

impl Events {
    fn update(&mut self) {
        self.next = self.tick.min(self.sample).min(self.progress);
    }
}

/// Runs the `transient` analysis: trace rows go to the observer, metrics come back.
///
/// On a CPU with fused multiply-add (FMA, with AVX's three-operand instructions) the
/// run is compiled for it and its multiply-adds are rounded once; elsewhere each is a
/// multiply and an add. The two differ by rounding only: the test
/// `the_fused_and_the_portable_kernel_agree` holds them to that.
pub fn run(scenario: &ValidScenario, observer: &mut impl Observer) -> Result<Outcome, SimError> {
    run_on(Kernel::detect(), scenario, observer)
}

/// Runs a batch of scenarios, each with its own observer, and gives each one's outcome in
/// the same order. Today they run one after another on [`run`]'s kernel; an ensemble
/// kernel that steps several members at once in vector lanes plugs in here, so callers
/// hand over batches already.
///
/// # Panics
/// If `scenarios` and `observers` differ in length.
pub fn run_many<O: Observer>(
    scenarios: &[&ValidScenario],
    observers: &mut [O],
) -> Vec<Result<Outcome, SimError>> {
    assert_eq!(
        scenarios.len(),
        observers.len(),
        "one observer per scenario"
    );
    let kernel = Kernel::detect();
    scenarios
        .iter()
        .zip(observers.iter_mut())
        .map(|(scenario, observer)| run_on(kernel, scenario, observer))
        .collect()
}

/// [`run`] on the given kernel.
pub fn run_on(
    kernel: Kernel,
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Outcome, SimError> {
    match kernel {
        // SAFETY: a `Fused` exists only once `Fused::detect` has found FMA, and says
        // AVX-512 only where it found that too.
        #[cfg(target_arch = "x86_64")]
        Kernel::Fused(fused) if fused.avx512() => unsafe {
            run_fma_avx512(fused, scenario, observer)
        },
        #[cfg(target_arch = "x86_64")]
        Kernel::Fused(fused) => unsafe { run_fma(fused, scenario, observer) },
        _ => run_with(Separate, scenario, observer),
    }
}

/// [`run`] compiled for FMA (which implies AVX).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
fn run_fma(
    fused: Fused,
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Outcome, SimError> {
    run_with(fused, scenario, observer)
}

/// [`run_fma`] with AVX-512's 32 registers (the same instructions otherwise, so the
/// same results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx512f,avx512vl")]
fn run_fma_avx512(
    fused: Fused,
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Outcome, SimError> {
    run_with(fused, scenario, observer)
}

/// [`run`] with its multiply-adds rounded as `m` says.
#[inline(always)]
fn run_with<M: MulAdd>(
    m: M,
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Outcome, SimError> {
    let s = scenario.scenario();
    let plant = Plant::new(s);
    let steps = Steps::new(scenario);
    let h = steps.h;
    let n2_profile = Profile::new(&s.engine.n2_rpm);
    let load_profile = Profile::new(&s.load.power_kw);
    let mut profiles = ProfileInputs {
        n2: n2_profile.cursor(),
        load: load_profile.cursor(),
        plant: &plant,
        lines: InputLines::NONE,
    };
    let feedforward_map = FeedforwardMap::new(s, &plant);
    let mut feedforward = feedforward_map.lookup();
    let stroke = plant.servo.stroke;

    let (n2_0, omega_in_0, _, power_0) = profiles.at(0.0);
    let on_speed = plant.on_speed(omega_in_0, Load::Power(power_0));
    let mut y = plant.initial_state(&on_speed);
    let mut x_cmd = on_speed.actuator_m;
    let mut pid = Pid::new(
        s,
        stroke,
        feedforward.position_m(plant.input_rpm(n2_0)),
        on_speed.actuator_m,
    );

    let schedule = disturbance_schedule(scenario, &n2_profile, &load_profile, h, steps.total);
    let mut cutouts = CutoutCursor::new(schedule.cutouts.clone());
    pid.active = !cutouts.covers(0);
    let mut monitor = Monitor::new(
        schedule,
        s.generator.frequency_hz,
        plant.omega_ref,
        plant.servo,
        plant.stored_energy(&y, omega_in_0),
    );
    let mut stats = Stats::new(h);
    let mut theta_out_at_tick = 0.0;
    let period = s.controller.sample_s;
    let hz_per_rad = plant.pole_pairs / (2.0 * PI);

    // Profiles at the start of the current step, reused from the end of the previous one.
    let mut start = profiles.at(0.0);
    // Progress is reported after every `progress_every` steps, before the next step's
    // tick; the first tick is at step `gcu` and the first sample at step 0.
    let progress_every = PROGRESS_STEPS.min(steps.total.div_ceil(1000).max(1));
    let mut events = Events {
        next: 0,
        tick: steps.gcu,
        sample: 0,
        progress: progress_every,
    };
    events.update();
    let mut t = 0.0;
    let mut steps_done = 0.0;
    let step = plant.step_size(h);

    for n in 0..=steps.total {
        let (n2, omega_in, alpha_in, power) = start;
        let inputs = Inputs {
            omega_in,
            alpha_in,
            load: Load::Power(power),
            x_cmd,
        };

        if n == events.next {
            if n == events.progress {
                events.progress += progress_every;
                if observer.progress(n as f64 / steps.total as f64) == Flow::Stop {
                    return Err(SimError::Cancelled);
                }
            }
            if n == events.tick {
                events.tick += steps.gcu;
                // Mean frequency over the last period (MODEL.md §4 step 1).
                let measured = (y[drive::THETA_OUT] - theta_out_at_tick) / period * hz_per_rad;
                theta_out_at_tick = y[drive::THETA_OUT];
                let error = s.generator.frequency_hz - measured;
                let x_ff = feedforward.position_m(plant.input_rpm(n2));
                let connected = !cutouts.covers(n);
                let command = pid.tick(error, x_ff, connected);
                if !command.is_finite() {
                    return Err(non_finite(
                        "the GCU command (x_ff + PID output)",
                        command,
                        t,
                    ));
                }
                monitor.command_saturated(n, command.abs() > stroke);
                #[cfg(test)]
                crate::metrics::judges::tap_tick(n, command.abs() > stroke);
                x_cmd = command.clamp(-stroke, stroke);
            }
            if n == events.sample {
                events.sample += steps.output;
                let inputs = Inputs { x_cmd, ..inputs };
                let row = trace_row(&plant, &y, &inputs, t, n2, power, &pid, x_cmd);
                // Every output is finite, or the run ends: no NaN or ∞ reaches a trace.
                if let Some(channel) = row.iter().position(|v| !v.is_finite()) {
                    return Err(non_finite(CHANNELS[channel].name, row[channel], t));
                }
                observer.sample(&row);
            }
            events.update();
        }
        let inputs = Inputs { x_cmd, ..inputs };

        let omega_out = plant.output_omega(omega_in, y[drive::OMEGA_M]);
        let frequency = omega_out * hz_per_rad;
        let error = frequency - s.generator.frequency_hz;
        stats.observe(frequency, error, y[drive::P], y[drive::X]);
        monitor.observe(n, omega_out, frequency, error, y[drive::X]);
        // The reference judges' hook: what the monitor saw, recorded in tests only.
        #[cfg(test)]
        crate::metrics::judges::tap_step(omega_out, frequency, y[drive::X]);
        if n == steps.total {
            break;
        }

        // (n + 1) as f64, counted in floating point: exact (integers below 2⁵³), and
        // cheaper than converting a u64.
        steps_done += 1.0;
        let t_end = steps_done * h;
        let [mid, end] = profiles.step(m, t + 0.5 * h, t_end);
        let inputs_at = |(_, omega_in, alpha_in, power): (f64, f64, f64, f64)| Inputs {
            omega_in,
            alpha_in,
            load: Load::Power(power),
            x_cmd,
        };
        let powers = plant.rk4_step(m, &mut y, &step, &inputs, &inputs_at(mid), &inputs_at(end));
        stats.add_energy(&powers);
        start = end;
        t = t_end;

        check_stable(&y, &plant, t_end)?;
    }
    observer.progress(1.0);

    let (metrics, disturbances, verdicts) =
        monitor.finish(&stats, plant.stored_energy(&y, start.1));
    if let Some((name, value)) = metrics.values().into_iter().find(|(_, v)| !v.is_finite()) {
        return Err(non_finite(&format!("the metric {name}"), value, t));
    }
    Ok(Outcome {
        metrics,
        verdicts,
        disturbances,
    })
}

/// Walks the PID cut-out windows (disjoint, sorted step ranges) with the run's clock.
struct CutoutCursor {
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
fn unstable(y: &State, t: f64) -> SimError {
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
fn non_finite(quantity: &str, value: f64, t: f64) -> SimError {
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
