//! The model against closed forms and the behaviour MODEL.md and issue 2 state; every
//! tolerance is written next to its assertion.

use std::f64::consts::PI;

use rustfft::{FftPlanner, num_complex::Complex};

mod common;
use common::{assert_frequencies_agree, assert_outcomes_agree, column, valid};
use sim_core::trace::channel_index;
use sim_core::{
    Analysis, Feedforward, Flow, NullObserver, Observer, Scenario, SimError, TraceRecorder,
    TraceRow, ValidScenario, preset, presets,
};

/// The outcome of a preset's transient run, trace not kept.
fn run_preset(name: &str) -> sim_core::Outcome {
    let scenario = valid(preset(name).expect("preset exists").scenario);
    sim_core::run(&scenario, &mut NullObserver).expect("run succeeds")
}

fn trace(s: &ValidScenario) -> Vec<TraceRow> {
    let mut rec = TraceRecorder::default();
    sim_core::run(s, &mut rec).expect("run succeeds");
    rec.rows
}

#[test]
fn constant_input_and_load_hold_400_hz() {
    // Issue 2: within ±0.01 Hz of 400 Hz for 10 s with ripple off.
    let mut s = Scenario {
        duration_s: 10.0,
        ..Scenario::default()
    };
    s.hydraulics.ripple = false;
    let s = valid(s);
    let mut rec = TraceRecorder::default();
    let outcome = sim_core::run(&s, &mut rec).unwrap();
    let f = column(&rec.rows, "frequency_hz");
    assert_eq!(f.len(), 10_001);
    let worst = f.iter().map(|v| (v - 400.0).abs()).fold(0.0, f64::max);
    assert!(worst < 0.01, "worst deviation {worst} Hz");
    // Every step, not just the samples (metrics are computed per step).
    assert!((outcome.metrics.frequency_min_hz - 400.0).abs() < 0.01);
    assert!((outcome.metrics.frequency_max_hz - 400.0).abs() < 0.01);
    assert!(outcome.verdicts.iter().all(|v| v.passed));
}

#[test]
fn characteristic_droop_matches_eq_10() {
    let p = preset("characteristic-table1").unwrap();
    assert_eq!(p.analysis, Analysis::Characteristic);
    let c = sim_core::characteristic(&valid(p.scenario.clone()), &mut NullObserver).unwrap();
    let speeds: Vec<f64> = c.curves.iter().map(|c| c.input_rpm).collect();
    assert_eq!(speeds, vec![4300.0, 4777.0, 5700.0, 6000.0, 6300.0, 8600.0]);
    // Closed form −k_r²·K/D_m² with D_m = c·tan γ_m, c = N·S·R/π, from the scenario itself.
    let h = &p.scenario.hydraulics;
    let d_m = f64::from(h.pistons) * h.piston_area_m2 * h.pitch_radius_m / PI
        * h.motor_angle_deg.to_radians().tan();
    let closed = -p.scenario.drive.ring_ratio.powi(2) * h.leakage_coefficient / (d_m * d_m);
    for curve in &c.curves {
        assert_eq!(curve.points.len(), 9);
        let rel = (curve.slope_rad_s_per_nm - closed).abs() / closed.abs();
        assert!(rel < 0.01, "{} rpm: slope off by {rel}", curve.input_rpm);
        assert!(
            (curve.closed_form_slope_rad_s_per_nm - closed).abs() < 1e-12,
            "reported closed form"
        );
        assert!(
            curve.r_squared > 0.999,
            "{} rpm: R² {}",
            curve.input_rpm,
            curve.r_squared
        );
        // Output speed falls as the torque rises.
        assert!(curve.points[8][1] < curve.points[0][1]);
    }
}

/// Frequency (Hz) of the largest spectral line of `signal` above `above_hz`.
fn spectral_peak(signal: &[f64], sample_s: f64, above_hz: f64) -> (f64, f64) {
    let n = signal.len();
    let mean = signal.iter().sum::<f64>() / n as f64;
    // Hann window against leakage from the slow hydraulic mode.
    let mut buf: Vec<Complex<f64>> = signal
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let w = 0.5 - 0.5 * (2.0 * PI * i as f64 / (n - 1) as f64).cos();
            Complex::new((v - mean) * w, 0.0)
        })
        .collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    let resolution = 1.0 / (n as f64 * sample_s);
    let first = (above_hz / resolution).ceil() as usize;
    let (bin, _) = buf[first..n / 2]
        .iter()
        .enumerate()
        .map(|(i, c)| (i + first, c.norm()))
        .fold((0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
    (bin as f64 * resolution, resolution)
}

#[test]
fn ripple_puts_the_pressure_spectrum_peak_at_2n_times_shaft_speed() {
    // The differential drive at 4777 input rpm and the direct drive at 6000 input rpm,
    // constant speed and load: the largest pressure line above the 9 Hz hydraulic mode
    // must sit at 2N = 18 times one unit's shaft frequency (pump or motor), within one bin.
    for (carrier_ratio, pump_ratio, input_rpm) in [(0.9375, 1.0, 4777.0), (0.0, 1.2, 6000.0)] {
        let mut s = Scenario {
            duration_s: 1.0,
            ..Scenario::default()
        };
        s.drive.carrier_ratio = carrier_ratio;
        s.drive.pump_ratio = pump_ratio;
        s.engine.n2_rpm = vec![[0.0, input_rpm / s.engine.gearbox_ratio]];
        // A sample every step of 1e-5 s: the ripple's 2N lines lie near 2 kHz.
        let h = 1e-5;
        s.solver.step_s = Some(h);
        s.solver.output_interval_s = h;
        let rows = trace(&valid(s.clone()));
        // Skip the first 0.2 s: ripple on, the start excites the hydraulic mode.
        let settled = &rows[20_000..];
        let pressure = column(settled, "pressure_mpa");
        let (peak_hz, bin_hz) = spectral_peak(&pressure, h, 50.0);
        let pump_hz = pump_ratio * input_rpm / 60.0;
        let motor_rpm = column(settled, "motor_rpm");
        let motor_hz = (motor_rpm.iter().sum::<f64>() / motor_rpm.len() as f64).abs() / 60.0;
        let candidates = [18.0 * pump_hz, 18.0 * motor_hz];
        assert!(
            candidates.iter().any(|c| (peak_hz - c).abs() <= bin_hz),
            "peak at {peak_hz} Hz, expected one of {candidates:?} (bin {bin_hz} Hz)"
        );
    }
}

/// MODEL.md §6's convergence rule as a test of the tolerance (issue 19): every preset's
/// default run, at the step chosen from its `solver.tolerance_hz`, is within that
/// tolerance of a run at a step ten times finer, over every trace sample (transient) or
/// every curve point (characteristic, as a frequency).
#[test]
fn every_presets_default_run_is_within_its_tolerance_of_a_run_ten_times_finer() {
    for p in presets() {
        let default = valid(p.scenario.clone());
        let tolerance = p.scenario.solver.tolerance_hz;
        let mut fine = p.scenario.clone();
        fine.solver.step_s = Some(default.step_s() / 10.0);
        let fine = valid(fine);
        match p.analysis {
            Analysis::Transient => {
                let a = column(&trace(&default), "frequency_hz");
                let b = column(&trace(&fine), "frequency_hz");
                assert_eq!(a.len(), b.len());
                let worst = a
                    .iter()
                    .zip(&b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= tolerance,
                    "{}: {worst} Hz at {} s against {tolerance} Hz",
                    p.name,
                    default.step_s()
                );
            }
            Analysis::Characteristic => {
                let a = sim_core::characteristic(&default, &mut NullObserver);
                let b = sim_core::characteristic(&fine, &mut NullObserver);
                let pole_pairs = f64::from(p.scenario.generator.poles) / 2.0;
                for (ca, cb) in a.unwrap().curves.iter().zip(&b.unwrap().curves) {
                    for (pa, pb) in ca.points.iter().zip(&cb.points) {
                        let df = (pa[1] - pb[1]).abs() / 60.0 * pole_pairs;
                        assert!(df <= tolerance, "{}: {df} Hz at {:?}", p.name, pa);
                    }
                }
            }
        }
    }
}

#[test]
fn energy_balances_on_the_b737_mission() {
    let outcome = run_preset("b737-mission");
    let e = &outcome.metrics.energy;
    let balance = e.input_kj - e.output_kj - e.losses_kj - e.stored_change_kj;
    // Issue 2: within 0.5 % of the input energy (MODEL.md expects ~1e-9).
    assert!(balance.abs() < 0.005 * e.input_kj, "residual {balance} kJ");
    assert!((balance - e.residual_kj).abs() < 1e-9);
    let parts = e.leakage_kj + e.relief_kj + e.viscous_kj + e.windage_kj;
    assert!((parts - e.losses_kj).abs() < 1e-9);
    // MODEL.md §8, checked independently of sim-core: E_in ≈ 1327 kJ, efficiency ≈ 94.6 %.
    assert!(
        (e.input_kj - 1327.0).abs() < 0.01 * 1327.0,
        "E_in {}",
        e.input_kj
    );
    assert!(
        (e.efficiency - 0.946).abs() < 0.003,
        "efficiency {}",
        e.efficiency
    );
}

#[test]
fn presets_reproduce_the_independently_checked_figures() {
    // MODEL.md §10: b737-mission spans 390.7–409.2 Hz; load-steps dips to about 384 Hz.
    let m = run_preset("b737-mission").metrics;
    assert!(
        (m.frequency_min_hz - 390.7).abs() < 0.3,
        "{}",
        m.frequency_min_hz
    );
    assert!(
        (m.frequency_max_hz - 409.2).abs() < 0.3,
        "{}",
        m.frequency_max_hz
    );
    let steps = run_preset("load-steps");
    assert!((steps.metrics.frequency_min_hz - 384.0).abs() < 1.0);
    // Back within ±2 % in about 0.05 s after the 10 → 45 kW step at 5 s.
    let step = steps
        .disturbances
        .iter()
        .find(|d| d.time_s == 5.0)
        .expect("the 5 s load step is a disturbance");
    let settling = step.settling_time_s.expect("settles");
    assert!(settling > 0.01 && settling < 0.1, "settling {settling} s");
}

fn verdict(outcome: &sim_core::Outcome, name: &str) -> bool {
    outcome
        .verdicts
        .iter()
        .find(|v| v.name == name)
        .expect("verdict exists")
        .passed
}

#[test]
fn test_stand_passes_acceptance_and_the_pid_gains_matter() {
    let stand = preset("test-stand").unwrap().scenario;
    let run = |s: Scenario| -> (sim_core::Outcome, Vec<TraceRow>) {
        let mut rec = TraceRecorder::default();
        let o = sim_core::run(&valid(s), &mut rec).unwrap();
        (o, rec.rows)
    };
    let (with_ff, rows) = run(stand.clone());
    assert!(verdict(&with_ff, "csd_acceptance"));
    // MODEL.md §10: test-stand stays within about 0.5 % of 400 Hz.
    let worst = column(&rows, "frequency_hz")
        .iter()
        .map(|f| (f - 400.0).abs() / 4.0)
        .fold(0.0, f64::max);
    assert!(worst < 0.6, "{worst} %");

    let mut no_ff = stand.clone();
    no_ff.controller.feedforward = Feedforward::None;
    assert!(verdict(&run(no_ff.clone()).0, "csd_acceptance"));

    let mut hot = no_ff;
    hot.controller.pid.kp = 1e-5;
    hot.controller.pid.ki = 5e-4;
    let (outcome, rows) = run(hot);
    assert!(!verdict(&outcome, "csd_acceptance"));
    // Sustained: over the last 10 s (constant 4300 input rpm from 19.375 s) the swing is
    // beyond ±2 % and does not die out (the second half swings at least half as much).
    let f = column(&rows, "frequency_hz");
    let swing = |a: usize, b: usize| {
        let w = &f[a..b];
        w.iter().copied().fold(f64::MIN, f64::max) - w.iter().copied().fold(f64::MAX, f64::min)
    };
    let (early, late) = (swing(20_000, 25_000), swing(25_000, 30_001));
    assert!(late > 16.0, "late swing {late} Hz");
    assert!(late > 0.5 * early, "decaying: {early} → {late} Hz");
}

#[test]
fn a_pid_cut_out_shows_the_leakage_droop() {
    // MODEL.md §10: 392–397 Hz while the PID is out, depending on the load.
    let rows = trace(&valid(preset("pid-disconnect").unwrap().scenario));
    let f = column(&rows, "frequency_hz");
    let active = column(&rows, "pid_active");
    // The end of each 1.5 s window, where the droop has settled.
    for end_ms in [6_499usize, 10_499, 13_499, 19_499, 24_499, 32_499] {
        assert_eq!(active[end_ms], 0.0);
        assert!(
            f[end_ms] > 390.0 && f[end_ms] < 399.0,
            "{} Hz at {end_ms} ms",
            f[end_ms]
        );
    }
    assert_eq!(active[8_000], 1.0);
}

#[test]
fn trace_rows_follow_the_sample_clock_and_channel_units() {
    let mut s = Scenario {
        duration_s: 0.5,
        ..Scenario::default()
    };
    s.solver.output_interval_s = 2e-3;
    let v = valid(s);
    let rows = trace(&v);
    assert_eq!(rows.len(), sim_core::sim::sample_count(&v));
    assert_eq!(rows.len(), 251);
    let t = column(&rows, "time_s");
    assert_eq!(t[0], 0.0);
    assert!((t[250] - 0.5).abs() < 1e-12);
    let r = &rows[100];
    let at = |n| r[channel_index(n).unwrap()];
    assert!((at("input_rpm") - 0.562 * at("engine_n2_rpm")).abs() < 1e-9);
    assert!((at("frequency_hz") - at("output_rpm") * 4.0 / 60.0).abs() < 1e-9);
    assert!((at("load_kw") - 30.0).abs() < 1e-12);
    // 30 kW at ω_out: T_L = P/ω.
    let omega_out = at("output_rpm") * 2.0 * PI / 60.0;
    assert!((at("load_torque_nm") - 30e3 / omega_out).abs() < 1e-9);
    assert!((at("swashplate_deg") - (at("actuator_mm") / 32.0).asin().to_degrees()).abs() < 1e-9);
    assert_eq!(at("pid_active"), 1.0);
}

#[test]
fn an_unstable_run_is_an_error_naming_time_and_cause() {
    let mut s = Scenario {
        duration_s: 2.0,
        ..Scenario::default()
    };
    // A stiff loop (10 cm³ of oil: the hydraulic mode near 900 Hz) with a 1 ms step is
    // outside RK4's stability region.
    s.hydraulics.loop_volume_m3 = 1e-8;
    s.solver.step_s = Some(1e-3);
    s.solver.output_interval_s = 1e-3;
    s.controller.sample_s = 1e-3;
    let err = sim_core::run(&valid(s), &mut NullObserver).unwrap_err();
    match &err {
        SimError::Unstable { time_s, message } => {
            assert!(*time_s > 0.0 && *time_s <= 2.0);
            assert!(message.contains("step"), "{message}");
        }
        other => panic!("expected instability, got {other:?}"),
    }
    assert!(err.to_string().contains("numerically unstable at t ="));
}

#[test]
fn a_run_whose_output_turns_non_finite_is_unstable_naming_the_time_and_the_quantity() {
    // kp = 1e308 keeps the state finite (the command is clamped to the stroke) but makes
    // the PID output, a trace channel, overflow at the first sample after the first tick.
    let mut s = Scenario {
        duration_s: 1.0,
        ..Scenario::default()
    };
    s.controller.pid.kp = 1e308;
    let mut rec = TraceRecorder::default();
    let err = sim_core::run(&valid(s.clone()), &mut rec).unwrap_err();
    let SimError::Unstable { time_s, message } = &err else {
        panic!("expected instability, got {err:?}");
    };
    let first_tick = s.controller.sample_s;
    assert!(*time_s >= first_tick && *time_s <= first_tick + s.solver.output_interval_s);
    assert!(message.starts_with("pid_output_mm became inf"), "{message}");
    assert!(
        rec.rows.iter().flatten().all(|v| v.is_finite()),
        "no non-finite value reached the observer"
    );
}

#[test]
fn every_metric_is_checked_for_finiteness() {
    let o = sim_core::run(
        &valid(Scenario {
            duration_s: 0.1,
            ..Scenario::default()
        }),
        &mut NullObserver,
    )
    .unwrap();
    fn leaves(v: &serde_json::Value) -> usize {
        match v {
            serde_json::Value::Object(map) => map.values().map(leaves).sum(),
            _ => 1,
        }
    }
    let metrics = serde_json::to_value(&o.metrics).unwrap();
    assert_eq!(o.metrics.values().len(), leaves(&metrics), "{metrics}");
    for (path, value) in o.metrics.values() {
        let pointer = format!("/{}", path.replace('.', "/"));
        assert_eq!(
            metrics.pointer(&pointer).and_then(|v| v.as_f64()),
            Some(value),
            "{path}"
        );
    }
}

#[test]
fn a_limit_cycle_from_low_leakage_is_a_result_not_an_error() {
    // MODEL.md §3: very low leakage with a heavy constant-power load grows the hydraulic
    // mode into a bounded oscillation; it must be reported as a result.
    let mut s = Scenario {
        duration_s: 10.0,
        ..Scenario::default()
    };
    s.hydraulics.leakage_coefficient = 0.0;
    s.load.power_kw = vec![[0.0, 45.0]];
    s.engine.n2_rpm = vec![[0.0, 8500.0]];
    let mut rec = TraceRecorder::default();
    let o = sim_core::run(&valid(s), &mut rec).expect("a bounded oscillation is a result");
    assert!(o.metrics.peak_pressure_mpa < 350.0);
    assert!(o.metrics.frequency_max_hz.is_finite());
}

struct StopAfter {
    calls: usize,
    limit: usize,
    last_fraction: f64,
    monotone: bool,
}

impl Observer for StopAfter {
    fn progress(&mut self, fraction_done: f64) -> Flow {
        self.monotone &= fraction_done >= self.last_fraction;
        self.last_fraction = fraction_done;
        self.calls += 1;
        if self.calls >= self.limit {
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
}

#[test]
fn progress_rises_and_an_observer_can_cancel() {
    let s = valid(preset("b737-mission").unwrap().scenario);
    let mut stop = StopAfter {
        calls: 0,
        limit: 50,
        last_fraction: 0.0,
        monotone: true,
    };
    assert_eq!(sim_core::run(&s, &mut stop), Err(SimError::Cancelled));
    assert!(stop.monotone);
    // Progress comes at least every 0.1 % of the run: 50 reports reach at most 5 %.
    assert!(stop.last_fraction > 0.0 && stop.last_fraction <= 0.05);

    let mut stop = StopAfter {
        calls: 0,
        limit: 3,
        last_fraction: 0.0,
        monotone: true,
    };
    let c = valid(preset("characteristic-table1").unwrap().scenario);
    assert_eq!(
        sim_core::characteristic(&c, &mut stop),
        Err(SimError::Cancelled)
    );
}

#[test]
fn every_preset_is_complete_and_valid() {
    let names: Vec<&str> = presets().iter().map(|p| p.name).collect();
    assert_eq!(
        names,
        [
            "b737-mission",
            "test-stand",
            "load-steps",
            "pid-disconnect",
            "leaky-pump",
            "direct-drive",
            "characteristic-table1"
        ]
    );
    for p in presets() {
        assert!(!p.description.is_empty());
        // Serialising writes every field, and reading it back gives the same scenario.
        let json = serde_json::to_value(&p.scenario).unwrap();
        assert!(json["hydraulics"]["leakage_coefficient"].is_number());
        let back: Scenario = serde_json::from_value(json).unwrap();
        assert_eq!(back, p.scenario);
        p.scenario.validate().unwrap();
    }
    let leaky = preset("leaky-pump").unwrap().scenario;
    assert_eq!(leaky.hydraulics.leakage_coefficient, 6e-12);
}

/// Every number in `a` and `b` (the same JSON shape), pairwise, with their path.
#[test]
fn the_fused_and_the_portable_kernel_agree() {
    use sim_core::sim::{Kernel, run_on};
    let Kernel::Fused(fused) = Kernel::detect() else {
        eprintln!("this CPU has no FMA: every run takes the portable kernel");
        return;
    };
    for p in presets()
        .into_iter()
        .filter(|p| p.analysis == Analysis::Transient)
    {
        let scenario = valid(p.scenario);
        let step = scenario.step_s();
        let mut traces = [TraceRecorder::default(), TraceRecorder::default()];
        let [portable, fast] = [Kernel::Separate, Kernel::Fused(fused)].map(|kernel| {
            let i = usize::from(matches!(kernel, Kernel::Fused(_)));
            run_on(kernel, &scenario, &mut traces[i]).expect("run succeeds")
        });
        // The kernels round multiply-adds differently, nothing else.
        assert_outcomes_agree(&portable, &fast, step, p.name);
        let fast = serde_json::to_value(fast).unwrap();
        // On a CPU with AVX-512 the fused kernel is compiled for its 32 registers; the
        // instructions are the same, so the results are too, to the bit.
        if fused.avx512() {
            let mut trace = TraceRecorder::default();
            let narrow = run_on(Kernel::Fused(fused.without_avx512()), &scenario, &mut trace)
                .expect("run succeeds");
            assert_eq!(serde_json::to_value(narrow).unwrap(), fast, "{}", p.name);
            let bits = |t: &TraceRecorder| -> Vec<u64> {
                t.rows.iter().flatten().map(|v| v.to_bits()).collect()
            };
            assert!(
                bits(&trace) == bits(&traces[1]),
                "{}: traces differ",
                p.name
            );
        }
        // The frequency trace agrees to a microhertz at every sample.
        assert_frequencies_agree(&traces[0].rows, &traces[1].rows, p.name);
    }
}

#[test]
fn the_trace_inputs_follow_the_profiles_through_every_breakpoint() {
    // b737-mission (N2 ramps and holds, load steps), with its last load step made a
    // ramp over 3 s. Every row's N2 and load are the profiles' values at its time, and
    // the CSD input speed the gearbox's.
    let mut s = preset("b737-mission").expect("preset exists").scenario;
    let last_step = s.load.power_kw.len() - 2;
    assert_eq!(s.load.power_kw[last_step], [33.0, 25.0]);
    s.load.power_kw[last_step] = [36.0, 25.0];
    let n2 = sim_core::profile::Profile::new(&s.engine.n2_rpm);
    let load = sim_core::profile::Profile::new(&s.load.power_kw);
    let ratio = s.engine.gearbox_ratio;
    let rows = trace(&valid(s));
    let [t, n2_rpm, input_rpm, load_kw] =
        ["time_s", "engine_n2_rpm", "input_rpm", "load_kw"].map(|c| column(&rows, c));
    for k in 0..rows.len() {
        // The run's inputs are lines between breakpoints, started where each step
        // leaves a line: they agree with the profile to rounding, 1e-9 relative.
        let near = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        assert!(
            near(n2_rpm[k], n2.value(t[k])),
            "t = {}: N2 {}",
            t[k],
            n2_rpm[k]
        );
        assert!(near(input_rpm[k], ratio * n2.value(t[k])), "t = {}", t[k]);
        assert!(
            near(load_kw[k], load.value(t[k])),
            "t = {}: load {}",
            t[k],
            load_kw[k]
        );
    }
}
