//! The Intelligent Driver Model for human-driven vehicles (docs/model.md section 4, a
//! choice: the paper does not state its HV model). Treiber, Hennecke and
//! Helbing (2000). A human driver reads only the predecessor (Assumption 1).

use serde::{Deserialize, Serialize};

use super::{CarFollowing, Situation};

/// IDM parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Idm {
    /// Desired speed `v0` (m/s).
    pub desired_speed: f64,
    /// Safe time headway `T` (s).
    pub time_headway: f64,
    /// Maximum acceleration `a_max` (m/s²).
    pub max_acceleration: f64,
    /// Comfortable deceleration `b` (m/s²).
    pub comfortable_deceleration: f64,
    /// Jam distance `s0` (m).
    pub jam_distance: f64,
}

impl Default for Idm {
    fn default() -> Self {
        Idm {
            desired_speed: 33.3,
            time_headway: 1.5,
            max_acceleration: 1.0,
            comfortable_deceleration: 2.0,
            jam_distance: 2.0,
        }
    }
}

impl Idm {
    /// The desired gap `s* = s0 + max(0, v T + v (v - vp) / (2 sqrt(a b)))`.
    pub fn desired_gap(&self, v: f64, vp: f64) -> f64 {
        let dynamic = v * self.time_headway
            + v * (v - vp) / (2.0 * (self.max_acceleration * self.comfortable_deceleration).sqrt());
        self.jam_distance + dynamic.max(0.0)
    }
}

impl CarFollowing for Idm {
    /// `u = a_max (1 - (v/v0)^4 - (s*/gap)^2)`.
    fn acceleration(&self, s: &Situation) -> f64 {
        let desired = self.desired_gap(s.v, s.predecessor.v);
        self.max_acceleration
            * (1.0 - (s.v / self.desired_speed).powi(4) - (desired / s.gap).powi(2))
    }
}

#[cfg(test)]
mod tests {
    use super::super::follow;
    use super::*;

    #[test]
    fn matches_the_formula_by_hand() {
        // v = 10, vp = 12, gap = 30: s* = 2 + max(0, 15 + 10*(-2)/(2*sqrt 2))
        //   = 2 + 15 - 7.0710678... = 9.9289321881...
        // u = 1 - (10/33.3)^4 - (9.9289321881/30)^2
        //   = 1 - 0.0081312... - 0.1095378... = 0.8823309...
        let law = Idm::default();
        let s_star = 2.0 + 15.0 - 20.0 / (2.0 * 2f64.sqrt());
        assert!((law.desired_gap(10.0, 12.0) - s_star).abs() < 1e-12);
        let u = law.acceleration(&follow(10.0, 30.0, 12.0, 0.0));
        let by_hand = 1.0 - (10.0f64 / 33.3).powi(4) - (s_star / 30.0).powi(2);
        assert!((u - by_hand).abs() < 1e-12);
        assert!((u - 0.882_330_9).abs() < 1e-6, "{u}");
    }

    #[test]
    fn at_rest_it_starts_and_desired_gap_never_drops_below_s0() {
        // v = 0, gap = 245: u = 1 - 0 - (2/245)^2 = 0.99993336...
        let u = Idm::default().acceleration(&follow(0.0, 245.0, 0.0, 0.0));
        assert!((u - (1.0 - (2.0f64 / 245.0).powi(2))).abs() < 1e-15);
        // Closing in fast from behind a much faster predecessor: s* = s0.
        assert_eq!(Idm::default().desired_gap(5.0, 30.0), 2.0);
    }
}
