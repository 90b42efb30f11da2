//! Constant time gap (paper Eqs. 10-12): the desired spacing grows linearly
//! with own speed. Reads the predecessor's gap, speed and acceleration.

use serde::{Deserialize, Serialize};

use super::{CarFollowing, Situation, STANDSTILL_GAP};
use crate::composition::Role;

/// Gap feedback gain `k_e` shared by CTG, VTG1 and VTG2 (Table 3).
pub const GAP_GAIN: f64 = 0.1;
/// Speed-difference gain `k_v` shared by CTG, VTG1 and VTG2 (Table 3).
pub const SPEED_GAIN: f64 = 0.98;
/// Predecessor-acceleration gain `k` shared by CTG, VTG1 and VTG2 (Table 3).
pub const ACCELERATION_GAIN: f64 = 0.7;

/// CTG parameters of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ctg {
    /// Time gap `h` (s): 1.1 for leaders, 0.6 for followers.
    pub time_gap: f64,
    /// Gap feedback gain `k_e`.
    pub gap_gain: f64,
    /// Speed-difference gain `k_v`.
    pub speed_gain: f64,
    /// Predecessor-acceleration gain `k`.
    pub acceleration_gain: f64,
    /// Standstill gap `d0` (m).
    pub standstill_gap: f64,
}

impl Ctg {
    /// Time gap of a platoon leader (LV1, LV2).
    pub const LEADER_TIME_GAP: f64 = 1.1;
    /// Time gap of a platoon follower (PV).
    pub const FOLLOWER_TIME_GAP: f64 = 0.6;

    /// The paper's CTG for a vehicle of `role`.
    pub fn for_role(role: Role) -> Ctg {
        CtgTable::default().for_role(role)
    }
}

impl Default for Ctg {
    /// A follower's CTG.
    fn default() -> Self {
        Ctg::for_role(Role::PV)
    }
}

/// The `[ctg]` table of a launch file: CTG's parameters, with one time gap
/// for platoon leaders and one for followers (Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CtgTable {
    /// Time gap `h` of a platoon leader (s).
    pub leader_time_gap: f64,
    /// Time gap `h` of a platoon follower (s).
    pub follower_time_gap: f64,
    /// Gap feedback gain `k_e`.
    pub gap_gain: f64,
    /// Speed-difference gain `k_v`.
    pub speed_gain: f64,
    /// Predecessor-acceleration gain `k`.
    pub acceleration_gain: f64,
    /// Standstill gap `d0` (m).
    pub standstill_gap: f64,
}

impl Default for CtgTable {
    fn default() -> Self {
        CtgTable {
            leader_time_gap: Ctg::LEADER_TIME_GAP,
            follower_time_gap: Ctg::FOLLOWER_TIME_GAP,
            gap_gain: GAP_GAIN,
            speed_gain: SPEED_GAIN,
            acceleration_gain: ACCELERATION_GAIN,
            standstill_gap: STANDSTILL_GAP,
        }
    }
}

impl CtgTable {
    /// The CTG of a vehicle of `role`: the leaders' time gap for LV1 and
    /// LV2, the followers' for a PV.
    pub fn for_role(&self, role: Role) -> Ctg {
        let time_gap = match role {
            Role::PV => self.follower_time_gap,
            _ => self.leader_time_gap,
        };
        Ctg {
            time_gap,
            gap_gain: self.gap_gain,
            speed_gain: self.speed_gain,
            acceleration_gain: self.acceleration_gain,
            standstill_gap: self.standstill_gap,
        }
    }
}

impl CarFollowing for Ctg {
    /// Eq. (12): `u = k_e (gap - v h - d0) + k_v (vp - v) + k ap`.
    fn acceleration(&self, s: &Situation) -> f64 {
        self.gap_gain * (s.gap - s.v * self.time_gap - self.standstill_gap)
            + self.speed_gain * (s.predecessor.v - s.v)
            + self.acceleration_gain * s.predecessor.a
    }
}

#[cfg(test)]
mod tests {
    use super::super::follow;
    use super::*;

    #[test]
    fn follower_matches_the_formula_by_hand() {
        // h = 0.6, v = 20, gap = 16, vp = 21, ap = -0.5:
        // 0.1*(16 - 12 - 2) + 0.98*1 + 0.7*(-0.5) = 0.2 + 0.98 - 0.35 = 0.83
        let u = Ctg::for_role(Role::PV).acceleration(&follow(20.0, 16.0, 21.0, -0.5));
        assert!((u - 0.83).abs() < 1e-12, "{u}");
    }

    #[test]
    fn leaders_keep_the_longer_time_gap() {
        // h = 1.1, v = 20, gap = 24, vp = 20, ap = 0: 0.1*(24 - 22 - 2) = 0.
        for role in [Role::LV1, Role::LV2] {
            let u = Ctg::for_role(role).acceleration(&follow(20.0, 24.0, 20.0, 0.0));
            assert!(u.abs() < 1e-12, "{u}");
        }
        // The same situation for a follower (h = 0.6): 0.1*(24 - 12 - 2) = 1.0.
        let u = Ctg::for_role(Role::PV).acceleration(&follow(20.0, 24.0, 20.0, 0.0));
        assert!((u - 1.0).abs() < 1e-12, "{u}");
    }
}
