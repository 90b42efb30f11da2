//! Variable time gap with relative speed, VTG1 (paper Eqs. 13-17): the time
//! gap `c1 + mu (v - vp)/v` lengthens when closing in on the predecessor.

use super::ctg::{ACCELERATION_GAIN, GAP_GAIN, SPEED_GAIN};
use serde::{Deserialize, Serialize};

use super::{CarFollowing, Situation, STANDSTILL_GAP};

/// VTG1 parameters (Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Vtg1 {
    /// Base time gap `c1` (s).
    pub base_time_gap: f64,
    /// Relative-speed weight `mu` (s).
    pub relative_speed_weight: f64,
    /// Gap feedback gain `k_e`.
    pub gap_gain: f64,
    /// Speed-difference gain `k_v`.
    pub speed_gain: f64,
    /// Predecessor-acceleration gain `k`.
    pub acceleration_gain: f64,
    /// Standstill gap `d0` (m).
    pub standstill_gap: f64,
}

impl Default for Vtg1 {
    fn default() -> Self {
        Vtg1 {
            base_time_gap: 0.6,
            relative_speed_weight: 0.1,
            gap_gain: GAP_GAIN,
            speed_gain: SPEED_GAIN,
            acceleration_gain: ACCELERATION_GAIN,
            standstill_gap: STANDSTILL_GAP,
        }
    }
}

impl CarFollowing for Vtg1 {
    /// Eq. (17): `u = k_e (gap - (c1 + mu) v + mu vp - d0) + k_v (vp - v) + k ap`.
    fn acceleration(&self, s: &Situation) -> f64 {
        let mu = self.relative_speed_weight;
        self.gap_gain
            * (s.gap - (self.base_time_gap + mu) * s.v + mu * s.predecessor.v - self.standstill_gap)
            + self.speed_gain * (s.predecessor.v - s.v)
            + self.acceleration_gain * s.predecessor.a
    }
}

#[cfg(test)]
mod tests {
    use super::super::follow;
    use super::*;

    #[test]
    fn matches_the_formula_by_hand() {
        // v = 20, gap = 15, vp = 18, ap = 0.4:
        // 0.1*(15 - 0.7*20 + 0.1*18 - 2) + 0.98*(-2) + 0.7*0.4
        // = 0.1*0.8 - 1.96 + 0.28 = -1.6
        let u = Vtg1::default().acceleration(&follow(20.0, 15.0, 18.0, 0.4));
        assert!((u + 1.6).abs() < 1e-12, "{u}");
    }

    #[test]
    fn equilibrium_gap_is_c1_v_plus_d0() {
        // At vp = v the relative-speed terms cancel: gap = 0.6*25 + 2 = 17.
        let u = Vtg1::default().acceleration(&follow(25.0, 17.0, 25.0, 0.0));
        assert!(u.abs() < 1e-12, "{u}");
    }
}
