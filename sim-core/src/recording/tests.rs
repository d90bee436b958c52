use proptest::prelude::*;

use super::*;

fn n2(csv: &str) -> RecordingSpec {
    RecordingSpec::new(csv)
}

fn messages(errors: &[FieldError]) -> Vec<String> {
    errors
        .iter()
        .map(|e| format!("{}: {}", e.field, e.message))
        .collect()
}

#[test]
fn a_piecewise_linear_recording_becomes_its_corners() {
    // 0–10 s at 10 Hz: hold 8500 rpm to 2 s, ramp at 500 rpm/s to 12000 at 9 s, hold.
    let shape = |t: f64| 8500.0 + 500.0 * (t.clamp(2.0, 9.0) - 2.0);
    let csv: String = (0..=100)
        .map(|i| {
            let t = i as f64 * 0.1;
            format!("{t},{}\n", shape(t))
        })
        .collect();
    let recorded = read(&n2(&format!("time,N2\n{csv}")), Quantity::N2, 14460.0).unwrap();
    let corners: Vec<[f64; 2]> = recorded.breakpoints.clone();
    assert_eq!(corners.len(), 4, "{corners:?}");
    for ([t, v], [te, ve]) in corners.iter().zip([
        [0.0, 8500.0],
        [2.0, 8500.0],
        [9.0, 12000.0],
        [10.0, 12000.0],
    ]) {
        // The sampled times are sums of 0.1; 1e-9 covers their rounding.
        assert!(
            (t - te).abs() < 1e-9 && (v - ve).abs() < 1e-6,
            "{t} {v} vs {te} {ve}"
        );
    }
    assert_eq!(recorded.source.rows, 101);
    assert_eq!(recorded.source.time_column, Column::Name("time".into()));
    assert_eq!(recorded.source.value_column, Column::Name("N2".into()));
    assert!(recorded.source.max_deviation < 1e-6);
    assert_eq!(recorded.samples.len(), 101);
}

#[test]
fn units_convert_to_rpm_and_kw() {
    let percent = RecordingSpec {
        unit: Some(Unit::Percent),
        ..n2("0;50\n1;100,5\n")
    };
    let r = read(&percent, Quantity::N2, 14460.0).unwrap();
    assert_eq!(r.breakpoints, vec![[0.0, 7230.0], [1.0, 14532.3]]);
    assert_eq!(r.source.rated_rpm, Some(14460.0));
    assert_eq!(r.source.time_column, Column::Index(0), "no header");

    let watts = RecordingSpec {
        unit: Some(Unit::W),
        ..n2("t_ms,p\n0,20000\n500,40000\n")
    };
    let watts = RecordingSpec {
        time_unit: TimeUnit::Milliseconds,
        ..watts
    };
    let r = read(&watts, Quantity::Load, 14460.0).unwrap();
    assert_eq!(r.breakpoints, vec![[0.0, 20.0], [0.5, 40.0]]);

    let kva = RecordingSpec {
        unit: Some(Unit::Kva),
        power_factor: Some(0.8),
        ..n2("0,50\n2,25\n")
    };
    let r = read(&kva, Quantity::Load, 14460.0).unwrap();
    assert_eq!(r.breakpoints, vec![[0.0, 40.0], [2.0, 20.0]]);
    assert_eq!(r.source.power_factor, Some(0.8));
}

#[test]
fn a_spreadsheet_export_with_a_byte_order_mark_and_crlf_reads_its_header() {
    let spec = RecordingSpec {
        value_column: Column::Name("N2".into()),
        time_column: Column::Name("time".into()),
        ..n2("\u{feff}time,N2\r\n0,9000\r\n1,9100\r\n")
    };
    let r = read(&spec, Quantity::N2, 14460.0).unwrap();
    assert_eq!(r.breakpoints, vec![[0.0, 9000.0], [1.0, 9100.0]]);
    assert_eq!(r.source.time_column, Column::Name("time".into()));
}

#[test]
fn iso_timestamps_are_made_relative_to_the_first_row() {
    // UTC, an offset, and no zone (read as UTC).
    let csv = "when,N2\n2026-03-01T10:15:00Z,9000\n2026-03-01T10:15:00.5Z,9100\n\
               2026-03-01T11:15:01.25+01:00,9300\n2026-03-01 10:15:02,9200\n";
    let spec = RecordingSpec {
        time_unit: TimeUnit::Iso8601,
        ..n2(csv)
    };
    let r = read(&spec, Quantity::N2, 14460.0).unwrap();
    assert_eq!(
        r.samples,
        vec![[0.0, 9000.0], [0.5, 9100.0], [1.25, 9300.0], [2.0, 9200.0]]
    );
}

#[test]
fn every_bad_row_is_reported_with_its_row_and_column_and_nothing_is_read() {
    let csv = "time;N2\n\
               0;9000\n\
               0,5;\n\
               1;NaN\n\
               1,5;abc\n\
               2;9100\n\
               1,9;9150\n\
               2,1;25000\n\
               2,1;25000\n\
               30;9000\n\
               31\n";
    let errors = read(&n2(csv), Quantity::N2, 14460.0).unwrap_err();
    assert_eq!(
        messages(&errors),
        [
            r#"csv: row 3, column "N2": blank cell"#,
            r#"csv: row 4, column "N2": NaN is not a value"#,
            r#"csv: row 5, column "N2": "abc" is not a number"#,
            r#"csv: row 7, column "time": time 1.9 s is before row 6's 2 s"#,
            r#"csv: row 8, column "N2": 25000 rpm is out of the model's range (0, 21690] rpm"#,
            r#"csv: row 9, column "N2": 25000 rpm is out of the model's range (0, 21690] rpm"#,
            "csv: row 9: repeats row 8 (time 2.1 s, value 25000 rpm)",
            r#"csv: row 10, column "time": a gap of 27.9 s after row 9 (at 2.1 s) is longer than max_gap_s = 10 s"#,
            r#"csv: row 11: has 1 cells, so no column "N2""#,
        ]
    );
}

#[test]
fn an_n2_jump_is_reported_or_ramped_and_a_load_step_is_kept() {
    let csv = "0,9000\n1,9000\n1,11000\n2,11000\n";
    let errors = read(&n2(csv), Quantity::N2, 14460.0).unwrap_err();
    assert_eq!(
        messages(&errors),
        [
            "csv: row 3, column 2: N2 jumps from 9000 to 11000 rpm at 1 s (two rows at one time), \
             and a shaft speed cannot jump: give ramp_s to ramp it"
        ]
    );
    let ramped = RecordingSpec {
        ramp_s: Some(0.25),
        ..n2(csv)
    };
    let r = read(&ramped, Quantity::N2, 14460.0).unwrap();
    assert_eq!(
        r.breakpoints,
        vec![
            [0.0, 9000.0],
            [1.0, 9000.0],
            [1.25, 11000.0],
            [2.0, 11000.0]
        ]
    );
    let too_long = RecordingSpec {
        ramp_s: Some(1.5),
        ..n2(csv)
    };
    let errors = read(&too_long, Quantity::N2, 14460.0).unwrap_err();
    assert_eq!(
        messages(&errors),
        [
            "csv: row 4, column 1: at 2 s it comes before the end of the ramp of an earlier jump \
             (2.5 s); give a shorter ramp_s"
        ]
    );
    let load = read(&n2("0,10\n5,10\n5,45\n8,45\n"), Quantity::Load, 14460.0).unwrap();
    assert_eq!(
        load.breakpoints,
        vec![[0.0, 10.0], [5.0, 10.0], [5.0, 45.0], [8.0, 45.0]]
    );
    assert_eq!(load.source.max_deviation, 0.0);
}

#[test]
fn options_are_checked_by_their_field() {
    let spec = RecordingSpec {
        unit: Some(Unit::Kw),
        tolerance: Some(0.0),
        ramp_s: Some(-1.0),
        window_s: Some([5.0, 1.0]),
        ..n2("0,1\n")
    };
    let fields: Vec<String> = read(&spec, Quantity::N2, 14460.0)
        .unwrap_err()
        .into_iter()
        .map(|e| e.field)
        .collect();
    assert_eq!(fields, ["unit", "tolerance", "ramp_s", "window_s"]);
    let named = RecordingSpec {
        value_column: Column::Name("N1".into()),
        ..n2("t,N2\n0,1\n")
    };
    let errors = read(&named, Quantity::N2, 14460.0).unwrap_err();
    assert_eq!(
        messages(&errors),
        [r#"value_column: no column named "N1"; the header has ["t", "N2"]"#]
    );
    let kva = RecordingSpec {
        unit: Some(Unit::Kva),
        ..n2("0,1\n")
    };
    assert_eq!(
        read(&kva, Quantity::Load, 14460.0).unwrap_err()[0].field,
        "power_factor"
    );
}

#[test]
fn a_window_keeps_its_rows_from_time_zero() {
    let csv: String = (0..=20)
        .map(|i| format!("{i},{}\n", 9000 + 10 * i))
        .collect();
    let spec = RecordingSpec {
        window_s: Some([5.0, 8.0]),
        tolerance: Some(1e-6),
        ..n2(&csv)
    };
    let r = read(&spec, Quantity::N2, 14460.0).unwrap();
    assert_eq!(r.samples.first(), Some(&[0.0, 9050.0]));
    assert_eq!(r.samples.last(), Some(&[3.0, 9080.0]));
    assert_eq!(r.breakpoints, vec![[0.0, 9050.0], [3.0, 9080.0]]);
}

#[test]
fn more_than_a_hundred_problems_are_counted_not_listed() {
    let csv: String = (0..150).map(|i| format!("{i},x\n")).collect();
    let errors = read(&n2(&format!("t,N2\n{csv}")), Quantity::N2, 14460.0).unwrap_err();
    assert_eq!(errors.len(), MAX_PROBLEMS + 1);
    assert_eq!(errors[MAX_PROBLEMS].message, "and 50 more problems");
}

#[test]
fn thinning_keeps_every_bucket_extreme() {
    let samples: Vec<[f64; 2]> = (0..10_000)
        .map(|i| [i as f64, if i == 4321 { 99.0 } else { 0.0 }])
        .collect();
    let thinned = thin(&samples, 400);
    assert!(thinned.len() <= 400);
    assert!(thinned.contains(&[4321.0, 99.0]));
    assert!(thinned.windows(2).all(|w| w[0][0] < w[1][0]));
}

proptest! {
    /// The guarantee: every sample is within the tolerance of the line the simulator reads,
    /// the ends are kept, and the breakpoints are samples.
    #[test]
    fn decimation_stays_within_tolerance_of_every_sample(
        steps in prop::collection::vec((0.001f64..2.0, -50.0f64..50.0, prop::bool::weighted(0.02)), 2..600),
        tolerance in 0.01f64..40.0,
    ) {
        let mut t = 0.0;
        let mut v = 1000.0;
        let mut samples = vec![[t, v]];
        for (dt, dv, step) in steps {
            if !step {
                t += dt;
            }
            v += dv;
            samples.push([t, v]);
        }
        let points = decimate(&samples, tolerance);
        prop_assert!(max_deviation(&samples, &points) <= tolerance);
        prop_assert_eq!(points.first(), samples.first());
        prop_assert_eq!(points.last(), samples.last());
        prop_assert!(points.iter().all(|p| samples.contains(p)));
        // Steps stay steps: as many equal-time pairs as the samples have.
        let pairs = |p: &[[f64; 2]]| p.windows(2).filter(|w| w[0][0] == w[1][0]).count();
        prop_assert_eq!(pairs(&points), pairs(&samples));
    }
}
