//! Reading a recording: a two-hour flight's N2 at 16 Hz (115,200 rows, in %, with noise)
//! parsed, cleaned and decimated to breakpoints within 0.1 %.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sim_core::recording::{self, Quantity, RecordingSpec, Unit};

/// N2 in % of a two-hour flight at `hz`: idle, take-off, climb, cruise, descent, idle,
/// the throttle's slow ±1.5 % swing (90 s) and ±0.04 % of deterministic noise (a 64-bit
/// LCG), as a CSV with a header.
fn flight_csv(hz: f64) -> String {
    let legs: [(f64, f64); 8] = [
        (0.0, 60.0),
        (600.0, 60.0),
        (615.0, 101.0),
        (735.0, 101.0),
        (800.0, 96.0),
        (2000.0, 92.0),
        (6600.0, 72.0),
        (7200.0, 60.0),
    ];
    let shape = |t: f64| {
        let i = legs
            .partition_point(|&(ti, _)| ti <= t)
            .clamp(1, legs.len() - 1);
        let ((t0, v0), (t1, v1)) = (legs[i - 1], legs[i]);
        v0 + (v1 - v0) * ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
    };
    let mut state: u64 = 0x2545_F491_4F6C_DD1D;
    let mut csv = String::from("time,N2\n");
    let rows = (7200.0 * hz) as usize;
    for i in 0..rows {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let noise = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.08;
        let t = i as f64 / hz;
        let swing = 1.5 * (std::f64::consts::TAU * t / 90.0).sin();
        csv.push_str(&format!("{t},{:.3}\n", shape(t) + swing + noise));
    }
    csv
}

fn read_and_decimate(c: &mut Criterion) {
    let spec = RecordingSpec {
        unit: Some(Unit::Percent),
        tolerance: Some(0.1),
        ..RecordingSpec::new(flight_csv(16.0))
    };
    let recorded = recording::read(&spec, Quantity::N2, 14460.0).expect("reads");
    eprintln!(
        "{} rows, {} bytes -> {} breakpoints, worst deviation {:.4} %",
        recorded.source.rows,
        spec.csv.len(),
        recorded.source.breakpoints,
        recorded.source.max_deviation
    );
    let mut group = c.benchmark_group("recording");
    group.sample_size(20);
    group.throughput(Throughput::Elements(recorded.source.rows as u64));
    group.bench_function("read-115200-rows", |b| {
        b.iter(|| recording::read(&spec, Quantity::N2, 14460.0).expect("reads"))
    });
    group.bench_function("decimate-115200-samples", |b| {
        b.iter(|| recording::decimate(&recorded.samples, 0.1 * 144.6))
    });
    group.finish();
}

criterion_group!(benches, read_and_decimate);
criterion_main!(benches);
