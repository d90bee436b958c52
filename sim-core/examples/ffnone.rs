use sim_core::{Feedforward, NullObserver, preset};
fn main() {
    for (kp, ki) in [(2e-6, 1e-4), (1e-5, 5e-4)] {
        let mut s = preset("test-stand").unwrap().scenario;
        s.controller.feedforward = Feedforward::None;
        s.controller.pid.kp = kp;
        s.controller.pid.ki = ki;
        let v = s.validate().unwrap();
        match sim_core::run(&v, &mut NullObserver) {
            Ok(o) => {
                println!(
                    "kp {kp} ki {ki}: f {:.2}..{:.2} rms {:.3}",
                    o.metrics.frequency_min_hz,
                    o.metrics.frequency_max_hz,
                    o.metrics.frequency_rms_error_hz
                );
                for v in &o.verdicts {
                    println!(
                        "  {} {} {:?} {:?}",
                        v.name, v.passed, v.first_violation_s, v.worst_margin
                    );
                }
            }
            Err(e) => println!("kp {kp} ki {ki}: {e}"),
        }
    }
}
