//! The update scheme (docs/model.md section 3): clamp the command, clamp the
//! speed, record the acceleration actually realised, move trapezoidally.

use crate::Kinematics;

/// Strongest braking a vehicle realises (m/s²).
pub const A_MIN: f64 = -5.0;
/// Strongest acceleration a vehicle realises (m/s²).
pub const A_MAX: f64 = 1.0;
/// Speed limit (m/s).
pub const V_MAX: f64 = 33.3;

/// One step of length `dt` from `state` under the command `u`.
///
/// `a = clamp(u, a_min, a_max)`, `v' = clamp(v + a dt, 0, v_max)`, the
/// realised acceleration `(v' - v)/dt`, `x' = x + (v + v')/2 dt`.
pub fn advance(state: Kinematics, command: f64, dt: f64) -> Kinematics {
    integrate(state, command.clamp(A_MIN, A_MAX), dt)
}

/// The speed clamp and trapezoidal move under an acceleration `a` that is
/// already within the limits.
pub(crate) fn integrate(state: Kinematics, a: f64, dt: f64) -> Kinematics {
    let v = (state.v + a * dt).clamp(0.0, V_MAX);
    Kinematics {
        x: state.x + 0.5 * (state.v + v) * dt,
        v,
        a: (v - state.v) / dt,
    }
}

/// Actuator lag (docs/model.md section 10): the realised acceleration follows
/// the clamped command through a first-order lag of time constant `eta`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lag {
    /// `1 - exp(-dt / eta)`.
    factor: f64,
}

impl Lag {
    /// The lag of time constant `eta` at steps of `dt`.
    pub fn new(eta: f64, dt: f64) -> Lag {
        Lag {
            factor: 1.0 - (-dt / eta).exp(),
        }
    }

    /// `a_act = a_prev + (1 - exp(-dt/eta)) (a_cmd - a_prev)`.
    pub fn apply(&self, previous: f64, command: f64) -> f64 {
        previous + self.factor * (command - previous)
    }

    /// One step through the lag: clamp, lag, then the update scheme.
    pub fn advance(&self, state: Kinematics, command: f64, dt: f64) -> Kinematics {
        integrate(state, self.apply(state.a, command.clamp(A_MIN, A_MAX)), dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_within_limits_is_realised() {
        // a = 0.5: v' = 10 + 0.05 = 10.05, x' = 100 + 0.5*(10 + 10.05)*0.1.
        let next = advance(
            Kinematics {
                x: 100.0,
                v: 10.0,
                a: 0.0,
            },
            0.5,
            0.1,
        );
        assert_eq!(next.v, 10.0 + 0.5 * 0.1);
        assert_eq!(next.x, 100.0 + 0.5 * (10.0 + next.v) * 0.1);
        assert_eq!(next.a, (next.v - 10.0) / 0.1);
        assert!((next.a - 0.5).abs() < 1e-12);
    }

    #[test]
    fn commands_are_clamped_to_the_acceleration_limits() {
        // u = 3 is clamped to 1: v' = 5.1.
        let next = advance(
            Kinematics {
                x: 0.0,
                v: 5.0,
                a: 0.0,
            },
            3.0,
            0.1,
        );
        assert_eq!(next.v, 5.0 + 1.0 * 0.1);
        // u = -9 is clamped to -5: v' = 5 - 0.5 = 4.5, x' = 0.475.
        let next = advance(
            Kinematics {
                x: 0.0,
                v: 5.0,
                a: 0.0,
            },
            -9.0,
            0.1,
        );
        assert_eq!(next.v, 4.5);
        assert_eq!(next.x, 0.5 * (5.0 + 4.5) * 0.1);
        // An infinitely hard brake (IDM with gap 0) is the hardest brake.
        let next = advance(
            Kinematics {
                x: 0.0,
                v: 5.0,
                a: 0.0,
            },
            f64::NEG_INFINITY,
            0.1,
        );
        assert_eq!(next.v, 4.5);
    }

    #[test]
    fn actuator_lag_by_hand() {
        // eta = 0.3, dt = 0.1: factor 1 - exp(-1/3) = 0.2834687...
        // From a_prev = 0 toward a command of 3 (clamped to 1): a = 0.2834687.
        let lag = Lag::new(0.3, 0.1);
        let factor = 1.0 - (-1.0f64 / 3.0).exp();
        assert!((factor - 0.283_468_7).abs() < 1e-7);
        let next = lag.advance(
            Kinematics {
                x: 0.0,
                v: 10.0,
                a: 0.0,
            },
            3.0,
            0.1,
        );
        assert_eq!(next.v, 10.0 + factor * 0.1);
        assert!((next.a - factor).abs() < 1e-12);
        // From a_prev = -2 toward 1: -2 + factor * 3.
        assert_eq!(lag.apply(-2.0, 1.0), -2.0 + factor * 3.0);
    }

    #[test]
    fn speed_clamps_change_the_realised_acceleration() {
        // Braking at -5 from 0.2 m/s stops at 0: realised a = -0.2/0.1 = -2.
        let next = advance(
            Kinematics {
                x: 10.0,
                v: 0.2,
                a: 0.0,
            },
            -5.0,
            0.1,
        );
        assert_eq!(next.v, 0.0);
        assert_eq!(next.a, -0.2 / 0.1);
        assert_eq!(next.x, 10.0 + 0.5 * 0.2 * 0.1);
        // Accelerating at the speed limit realises a = 0.
        let next = advance(
            Kinematics {
                x: 0.0,
                v: V_MAX,
                a: 1.0,
            },
            1.0,
            0.1,
        );
        assert_eq!(next.v, V_MAX);
        assert_eq!(next.a, 0.0);
        assert_eq!(next.x, V_MAX * 0.1);
    }
}
