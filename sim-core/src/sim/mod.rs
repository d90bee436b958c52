//! The transient run (MODEL.md §4–§6): fixed-step RK4 on the drive, the GCU ticking every
//! `controller.sample_s`, trace samples every `solver.output_interval_s`, metrics every step.
//! Here the entry points and the single run's loop; the ensemble's loop, which steps
//! several scenarios at once, in `ensemble.rs`; what both are made of in `parts.rs`.

use serde::Serialize;

use crate::Observer;
use crate::accuracy::{self, Accuracy};
use crate::drive::{self, Inputs, Load, Plant, State};
use crate::metrics::Stats;
use crate::metrics::{Disturbance, Metrics, Verdict};
pub use crate::numerics::kernel::{Kernel, kernel_name};
use crate::numerics::lanes::{Fused, MulAdd, Separate};
use crate::profile::InputSchedule;
use crate::validate::ValidScenario;

mod ensemble;
mod parts;

pub use ensemble::lanes_for;
use ensemble::run_many_fixed_on;
pub(crate) use parts::check_stable;
use parts::{Events, Prepared, Start, Steps, finish, progress_every, report, step_parts};

/// What a transient run computed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    pub metrics: Metrics,
    pub verdicts: Vec<Verdict>,
    pub disturbances: Vec<Disturbance>,
    /// How accurate the run is, and why it took its step: always there in what [`run`]
    /// and [`run_many`] return.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<Accuracy>,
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

/// Runs the `transient` analysis: trace rows go to the observer, metrics come back.
///
/// On a CPU with fused multiply-add (FMA, with AVX's three-operand instructions) the
/// run is compiled for it and its multiply-adds are rounded once; elsewhere each is a
/// multiply and an add. The two differ by rounding only: the test
/// `the_fused_and_the_portable_kernel_agree` holds them to that.
///
/// The run has a companion at half its step, which measures its accuracy
/// ([`crate::accuracy`]): the outcome's `accuracy`. Where the step was chosen from
/// `solver.tolerance_hz` and the estimate exceeds it, the run is made again at half the
/// step (the observer is told by [`Observer::restart`]).
pub fn run(scenario: &ValidScenario, observer: &mut impl Observer) -> Result<Outcome, SimError> {
    run_on(Kernel::detect(), scenario, observer)
}

/// Runs a batch of scenarios, each with its own observer, and gives each one's outcome in
/// the same order, its accuracy measured as [`run`] measures it. Scenarios that share a ripple series (piston count, ripple on or off)
/// step together, several at once in the vector lanes of the ensemble kernel ([`lanes_for`]:
/// 8 with AVX-512, 4 with AVX2 and FMA, 2 elsewhere); a lane that finishes, fails or is
/// cancelled takes the next scenario. The lanes do [`run`]'s operations in its order, so
/// each scenario's outcome, trace and progress reports are its [`run`]'s to the bit,
/// whatever batch it runs in (the tests in `tests/ensemble.rs` hold them to that).
///
/// # Panics
/// If `scenarios` and `observers` differ in length.
pub fn run_many<O: Observer>(
    scenarios: &[&ValidScenario],
    observers: &mut [O],
) -> Vec<Result<Outcome, SimError>> {
    run_many_on(Kernel::detect(), scenarios, observers)
}

/// [`run`] on the given kernel.
pub fn run_on(
    kernel: Kernel,
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Outcome, SimError> {
    accuracy::run_on(kernel, scenario, observer)
}

/// [`run_many`] on the given kernel: the companions of the batch as one batch, then the
/// runs as another, each compared with its companion; a chosen step whose estimate
/// misses the tolerance is tried again alone ([`accuracy::settle`]).
///
/// # Panics
/// If `scenarios` and `observers` differ in length.
pub fn run_many_on<O: Observer>(
    kernel: Kernel,
    scenarios: &[&ValidScenario],
    observers: &mut [O],
) -> Vec<Result<Outcome, SimError>> {
    assert_eq!(
        scenarios.len(),
        observers.len(),
        "one observer per scenario"
    );
    let companions: Vec<ValidScenario> = scenarios
        .iter()
        .map(|s| accuracy::companion(s, s.step()))
        .collect();
    let mut companion_observers: Vec<accuracy::Companion<O>> = observers
        .iter_mut()
        .zip(scenarios)
        .map(|(o, s)| accuracy::Companion::new(o, sample_count(s)))
        .collect();
    let companion_refs: Vec<&ValidScenario> = companions.iter().collect();
    let companion_outcomes = run_many_fixed_on(kernel, &companion_refs, &mut companion_observers);
    let frequencies: Vec<Vec<f64>> = companion_observers
        .into_iter()
        .map(|c| c.frequencies)
        .collect();

    // The runs whose companion ran.
    let ran: Vec<usize> = (0..scenarios.len())
        .filter(|&i| companion_outcomes[i].is_ok())
        .collect();
    let mut runs: Vec<Option<Result<(Outcome, f64), SimError>>> =
        scenarios.iter().map(|_| None).collect();
    {
        let mut by_index: Vec<Option<&mut O>> = observers.iter_mut().map(Some).collect();
        let mut compared: Vec<accuracy::Compared<O>> = ran
            .iter()
            .map(|&i| accuracy::Compared::new(by_index[i].take().expect("once"), &frequencies[i]))
            .collect();
        let refs: Vec<&ValidScenario> = ran.iter().map(|&i| scenarios[i]).collect();
        let outcomes = run_many_fixed_on(kernel, &refs, &mut compared);
        for ((&i, outcome), c) in ran.iter().zip(outcomes).zip(&compared) {
            runs[i] = Some(outcome.map(|o| (o, c.difference_hz)));
        }
    }
    companion_outcomes
        .into_iter()
        .zip(runs)
        .zip(scenarios.iter().zip(observers.iter_mut()))
        .map(|((companion, run), (scenario, observer))| {
            companion?;
            let first = run.expect("a run for every companion that ran")?;
            accuracy::settle(kernel, scenario, scenario.step(), observer, Some(first))
        })
        .collect()
}

/// One fixed-step run at the scenario's step, without its accuracy (`Outcome::accuracy`
/// is `None`, and no companion runs): what [`accuracy`]'s tries are made of, and what a
/// run cost before issue 19 (the benchmarks compare with it).
pub fn run_fixed_on(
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
    let prepared = Prepared::new(scenario);
    let plant = &prepared.plant;
    let steps = prepared.steps;
    let h = steps.h;
    let mut profiles = prepared.profile_inputs();
    let Start {
        mut y,
        mut gcu,
        mut monitor,
        mut stats,
        inputs: mut start,
    } = Start::new(scenario, &prepared, &mut profiles);
    let frequency_ref = gcu.frequency_hz;
    let hz_per_rad = gcu.hz_per_rad;

    // Progress is reported after every `progress_every` steps, before the next step's
    // tick; the first tick is at step `gcu` and the first sample at step 0.
    let progress_every = progress_every(&steps);
    let mut events = Events::new(&steps, progress_every);
    let mut t = 0.0;
    let mut steps_done = 0.0;
    let step = plant.step_size(h);

    for n in 0..=steps.total {
        let (n2, omega_in, alpha_in, power) = start;

        if n == events.next {
            if n == events.progress {
                events.progress += progress_every;
                report(observer, n, &steps)?;
            }
            if n == events.tick {
                events.tick += steps.gcu;
                let saturated = gcu.tick(n, y[drive::THETA_OUT], n2, plant, t)?;
                monitor.command_saturated(n, saturated);
                #[cfg(test)]
                crate::metrics::judges::tap_tick(n, saturated);
            }
            if n == events.sample {
                events.sample += steps.output;
                gcu.sample(plant, &y, start, t, observer)?;
            }
            events.update();
        }
        let x_cmd = gcu.x_cmd;
        let inputs = Inputs {
            omega_in,
            alpha_in,
            load: Load::Power(power),
            x_cmd,
        };

        let omega_out = plant.output_omega(omega_in, y[drive::OMEGA_M]);
        let frequency = omega_out * hz_per_rad;
        let error = frequency - frequency_ref;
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
        let cusps = plant.cusps_within(&y, omega_in, alpha_in, h);
        let breakpoint = profiles.breakpoint_within(t, t_end, h);
        if cusps[0] < h || breakpoint < h {
            let cuts = cuts_within(cusps, breakpoint);
            start = split_step(
                m,
                plant,
                &mut profiles,
                &mut y,
                &mut stats,
                &inputs,
                (t, t_end, h),
                cuts,
            );
        } else {
            let [mid, end, next] = profiles.step(m, t + 0.5 * h, t_end);
            let powers =
                plant.rk4_step(m, &mut y, &step, &inputs, &at(mid, x_cmd), &at(end, x_cmd));
            stats.add_energy(&powers);
            start = next;
        }
        t = t_end;

        check_stable(&y, plant, t_end)?;
    }
    observer.progress(1.0);
    finish(monitor, &stats, plant, &y, start.1, t)
}

/// The step's inputs at one instant from the schedule's (N2, ω_in, α_in, P_L), with the
/// held command.
#[inline(always)]
fn at((_, omega_in, alpha_in, power): (f64, f64, f64, f64), x_cmd: f64) -> Inputs {
    Inputs {
        omega_in,
        alpha_in,
        load: Load::Power(power),
        x_cmd,
    }
}

/// The times within a step at which it is split, ascending, h where there is none: the
/// ripple's cusps ([`Plant::cusps_within`]) and a profile breakpoint
/// ([`InputSchedule::breakpoint_within`]).
#[inline(always)]
pub(crate) fn cuts_within(cusps: [f64; 2], breakpoint: f64) -> [f64; 3] {
    let [a, b] = cusps;
    if breakpoint < a {
        [breakpoint, a, b]
    } else if breakpoint < b {
        [a, breakpoint, b]
    } else {
        [a, b, breakpoint]
    }
}

/// The step of length h from t to t_end split at the times within it where the
/// derivative has a kink (`cuts`, from t, ascending, h where there is none;
/// [`cuts_within`]): the ripple's cusps and the profiles' breakpoints. An RK4 step on
/// each side, so that none straddles a kink (MODEL.md §6): across one, RK4 errs by O(h²)
/// a step, and the run is of first or second order. Each part's inputs are the
/// schedule's at its own middle and end, as a whole step's are; its energy is h_part/6
/// times its power sums. Returns the inputs at t_end, the next step's start. Inline: out
/// of line it would not be compiled for the run's FMA, and every multiply-add would be a
/// call.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn split_step<M: MulAdd>(
    m: M,
    plant: &Plant,
    profiles: &mut InputSchedule,
    y: &mut State,
    stats: &mut Stats,
    start: &Inputs,
    (t, t_end, h): (f64, f64, f64),
    cuts: [f64; 3],
) -> (f64, f64, f64, f64) {
    let x_cmd = start.x_cmd;
    let mut part_start = *start;
    let mut next = (0.0, 0.0, 0.0, 0.0);
    let (parts, count) = step_parts(cuts, (t, t_end, h));
    for &(from, until, until_t) in &parts[..count] {
        let part = plant.step_size(until - from);
        let [mid, end, after] = profiles.step(m, t + 0.5 * (from + until), until_t);
        let powers = plant.rk4_step(m, y, &part, &part_start, &at(mid, x_cmd), &at(end, x_cmd));
        stats.add_part_energy(&powers, part.h);
        part_start = at(after, x_cmd);
        next = after;
    }
    next
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use approx::assert_relative_eq;

    use super::*;
    use crate::Scenario;
    use crate::drive::{OMEGA_M, P, THETA_M, THETA_OUT, THETA_P, X};
    use crate::numerics::lanes::Separate;
    use crate::profile::Profile;

    /// Plain RK4 on `derivative` with constant inputs, angles unwrapped.
    fn plain_rk4(plant: &Plant, y: &State, h: f64, u: &Inputs) -> State {
        let f = |y: &State| plant.derivative(y, u).0;
        let k1 = f(y);
        let k2 = f(&(y + k1 * (0.5 * h)));
        let k3 = f(&(y + k2 * (0.5 * h)));
        let k4 = f(&(y + k3 * h));
        y + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
    }

    /// `n` plain RK4 steps from 0 to `h`, each split where the pump's angle reaches
    /// `cusp` (found by bisection on the unwrapped angle, not by the fast code's Newton).
    fn plain_split(plant: &Plant, y: &State, h: f64, u: &Inputs, n: usize, cusp: f64) -> State {
        let mut y = *y;
        let dt = h / n as f64;
        for _ in 0..n {
            let end = plain_rk4(plant, &y, dt, u);
            if y[THETA_P] < cusp && end[THETA_P] > cusp {
                let (mut lo, mut hi) = (0.0, dt);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if plain_rk4(plant, &y, mid, u)[THETA_P] < cusp {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let at = plain_rk4(plant, &y, lo, u);
                y = plain_rk4(plant, &at, dt - lo, u);
            } else {
                y = end;
            }
        }
        y
    }

    #[test]
    fn a_step_across_a_cusp_is_rk4_on_the_derivative_on_each_side_of_it() {
        // The defaults on speed, the pump's angle 0.3 h of turning short of its cusp at
        // θ = π/9, the motor's clear of one; the command off the position, so the
        // actuator moves too.
        let s = Scenario::default();
        let plant = Plant::new(&s);
        let (n2, load) = (
            Profile::new(&s.engine.n2_rpm),
            Profile::new(&s.load.power_kw),
        );
        let h = 1e-4;
        let mut profiles = InputSchedule::new(&n2, &load, plant.gearbox_ratio, h);
        let (_, omega_in, alpha_in, power) = profiles.at(0.0);
        let mut y = plant.initial_state(&plant.on_speed(omega_in, Load::Power(power)));
        let period = PI / 9.0;
        let omega_p = plant.pump_ratio * omega_in;
        y[THETA_P] = period - 0.3 * h * omega_p;
        y[THETA_M] = 0.5 * period;
        assert!(y[OMEGA_M].abs() * h < 0.4 * period);
        let u = Inputs {
            omega_in,
            alpha_in,
            load: Load::Power(power),
            x_cmd: y[X] + 2e-5,
        };

        let cusps = plant.cusps_within(&y, omega_in, alpha_in, h);
        assert_relative_eq!(cusps[0], 0.3 * h, max_relative = 1e-9);
        assert_eq!(cusps[1], h);
        let mut fast = y;
        let mut stats = Stats::new(h);
        split_step(
            Separate,
            &plant,
            &mut profiles,
            &mut fast,
            &mut stats,
            &u,
            (0.0, h, h),
            cuts_within(cusps, h),
        );
        let plain = plain_rk4(&plant, &plain_rk4(&plant, &y, 0.3 * h, &u), 0.7 * h, &u);
        for i in [P, OMEGA_M, THETA_OUT, X] {
            assert_relative_eq!(fast[i], plain[i], max_relative = 1e-12);
        }
        // The angles are kept modulo the period: the pump's is just past its cusp.
        assert_relative_eq!(fast[THETA_P], plain[THETA_P] - period, epsilon = 1e-12);
        assert_relative_eq!(fast[THETA_M], plain[THETA_M], max_relative = 1e-12);

        // Against a run of 1,000 plain steps split at the cusp, the split step errs by a
        // thousandth of what one step across the cusp errs by.
        let truth = plain_split(&plant, &y, h, &u, 1000, period);
        let across = plain_rk4(&plant, &y, h, &u);
        let error = |z: &State| (z[OMEGA_M] - truth[OMEGA_M]).abs();
        assert!(
            error(&plain) < 1e-3 * error(&across),
            "split {:e}, across {:e}",
            error(&plain),
            error(&across)
        );
    }

    #[test]
    fn a_step_across_a_breakpoint_is_split_at_it() {
        // An N2 kink at 0.35 h within the step: the step is split there, and each part is
        // plain RK4 with the part's own inputs.
        let mut s = Scenario::default();
        s.hydraulics.ripple = false;
        let h = 1e-4;
        s.engine.n2_rpm = vec![[0.0, 11_000.0], [0.35 * h, 11_000.0], [1.0, 12_000.0]];
        let plant = Plant::new(&s);
        let (n2, load) = (
            Profile::new(&s.engine.n2_rpm),
            Profile::new(&s.load.power_kw),
        );
        let mut profiles = InputSchedule::new(&n2, &load, plant.gearbox_ratio, h);
        let start = profiles.at(0.0);
        let y = plant.initial_state(&plant.on_speed(start.1, Load::Power(start.3)));
        assert_eq!(plant.cusps_within(&y, start.1, start.2, h), [h, h]);
        let breakpoint = profiles.breakpoint_within(0.0, h, h);
        assert_relative_eq!(breakpoint, 0.35 * h, max_relative = 1e-12);
        let mut fast = y;
        let mut stats = Stats::new(h);
        split_step(
            Separate,
            &plant,
            &mut profiles,
            &mut fast,
            &mut stats,
            &at(start, y[X]),
            (0.0, h, h),
            cuts_within([h, h], breakpoint),
        );
        // Before the kink the input is constant; after it, a ramp RK4 evaluates at each
        // stage's time.
        let first = plain_rk4(&plant, &y, 0.35 * h, &at(start, y[X]));
        let ramp = |t: f64| {
            let mut exact = InputSchedule::new(&n2, &load, plant.gearbox_ratio, h);
            at(exact.at(t), y[X])
        };
        let f = |y: &State, t: f64| plant.derivative(y, &ramp(t)).0;
        let (t0, dt) = (0.35 * h, 0.65 * h);
        let k1 = f(&first, t0);
        let k2 = f(&(first + k1 * (0.5 * dt)), t0 + 0.5 * dt);
        let k3 = f(&(first + k2 * (0.5 * dt)), t0 + 0.5 * dt);
        let k4 = f(&(first + k3 * dt), t0 + dt);
        let plain = first + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0);
        for i in [P, OMEGA_M, THETA_OUT, X] {
            assert_relative_eq!(fast[i], plain[i], max_relative = 1e-12);
        }
    }
}
