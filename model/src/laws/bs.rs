//! Balanced spacing: the bidirectional BDBM law (paper Eqs. 27-29, after Yi
//! et al. 2022). The desired gap leans towards the middle between the gap
//! ahead and the gap behind, so a vehicle that is tailgated opens up.

use serde::{Deserialize, Serialize};

use super::{CarFollowing, Situation};

/// BDBM parameters (Table 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Bs {
    /// Time headway `T` (s).
    pub time_headway: f64,
    /// Maximum acceleration `a_max` (m/s²).
    pub max_acceleration: f64,
    /// Comfortable deceleration `b` (m/s²).
    pub comfortable_deceleration: f64,
    /// Standstill gap `d0` (m).
    pub standstill_gap: f64,
    /// Balance weight `lambda` on `Df - gap`.
    pub balance: f64,
    /// Free-flow speed `v_f` (m/s).
    pub free_speed: f64,
}

impl Default for Bs {
    fn default() -> Self {
        Bs {
            time_headway: 2.5,
            max_acceleration: 1.0,
            comfortable_deceleration: 2.0,
            standstill_gap: 2.0,
            balance: 0.5,
            free_speed: 33.3,
        }
    }
}

impl Bs {
    /// Eq. (27): `S = d0 + max(0, v T - v (vp - v)/(2 sqrt(a b)) + lambda (Df - gap))`.
    ///
    /// Without a gap behind (a topology without the follower) the balance
    /// term drops out: Eq. (27) with `lambda = 0`.
    pub fn desired_gap(&self, s: &Situation) -> f64 {
        let balance = match s.gap_behind {
            Some(behind) => self.balance * (behind - s.gap),
            None => 0.0,
        };
        let dynamic = s.v * self.time_headway
            - s.v * (s.predecessor.v - s.v)
                / (2.0 * (self.max_acceleration * self.comfortable_deceleration).sqrt())
            + balance;
        self.standstill_gap + dynamic.max(0.0)
    }
}

impl CarFollowing for Bs {
    /// Eq. (29): `u = a_max (1 - (v/v_f)^4 - (S/gap)^2)`.
    fn acceleration(&self, s: &Situation) -> f64 {
        let desired = self.desired_gap(s);
        self.max_acceleration * (1.0 - (s.v / self.free_speed).powi(4) - (desired / s.gap).powi(2))
    }
}

#[cfg(test)]
mod tests {
    use super::super::follow;
    use super::*;

    #[test]
    fn matches_the_formula_by_hand() {
        // v = 10, vp = 9, gap = 40, Df = 20:
        // S = 2 + max(0, 25 - 10*(-1)/(2 sqrt 2) + 0.5*(20 - 40))
        //   = 2 + 25 + 3.5355339 - 10 = 20.5355339...
        // u = 1 - (10/33.3)^4 - (20.5355339/40)^2 = 0.7282999...
        let mut s = follow(10.0, 40.0, 9.0, 0.0);
        s.gap_behind = Some(20.0);
        let law = Bs::default();
        let desired = 2.0 + 25.0 + 10.0 / (2.0 * 2f64.sqrt()) - 10.0;
        assert!((law.desired_gap(&s) - desired).abs() < 1e-12);
        let by_hand = 1.0 - (10.0f64 / 33.3).powi(4) - (desired / 40.0).powi(2);
        assert!((law.acceleration(&s) - by_hand).abs() < 1e-12);
        assert!((law.acceleration(&s) - 0.728_299_9).abs() < 1e-6);
    }

    #[test]
    fn desired_gap_never_drops_below_d0() {
        // Tailgated (Df = 1) with a large gap ahead: the max(0, .) keeps S = d0.
        let mut s = follow(5.0, 100.0, 5.0, 0.0);
        s.gap_behind = Some(1.0);
        assert_eq!(Bs::default().desired_gap(&s), 2.0);
    }

    #[test]
    fn without_a_gap_behind_lambda_is_zero() {
        // v = 10, vp = 10, gap = 40: S = 2 + 25 = 27.
        let s = follow(10.0, 40.0, 10.0, 0.0);
        assert_eq!(Bs::default().desired_gap(&s), 27.0);
        let mut balanced = s;
        balanced.gap_behind = Some(40.0);
        assert_eq!(Bs::default().desired_gap(&balanced), 27.0);
    }
}
