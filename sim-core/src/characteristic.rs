//! The `characteristic` analysis (MODEL.md §9): the paper's Fig. 8 mechanical
//! characteristics, output speed against a constant load torque at fixed input speeds
//! with the swash plate held, and the closed-form droop of eq. (10) beside them.

use serde::Serialize;

use crate::drive::{Inputs, Load, Plant, RPM_PER_RAD_S};
use crate::numerics::lanes::Separate;
use crate::sim::{PROGRESS_STEPS, check_stable};
use crate::validate::{ValidScenario, whole_steps};
use crate::{Flow, Observer, SimError};

/// One input speed's curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    pub input_rpm: f64,
    /// `[load_torque_nm, output_rpm]` per load torque.
    pub points: Vec<[f64; 2]>,
    /// Least-squares slope of output speed against torque.
    pub slope_rad_s_per_nm: f64,
    pub slope_rpm_per_nm: f64,
    /// Output speed at zero torque of the fitted line, rpm.
    pub intercept_rpm: f64,
    pub r_squared: f64,
    /// −k_r²·K/D_m², eq. (10).
    pub closed_form_slope_rad_s_per_nm: f64,
    pub closed_form_slope_rpm_per_nm: f64,
    /// The swash-plate angle held for this speed (the on-speed angle at zero load), degrees.
    pub swashplate_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Characteristic {
    pub curves: Vec<Curve>,
}

/// Runs the characteristic analysis; progress goes to the observer, no trace rows.
pub fn characteristic(
    scenario: &ValidScenario,
    observer: &mut impl Observer,
) -> Result<Characteristic, SimError> {
    let s = scenario.scenario();
    let spec = &s.characteristic;
    let plant = Plant::new(s);
    let h = scenario.step_s();
    let step = plant.step_size(h);
    let whole = |v: f64| whole_steps(v, h).expect("validated as a whole multiple of step_s");
    let steps = whole(spec.run_s);
    let average_from = steps - whole(spec.average_s);
    let d_m = plant.hydraulics.motor_displacement;
    let closed_form =
        -plant.ring_ratio.powi(2) * plant.hydraulics.leakage_coefficient / (d_m * d_m);
    let runs = scenario.characteristic_runs() as f64;
    let mut done = 0.0;

    let mut curves = Vec::with_capacity(spec.input_rpm.len());
    for &input_rpm in &spec.input_rpm {
        let omega_in = input_rpm / RPM_PER_RAD_S;
        let on_speed = plant.on_speed(omega_in, Load::Torque(0.0));
        let mut points = Vec::with_capacity(spec.load_torque_nm.len());
        for &torque in &spec.load_torque_nm {
            let inputs = Inputs {
                omega_in,
                alpha_in: 0.0,
                load: Load::Torque(torque),
                // The GCU is off: the command holds the zero-load on-speed position.
                x_cmd: on_speed.actuator_m,
            };
            let mut y = plant.initial_state(&on_speed);
            let mut sum = 0.0;
            let mut count = 0u64;
            for n in 0..=steps {
                if n >= average_from {
                    sum += plant.output_omega(omega_in, y[crate::drive::OMEGA_M]);
                    count += 1;
                }
                if n == steps {
                    break;
                }
                plant.rk4_step(Separate, &mut y, &step, &inputs, &inputs, &inputs);
                check_stable(&y, &plant, (n + 1) as f64 * h)?;
                if n % PROGRESS_STEPS == PROGRESS_STEPS - 1 {
                    let fraction = (done + n as f64 / steps as f64) / runs;
                    if observer.progress(fraction) == Flow::Stop {
                        return Err(SimError::Cancelled);
                    }
                }
            }
            done += 1.0;
            points.push([torque, sum / count as f64 * RPM_PER_RAD_S]);
        }
        let fit = fit_line(&points);
        curves.push(Curve {
            input_rpm,
            slope_rad_s_per_nm: fit.slope / RPM_PER_RAD_S,
            slope_rpm_per_nm: fit.slope,
            intercept_rpm: fit.intercept,
            r_squared: fit.r_squared,
            closed_form_slope_rad_s_per_nm: closed_form,
            closed_form_slope_rpm_per_nm: closed_form * RPM_PER_RAD_S,
            swashplate_deg: plant.servo.angle_deg(on_speed.actuator_m),
            points,
        });
    }
    observer.progress(1.0);
    Ok(Characteristic { curves })
}

struct Fit {
    slope: f64,
    intercept: f64,
    r_squared: f64,
}

/// Ordinary least squares of y on x.
fn fit_line(points: &[[f64; 2]]) -> Fit {
    let n = points.len() as f64;
    let mean_x = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let mean_y = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p[0] - mean_x).powi(2)).sum();
    let sxy: f64 = points
        .iter()
        .map(|p| (p[0] - mean_x) * (p[1] - mean_y))
        .sum();
    let syy: f64 = points.iter().map(|p| (p[1] - mean_y).powi(2)).sum();
    let slope = sxy / sxx;
    let intercept = mean_y - slope * mean_x;
    let residual: f64 = points
        .iter()
        .map(|p| (p[1] - intercept - slope * p[0]).powi(2))
        .sum();
    let r_squared = if syy > 0.0 { 1.0 - residual / syy } else { 1.0 };
    Fit {
        slope,
        intercept,
        r_squared,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_line_fits_itself() {
        let points: Vec<[f64; 2]> = (0..5).map(|i| [i as f64, 3.0 - 2.0 * i as f64]).collect();
        let fit = fit_line(&points);
        assert_relative_eq!(fit.slope, -2.0, max_relative = 1e-12);
        assert_relative_eq!(fit.intercept, 3.0, max_relative = 1e-12);
        assert_relative_eq!(fit.r_squared, 1.0, max_relative = 1e-12);
    }
}
