//! `run_many`'s ensemble kernel against the single run, scenario by scenario: each lane's
//! outcome, error, trace and progress reports are the same scenario's `run_on` on the
//! same kernel, to the bit, on every preset, on hand-made batches that exercise refilling,
//! cancelling and failing lanes and every way lanes may differ, and on property-generated
//! batches. (The issue asks for agreement to rounding; the lanes do the single step's
//! operations in its order, so they agree exactly.)

mod common;

use common::valid;
use proptest::prelude::*;
use sim_core::sim::{Kernel, lanes_for, run_many_on, run_on};
use sim_core::{
    Analysis, Flow, Observer, Outcome, Scenario, SimError, TraceRow, ValidScenario, preset, presets,
};

/// Keeps the trace, and stops the run once its progress passes `stop_at`.
#[derive(Default, Clone)]
struct Probe {
    rows: Vec<TraceRow>,
    stop_at: Option<f64>,
    reports: usize,
}

impl Observer for Probe {
    fn sample(&mut self, row: &TraceRow) {
        self.rows.push(*row);
    }

    fn progress(&mut self, fraction_done: f64) -> Flow {
        self.reports += 1;
        match self.stop_at {
            Some(stop) if fraction_done >= stop => Flow::Stop,
            _ => Flow::Continue,
        }
    }
}

/// Every kernel this CPU runs: the portable one, and the fused one with and without
/// AVX-512's registers where it has them.
fn kernels() -> Vec<Kernel> {
    let mut kernels = vec![Kernel::Separate];
    if let Kernel::Fused(fused) = Kernel::detect() {
        kernels.push(Kernel::Fused(fused));
        if fused.avx512() {
            kernels.push(Kernel::Fused(fused.without_avx512()));
        }
    }
    kernels
}

/// The batch through `run_many_on` and each scenario through `run_on`, on `kernel`, with
/// observers that stop at the given fractions: every result and trace the same to the
/// bit.
fn assert_batch_agrees(kernel: Kernel, batch: &[(String, ValidScenario, Option<f64>)]) {
    let scenarios: Vec<&ValidScenario> = batch.iter().map(|(_, s, _)| s).collect();
    let probe = |stop_at: Option<f64>| Probe {
        stop_at,
        ..Probe::default()
    };
    let mut many: Vec<Probe> = batch.iter().map(|(_, _, stop)| probe(*stop)).collect();
    let results = run_many_on(kernel, &scenarios, &mut many);
    assert_eq!(results.len(), batch.len());
    for (((name, scenario, stop), result), lane) in batch.iter().zip(&results).zip(&many) {
        let name = format!("{name} on {} ×{}", kernel.name(), lanes_for(kernel));
        let mut single = probe(*stop);
        let expected = run_on(kernel, scenario, &mut single);
        assert!(
            bits(result, lane) == bits(&expected, &single),
            "{name}: {result:?} against {expected:?}"
        );
        assert_eq!(lane.reports, single.reports, "{name}: progress reports");
    }
}

/// A scenario with its leakage and kp scaled, as a study's member varies them.
fn member(mut s: Scenario, leakage: f64, kp: f64) -> Scenario {
    s.hydraulics.leakage_coefficient *= leakage;
    s.controller.pid.kp *= kp;
    s
}

#[test]
fn every_preset_in_a_lane_equals_its_single_run() {
    // Each transient preset and a member of it with more leakage and less gain, in one
    // batch: the presets' piston counts and ripple settings make the lane groups.
    let mut batch = Vec::new();
    for p in presets()
        .into_iter()
        .filter(|p| p.analysis == Analysis::Transient)
    {
        batch.push((p.name.to_owned(), valid(p.scenario.clone()), None));
        batch.push((
            format!("{} leakage ×1.3 kp ×0.8", p.name),
            valid(member(p.scenario, 1.3, 0.8)),
            None,
        ));
    }
    for kernel in kernels() {
        assert_batch_agrees(kernel, &batch);
    }
}

/// `b737-mission` at the 0.1-ms step, as a study's member: the leakage and kp scaled and
/// its N2 profile scaled by `n2`, so that each member's pump turns at its own speed.
fn b737_at_1e4(leakage: f64, kp: f64, n2: f64) -> Scenario {
    let mut s = member(
        preset("b737-mission").expect("preset exists").scenario,
        leakage,
        kp,
    );
    for point in &mut s.engine.n2_rpm {
        point[1] *= n2;
    }
    s.solver.step_s = Some(1e-4);
    s
}

#[test]
fn lanes_that_split_their_steps_at_different_cusps_equal_their_single_runs() {
    // At the 0.1-ms step about a quarter of a member's steps hold a cusp of the ripple,
    // which the single run splits there; with their own leakage and N2 the members' pumps
    // and motors reach their cusps at different steps, so in many steps some lanes split
    // and the others do not (the unit test `lanes_split_apart_at_the_tenth_of_a_ms_step`
    // counts them). The whole mission: its ramps, its load steps, and cusps at every
    // speed it runs at.
    let batch: Vec<(String, ValidScenario, Option<f64>)> = (0..6)
        .map(|k| {
            let k = f64::from(k);
            let (leakage, kp, n2) = (0.8 + 0.15 * k, 1.2 - 0.08 * k, 0.985 + 0.006 * k);
            (
                format!("b737-mission at 1e-4 s, leakage ×{leakage} kp ×{kp} N2 ×{n2}"),
                valid(b737_at_1e4(leakage, kp, n2)),
                None,
            )
        })
        .collect();
    for kernel in kernels() {
        assert_batch_agrees(kernel, &batch);
    }
}

/// A short test-stand run: 0.3 s of the `test-stand` preset's engine and load.
fn short(duration_s: f64) -> Scenario {
    let mut s = preset("test-stand").expect("preset exists").scenario;
    s.duration_s = duration_s;
    s
}

#[test]
fn lanes_refill_and_keep_their_own_clocks_and_ends() {
    // More scenarios than lanes, each different where a lane may differ: duration, step,
    // output interval, GCU sample time, profiles, cut-out windows, gains and leakage;
    // one cancelled part-way, one that goes unstable, one that ends at step 0.
    let mut batch = Vec::new();
    for (k, duration) in [0.3, 0.05, 0.42, 0.2, 0.31, 0.17, 0.26, 0.09, 0.35]
        .into_iter()
        .enumerate()
    {
        let mut s = member(short(duration), 1.0 + 0.1 * k as f64, 1.0 - 0.05 * k as f64);
        match k {
            1 => s.solver.step_s = Some(2e-5),
            2 => s.solver.output_interval_s = 5e-4,
            3 => s.controller.pid_disconnected = vec![[0.05, 0.12]],
            4 => s.engine.n2_rpm = vec![[0.0, 9000.0], [0.1, 9000.0], [0.25, 11_500.0]],
            5 => s.load.power_kw = vec![[0.0, 10.0], [0.08, 10.0], [0.09, 60.0]],
            6 => s.controller.sample_s = 2e-4,
            _ => {}
        }
        batch.push((format!("member {k}"), valid(s), None));
    }
    batch.push(("cancelled".to_owned(), valid(short(0.4)), Some(0.5)));
    // A stiff loop (10 cm³ of oil: the hydraulic mode near 900 Hz) with a 0.5 ms step is
    // outside RK4's stability region.
    let mut unstable = short(0.3);
    unstable.hydraulics.loop_volume_m3 = 1e-8;
    unstable.solver.step_s = Some(5e-4);
    unstable.solver.output_interval_s = 5e-4;
    unstable.controller.sample_s = 5e-4;
    batch.push(("unstable".to_owned(), valid(unstable), None));
    let mut instant = short(0.0);
    instant.solver.step_s = Some(1e-5);
    instant.solver.output_interval_s = 1e-5;
    if let Ok(instant) = instant.validate() {
        batch.push(("zero duration".to_owned(), instant, None));
    }
    for kernel in kernels() {
        assert_batch_agrees(kernel, &batch);
    }
    // The run that went unstable is unstable alone too (so the batch tested a failing
    // lane), and the cancelled one was cancelled.
    let scenarios: Vec<&ValidScenario> = batch.iter().map(|(_, s, _)| s).collect();
    let mut probes: Vec<Probe> = batch
        .iter()
        .map(|(_, _, stop)| Probe {
            stop_at: *stop,
            ..Probe::default()
        })
        .collect();
    let results = run_many_on(Kernel::detect(), &scenarios, &mut probes);
    let by_name = |name: &str| &results[batch.iter().position(|(n, _, _)| n == name).unwrap()];
    assert!(matches!(
        by_name("unstable"),
        Err(SimError::Unstable { .. })
    ));
    assert_eq!(by_name("cancelled"), &Err(SimError::Cancelled));
    assert!(by_name("member 0").is_ok());
}

#[test]
fn a_batch_of_different_ripple_series_is_grouped() {
    // 9 and 7 pistons and ripple off interleaved: each group shares lanes, and each
    // scenario still equals its single run.
    let mut batch = Vec::new();
    for k in 0..7 {
        let mut s = member(short(0.12 + 0.01 * k as f64), 1.0 + 0.05 * k as f64, 1.0);
        match k % 3 {
            0 => {}
            1 => s.hydraulics.pistons = 7,
            _ => s.hydraulics.ripple = false,
        }
        batch.push((format!("series {k}"), valid(s), None));
    }
    for kernel in kernels() {
        assert_batch_agrees(kernel, &batch);
    }
}

/// A short scenario anywhere a study's member may be: leakage, gains, the load, the
/// engine's ramp, the duration, the step and the output interval. At every step some of
/// its steps hold a cusp of the ripple (one in forty at 10 µs, one in four at 0.1 ms).
fn members() -> impl Strategy<Value = Scenario> {
    (
        (0.5f64..2.5, 0.5f64..1.5, 0.0f64..2.0, 0.0f64..2.0),
        (0.0f64..80.0, 8_000.0f64..12_000.0, 0.0f64..0.1),
        (
            1u32..40,
            prop_oneof![Just(1e-5), Just(2e-5), Just(5e-6), Just(1e-4)],
            1u32..30,
        ),
    )
        .prop_map(
            |((leakage, kp, ki, kd), (load_kw, n2_end, ramp_at), (steps_tenths, step_s, every))| {
                let mut s = member(short(f64::from(steps_tenths) * 0.01), leakage, kp);
                s.controller.pid.ki *= ki;
                s.controller.pid.kd *= kd;
                s.load.power_kw = vec![[0.0, load_kw]];
                s.engine.n2_rpm = vec![
                    [0.0, 10_000.0],
                    [ramp_at, 10_000.0],
                    [ramp_at + 0.2, n2_end],
                ];
                s.solver.step_s = Some(step_s);
                s.solver.output_interval_s = step_s * f64::from(every);
                s
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Batches of 1 to 12 generated members: each lane's outcome equals its single run.
    #[test]
    fn generated_batches_equal_their_single_runs(
        batch in proptest::collection::vec(members(), 1..12),
    ) {
        let batch: Vec<(String, ValidScenario, Option<f64>)> = batch
            .into_iter()
            .enumerate()
            .filter_map(|(k, s)| Some((format!("member {k}: {s:?}"), s.validate().ok()?, None)))
            .collect();
        for kernel in kernels() {
            assert_batch_agrees(kernel, &batch);
        }
    }
}

#[test]
fn run_many_gives_one_outcome_per_scenario_in_order() {
    // Outcomes come back in the batch's order, whatever the lanes did: the longer
    // scenarios' mean frequencies differ from the shorter ones' (different loads).
    let scenarios: Vec<ValidScenario> = (0..5)
        .map(|k| {
            let mut s = short(0.1 + 0.02 * k as f64);
            s.load.power_kw = vec![[0.0, 10.0 * k as f64]];
            valid(s)
        })
        .collect();
    let refs: Vec<&ValidScenario> = scenarios.iter().collect();
    let mut observers = vec![Probe::default(); refs.len()];
    let many: Vec<Outcome> = sim_core::run_many(&refs, &mut observers)
        .into_iter()
        .map(|r| r.expect("runs"))
        .collect();
    for (k, (scenario, outcome)) in scenarios.iter().zip(&many).enumerate() {
        let single = sim_core::run(scenario, &mut Probe::default()).expect("runs");
        let (a, b) = (
            single.metrics.energy.output_kj,
            outcome.metrics.energy.output_kj,
        );
        assert!(
            (a - b).abs() <= 1e-9 * a.abs().max(1.0),
            "scenario {k}: {a} against {b}"
        );
    }
}

/// A result (every number of an outcome as bits, or the error), and every trace value
/// as bits.
fn bits(result: &Result<Outcome, SimError>, trace: &Probe) -> (String, Vec<u64>) {
    let outcome = match result {
        Ok(outcome) => {
            let mut numbers = Vec::new();
            let value = serde_json::to_value(outcome).unwrap();
            common::numbers(&value, &value, String::new(), &mut numbers);
            let numbers: Vec<String> = numbers
                .iter()
                .map(|(path, v, _)| format!("{path}={:x}", v.to_bits()))
                .collect();
            numbers.join(",") + &format!("{:?}", outcome.verdicts)
        }
        Err(e) => format!("{e:?}"),
    };
    (
        outcome,
        trace.rows.iter().flatten().map(|v| v.to_bits()).collect(),
    )
}

#[test]
fn a_scenarios_results_do_not_depend_on_its_batch() {
    // One member alone, then in lane 1 of a batch whose other lanes hit the actuator's
    // stops (there the lanes take RK4's walk, and the member keeps the free lag's closed
    // form), then last of a longer batch: the same outcome and trace, to the bit, on every
    // kernel. So a study's member gives the same results however the members are grouped.
    // (The walk and the closed form agree below an ulp on most steps, so this checks the
    // select loosely; that every lane is its single run, above, is the strict check.)
    // The member's actuator moves (a load step), inside its rate limit.
    let mut target = member(short(0.2), 1.2, 0.9);
    target.load.power_kw = vec![[0.0, 20.0], [0.04, 20.0], [0.045, 50.0]];
    let target = valid(target);
    // A leaky pump at low N2 needs the plate near its stop, and a load step drives it
    // there.
    let mut slammed = short(0.25);
    slammed.engine.n2_rpm = vec![[0.0, 7_000.0]];
    slammed.hydraulics.leakage_coefficient *= 3.0;
    slammed.load.power_kw = vec![[0.0, 10.0], [0.05, 10.0], [0.051, 90.0]];
    slammed.controller.pid.kp *= 10.0;
    let slammed = valid(slammed);
    let others: Vec<ValidScenario> = (0..6)
        .map(|k| {
            valid(member(
                short(0.05 + 0.03 * k as f64),
                1.0 + 0.1 * k as f64,
                1.0,
            ))
        })
        .collect();
    for kernel in kernels() {
        let run = |batch: &[&ValidScenario], at: usize| {
            let mut probes = vec![Probe::default(); batch.len()];
            let results = run_many_on(kernel, batch, &mut probes);
            bits(&results[at], &probes[at])
        };
        let alone = run(&[&target], 0);
        assert_eq!(
            run(&[&slammed, &target, &slammed], 1),
            alone,
            "{}",
            kernel.name()
        );
        let mut long: Vec<&ValidScenario> = others.iter().collect();
        long.push(&target);
        assert_eq!(run(&long, long.len() - 1), alone, "{}", kernel.name());
    }
}
