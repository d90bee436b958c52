//! Reading a recording: a two-hour flight's N2 at 16 Hz (115,200 rows, in %, with noise;
//! `support/flight.rs`) parsed, cleaned and decimated to breakpoints within 0.1 %.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sim_core::recording::{self, Quantity, RecordingSpec, Unit};

#[path = "support/flight.rs"]
mod flight;

/// The flight at `hz` as a CSV with a header.
fn flight_csv(hz: u32) -> String {
    let mut csv = String::from("time,N2\n");
    for (t, percent) in flight::flight_n2_percent(hz) {
        csv.push_str(&format!("{t},{percent}\n"));
    }
    csv
}

fn read_and_decimate(c: &mut Criterion) {
    let spec = RecordingSpec {
        unit: Some(Unit::Percent),
        tolerance: Some(0.1),
        ..RecordingSpec::new(flight_csv(16))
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
