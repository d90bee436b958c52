//! A two-hour flight's N2 in % of the rated speed, as a 16 Hz logger would record it: idle,
//! take-off, climb, cruise, descent, idle, with the throttle's slow ±1.5 % swing (a 90 s
//! period) and ±0.04 % of noise from a fixed-seed LCG, rounded to three decimals as
//! loggers write them. Shared by the recording benchmark and the end-to-end recording test
//! (which includes this file by path).

/// `(time_s, percent)` rows at `hz` over two hours.
pub fn flight_n2_percent(hz: u32) -> Vec<(f64, f64)> {
    let legs = [
        (0.0, 60.0),
        (600.0, 60.0),
        (615.0, 101.0),
        (735.0, 101.0),
        (800.0, 96.0),
        (2000.0, 92.0),
        (6600.0, 72.0),
        (7200.0, 60.0),
    ];
    let mut state: u64 = 7;
    (0..7200 * hz)
        .map(|i| {
            let t = f64::from(i) / f64::from(hz);
            let leg = legs
                .iter()
                .rposition(|&(t0, _)| t0 <= t)
                .unwrap()
                .min(legs.len() - 2);
            let ((t0, v0), (t1, v1)) = (legs[leg], legs[leg + 1]);
            let swing = 1.5 * (std::f64::consts::TAU * t / 90.0).sin();
            let shape = v0 + (v1 - v0) * ((t - t0) / (t1 - t0)).min(1.0) + swing;
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            let noise = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.08;
            (t, ((shape + noise) * 1000.0).round() / 1000.0)
        })
        .collect()
}
