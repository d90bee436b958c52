//! The transient run (MODEL.md §4–§6): fixed-step RK4 on the drive, the GCU ticking every
//! `controller.sample_s`, trace samples every `solver.output_interval_s`, metrics every step.
//! Here the entry points and the single run's loop; the ensemble's loop, which steps
//! several scenarios at once, in `ensemble.rs`; what both are made of in `parts.rs`.

use serde::Serialize;

use crate::Observer;
use crate::drive::{self, Inputs, Load, Plant, State};
use crate::metrics::Stats;
use crate::metrics::{Disturbance, Metrics, Verdict};
pub use crate::numerics::kernel::{Kernel, kernel_name};
use crate::numerics::lanes::{Fused, MulAdd, Separate};
use crate::profile::InputSchedule;
use crate::validate::ValidScenario;

mod ensemble;
mod parts;

pub use ensemble::{lanes_for, run_many_on};
pub(crate) use parts::check_stable;
use parts::{Events, Prepared, Start, Steps, finish, progress_every, report, step_parts};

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
/// the same order. Scenarios that share a ripple series (piston count, ripple on or off)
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
        if cusps[0] < h {
            start = split_step(
                m,
                plant,
                &mut profiles,
                &mut y,
                &mut stats,
                &inputs,
                (t, t_end, h),
                cusps,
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

/// The step of length h from t to t_end split at the ripple cusps within it (`cusps`, the times from
/// t, ascending, h where there is none; [`Plant::cusps_within`]): an RK4 step on each
/// side, so that none straddles r(θ)'s kink (MODEL.md §6). Each part's inputs are the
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
    cusps: [f64; 2],
) -> (f64, f64, f64, f64) {
    let x_cmd = start.x_cmd;
    let mut part_start = *start;
    let mut next = (0.0, 0.0, 0.0, 0.0);
    let (parts, count) = step_parts(cusps, (t, t_end, h));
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
