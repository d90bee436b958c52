//! The generator control unit (MODEL.md §4): lookup-table feedforward on input speed plus
//! a discrete PID on the measured generator frequency, commanding the swash-plate servo.

use crate::drive::{Plant, RPM_PER_RAD_S};
use crate::profile::{Lookup, Profile};
use crate::scenario::{Feedforward, Scenario};

/// Input speeds of the `"auto"` table, rpm: 25 points from 3000 to 9000.
const AUTO_TABLE_RPM: (f64, f64, usize) = (3000.0, 9000.0, 25);

/// Input speed (rpm) → actuator position (m), linear, clamped at the table ends.
#[derive(Debug, Clone)]
pub struct FeedforwardMap {
    /// `None` for `"none"`: no feedforward.
    table: Option<Profile>,
}

impl FeedforwardMap {
    pub fn new(s: &Scenario, plant: &Plant) -> FeedforwardMap {
        let table = match &s.controller.feedforward {
            Feedforward::None => None,
            Feedforward::Table(t) => Some(Profile::new(&t.table)),
            Feedforward::Auto => Some(Profile::new(&auto_table(plant))),
        };
        FeedforwardMap { table }
    }

    /// The feedforward position for an input speed, m.
    #[inline]
    pub fn position_m(&self, input_rpm: f64) -> f64 {
        self.table.as_ref().map_or(0.0, |t| t.value(input_rpm))
    }

    /// [`FeedforwardMap::position_m`] for a run, which looks up slowly varying speeds: it
    /// remembers the table segment between calls instead of searching every tick.
    pub fn lookup(&self) -> FeedforwardLookup<'_> {
        FeedforwardLookup {
            table: self.table.as_ref().map(Profile::lookup),
        }
    }
}

/// A [`FeedforwardMap`] with the memory of a [`Lookup`]; the same values, bit for bit.
#[derive(Debug, Clone)]
pub struct FeedforwardLookup<'a> {
    table: Option<Lookup<'a>>,
}

impl FeedforwardLookup<'_> {
    /// The feedforward position for an input speed, m.
    #[inline]
    pub fn position_m(&mut self, input_rpm: f64) -> f64 {
        self.table.as_mut().map_or(0.0, |t| t.value(input_rpm))
    }
}

/// The no-load, leakage-free inverse of the kinematics:
/// tan γ = D_m·(ω_ref − k_c·ω_in)/(k_r·c·k_p·ω_in), x = arm·sin(atan(tan γ)), clamped to
/// the stroke (a direct drive at low input speed asks for more than the servo can give).
fn auto_table(plant: &Plant) -> Vec<[f64; 2]> {
    let (low, high, points) = AUTO_TABLE_RPM;
    let h = &plant.hydraulics;
    (0..points)
        .map(|i| {
            let rpm = low + (high - low) * i as f64 / (points - 1) as f64;
            let omega_in = rpm / RPM_PER_RAD_S;
            let tan_gamma = h.motor_displacement
                * (plant.omega_ref - plant.carrier_ratio * omega_in)
                / (plant.ring_ratio * h.displacement_coefficient * plant.pump_ratio * omega_in);
            let x = plant.servo.position_for_tan(tan_gamma);
            [rpm, plant.servo.clamp(x)]
        })
        .collect()
}

/// The PID's memory between ticks.
#[derive(Debug, Clone, Copy)]
pub struct Pid {
    kp: f64,
    /// The tick's constant factors, computed once exactly as the tick would compute
    /// them (so the results are the same bits): T_f/(T_f + T_c), K_d/(T_f + T_c), K_i·T_c.
    derivative_decay: f64,
    derivative_gain: f64,
    integral_gain: f64,
    stroke: f64,
    /// e_{k−1}, Hz.
    pub last_error: f64,
    /// I_k, m.
    pub integrator: f64,
    /// D_k, m.
    pub derivative: f64,
    /// u_k, m.
    pub output: f64,
    pub active: bool,
}

impl Pid {
    /// The PID before its first tick: bumpless, so that x_ff + u_0 = x_0.
    pub fn new(s: &Scenario, stroke: f64, x_ff0: f64, x0: f64) -> Pid {
        let pid = &s.controller.pid;
        let period_s = s.controller.sample_s;
        let tf_tc = pid.derivative_filter_s + period_s;
        Pid {
            kp: pid.kp,
            derivative_decay: pid.derivative_filter_s / tf_tc,
            derivative_gain: pid.kd / tf_tc,
            integral_gain: pid.ki * period_s,
            stroke,
            last_error: 0.0,
            integrator: x0 - x_ff0,
            derivative: 0.0,
            output: x0 - x_ff0,
            active: true,
        }
    }

    /// One GCU tick with frequency error `error` (Hz) and feedforward `x_ff` (m); returns
    /// the unclamped command x_ff + u (MODEL.md §4 steps 4–5).
    #[inline]
    pub fn tick(&mut self, error: f64, x_ff: f64, connected: bool) -> f64 {
        if connected {
            self.derivative = self.derivative_decay * self.derivative
                + self.derivative_gain * (error - self.last_error);
            // Conditional integration: no winding further into a saturated command.
            let candidate = self.integrator + self.integral_gain * error;
            let command = x_ff + self.kp * error + candidate + self.derivative;
            let winds_up =
                (command > self.stroke && error > 0.0) || (command < -self.stroke && error < 0.0);
            if !winds_up {
                self.integrator = candidate;
            }
            self.output = self.kp * error + self.integrator + self.derivative;
        } else {
            self.output = 0.0;
            self.derivative = 0.0;
        }
        self.active = connected;
        self.last_error = error;
        x_ff + self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn auto_table_reproduces_straight_through_and_the_on_speed_angle() {
        let s = Scenario::default();
        let plant = Plant::new(&s);
        let ff = FeedforwardMap::new(&s, &plant);
        // At the straight-through input speed (6400 rpm) the plate is at 0, up to the
        // error of interpolating the 250 rpm grid linearly (2.2 µm here).
        assert_abs_diff_eq!(ff.position_m(6400.0), 0.0, epsilon = 3e-6);
        // Below it the pump must deliver (γ > 0, overdrive); above it, absorb.
        assert!(ff.position_m(4300.0) > 0.0);
        assert!(ff.position_m(8600.0) < 0.0);
        // Clamped at the table ends.
        assert_eq!(ff.position_m(100.0), ff.position_m(3000.0));
    }

    #[test]
    fn integrator_holds_when_the_command_saturates() {
        let s = Scenario::default();
        let mut pid = Pid::new(&s, 0.008, 0.0, 0.0079);
        let before = pid.integrator;
        // A large positive error pushes the command past +stroke: the integrator holds.
        let cmd = pid.tick(1000.0, 0.0, true);
        assert!(cmd > 0.008);
        assert_eq!(pid.integrator, before);
        // A negative error unwinds it.
        pid.tick(-1.0, 0.0, true);
        assert!(pid.integrator < before);
    }

    #[test]
    fn a_cut_out_holds_the_integrator_and_zeroes_the_output() {
        let s = Scenario::default();
        let mut pid = Pid::new(&s, 0.008, 0.0, 0.001);
        let cmd = pid.tick(5.0, 0.0005, false);
        assert_eq!(cmd, 0.0005);
        assert_eq!(pid.integrator, 0.001);
        assert_eq!(pid.output, 0.0);
        assert!(!pid.active);
        assert_eq!(pid.last_error, 5.0);
    }
}
