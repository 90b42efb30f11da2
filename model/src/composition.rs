//! Who is HV, LV1, LV2 or PV (docs/model.md section 2, paper sections 3.3-3.4),
//! and the theory it is compared with (Eqs. 1-6).

use serde::{Deserialize, Serialize};

use crate::random::SplitMix64;

/// Human-driven or connected automated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleType {
    /// Human-driven.
    Hv,
    /// Connected and automated.
    Cav,
}

/// The part a vehicle plays in the traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Role {
    /// Human-driven vehicle.
    HV,
    /// Platoon leader behind a human-driven vehicle.
    LV1,
    /// Platoon leader behind another CAV (a platoon that hit the size limit).
    LV2,
    /// Platoon follower.
    PV,
}

impl Role {
    /// Every role, in the order of the summaries.
    pub const ALL: [Role; 4] = [Role::HV, Role::LV1, Role::LV2, Role::PV];

    /// The role's name: `HV`, `LV1`, `LV2` or `PV`.
    pub fn name(self) -> &'static str {
        match self {
            Role::HV => "HV",
            Role::LV1 => "LV1",
            Role::LV2 => "LV2",
            Role::PV => "PV",
        }
    }

    /// Whether the vehicle is a CAV (any role but HV).
    pub fn is_cav(self) -> bool {
        self != Role::HV
    }

    /// Whether the vehicle leads a platoon (LV1 or LV2).
    pub fn is_leader(self) -> bool {
        matches!(self, Role::LV1 | Role::LV2)
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The types of `n` vehicles for platoon intensity O = 1: the last
/// `round(p n)` vehicles are the CAVs, one contiguous block.
pub fn block_types(n: u32, penetration: f64) -> Vec<VehicleType> {
    let cavs = (penetration * n as f64).round() as u32;
    (0..n)
        .map(|i| {
            if i >= n - cavs {
                VehicleType::Cav
            } else {
                VehicleType::Hv
            }
        })
        .collect()
}

/// The transition probabilities of Eq. (4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transitions {
    /// CAV followed by HV, `t_AH = (1 - O)(1 - p)`.
    pub cav_hv: f64,
    /// CAV followed by CAV, `t_AA = 1 - t_AH`.
    pub cav_cav: f64,
    /// HV followed by CAV, `t_HA = (1 - O) p`.
    pub hv_cav: f64,
    /// HV followed by HV, `t_HH = 1 - t_HA`.
    pub hv_hv: f64,
}

impl Transitions {
    /// Eq. (4).
    pub fn new(penetration: f64, intensity: f64) -> Transitions {
        let cav_hv = (1.0 - intensity) * (1.0 - penetration);
        let hv_cav = (1.0 - intensity) * penetration;
        Transitions {
            cav_hv,
            cav_cav: 1.0 - cav_hv,
            hv_cav,
            hv_hv: 1.0 - hv_cav,
        }
    }
}

/// The types of `n` vehicles drawn front to back as the Markov chain of
/// Eq. (4): vehicle 0 is a CAV with probability p, then each next type
/// follows the transition probabilities.
pub fn markov_types(n: u32, penetration: f64, intensity: f64, seed: u64) -> Vec<VehicleType> {
    let t = Transitions::new(penetration, intensity);
    let mut rng = SplitMix64::new(seed);
    let mut types = Vec::with_capacity(n as usize);
    let mut current = if rng.next_f64() < penetration {
        VehicleType::Cav
    } else {
        VehicleType::Hv
    };
    for _ in 0..n {
        types.push(current);
        let draw = rng.next_f64();
        current = match current {
            VehicleType::Cav if draw < t.cav_cav => VehicleType::Cav,
            VehicleType::Hv if draw < t.hv_cav => VehicleType::Cav,
            _ => VehicleType::Hv,
        };
    }
    types
}

/// A vehicle's place in the traffic: its role and, for a CAV, its platoon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// Its role.
    pub role: Role,
    /// The platoon's leader (the vehicle itself for a leader).
    pub leader: Option<u32>,
    /// The platoon's last vehicle.
    pub tail: Option<u32>,
}

/// Roles along the ring (docs/model.md section 2): along each maximal run of
/// consecutive CAVs, front to back, positions 1, S+1, 2S+1, ... lead (LV1
/// behind an HV, LV2 behind a CAV), the others follow. A run may wrap the
/// seam; when every vehicle is a CAV the run starts at vehicle 0 (an LV2).
pub fn place(types: &[VehicleType], platoon_size: u32) -> Vec<Placement> {
    let n = types.len();
    let mut placements = vec![
        Placement {
            role: Role::HV,
            leader: None,
            tail: None,
        };
        n
    ];
    let is_cav = |i: usize| types[i] == VehicleType::Cav;
    let run_starts: Vec<usize> = (0..n)
        .filter(|&i| is_cav(i) && !is_cav((i + n - 1) % n))
        .collect();
    let run_starts = if run_starts.is_empty() && n > 0 && is_cav(0) {
        vec![0]
    } else {
        run_starts
    };
    for start in run_starts {
        let mut members: Vec<usize> = Vec::new();
        let mut i = start;
        for position in 0..n {
            if !is_cav(i) {
                break;
            }
            if position % platoon_size as usize == 0 {
                close_platoon(&mut placements, &members);
                members.clear();
            }
            members.push(i);
            placements[i] = Placement {
                role: if position % platoon_size as usize != 0 {
                    Role::PV
                } else if types[(i + n - 1) % n] == VehicleType::Hv {
                    Role::LV1
                } else {
                    Role::LV2
                },
                leader: Some(members[0] as u32),
                tail: None,
            };
            i = (i + 1) % n;
        }
        close_platoon(&mut placements, &members);
    }
    placements
}

fn close_platoon(placements: &mut [Placement], members: &[usize]) {
    if let Some(&tail) = members.last() {
        for &m in members {
            placements[m].tail = Some(tail as u32);
        }
    }
}

/// Shares of LV1, LV2 and PV among all vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Shares {
    /// Share of LV1 among all vehicles.
    pub lv1: f64,
    /// Share of LV2 among all vehicles.
    pub lv2: f64,
    /// Share of PV among all vehicles.
    pub pv: f64,
}

impl Shares {
    /// The shares of a set of placements.
    pub fn of(placements: &[Placement]) -> Shares {
        let n = placements.len() as f64;
        let count = |role| placements.iter().filter(|p| p.role == role).count() as f64 / n;
        Shares {
            lv1: count(Role::LV1),
            lv2: count(Role::LV2),
            pv: count(Role::PV),
        }
    }
}

/// Eqs. (1)-(3) with Eq. (4): the expected shares of an infinite stationary
/// sequence with penetration `p`, platoon size limit `S` and intensity `O`.
/// At O = 1 they are Eq. (5): no LV1, `p/S` LV2 and `(S-1)p/S` PV.
pub fn theory(penetration: f64, platoon_size: u32, intensity: f64) -> Shares {
    let s = platoon_size as f64;
    let p = penetration;
    if intensity >= 1.0 {
        // Eq. (5).
        return Shares {
            lv1: 0.0,
            lv2: p / s,
            pv: (s - 1.0) * p / s,
        };
    }
    let t = Transitions::new(p, intensity);
    // Eq. (1).
    let lv1 = (1.0 - p) * t.hv_cav;
    let full = t.cav_cav.powi(platoon_size as i32);
    if full >= 1.0 {
        // p = 1: only LV2 and PV, every S-th vehicle leads.
        return Shares {
            lv1: 0.0,
            lv2: p / s,
            pv: (s - 1.0) * p / s,
        };
    }
    Shares {
        lv1,
        // Eq. (2).
        lv2: full * lv1 / (1.0 - full),
        // Eq. (3).
        pv: t.cav_cav * (1.0 - t.cav_cav.powi(platoon_size as i32 - 1)) * lv1
            / (t.cav_hv * (1.0 - full)),
    }
}

/// Coefficient of determination of `simulated` against `theory`:
/// `1 - sum (sim - th)^2 / sum (th - mean th)^2`. None where the theory is
/// constant (use [`rmse`] then).
pub fn r_squared(simulated: &[f64], theory: &[f64]) -> Option<f64> {
    let mean = theory.iter().sum::<f64>() / theory.len() as f64;
    let total: f64 = theory.iter().map(|t| (t - mean).powi(2)).sum();
    if total <= 1e-15 {
        return None;
    }
    let residual: f64 = simulated
        .iter()
        .zip(theory)
        .map(|(s, t)| (s - t).powi(2))
        .sum();
    Some(1.0 - residual / total)
}

/// Root-mean-square error of `simulated` against `theory`.
pub fn rmse(simulated: &[f64], theory: &[f64]) -> f64 {
    let sum: f64 = simulated
        .iter()
        .zip(theory)
        .map(|(s, t)| (s - t).powi(2))
        .sum();
    (sum / theory.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use VehicleType::{Cav as A, Hv as H};

    fn roles(placements: &[Placement]) -> Vec<Role> {
        placements.iter().map(|p| p.role).collect()
    }

    #[test]
    fn block_of_the_last_cavs_rounds_half_away_from_zero() {
        // N = 10, p = 0.25: round(2.5) = 3 CAVs, vehicles 7, 8, 9.
        assert_eq!(block_types(10, 0.25), vec![H, H, H, H, H, H, H, A, A, A]);
        assert_eq!(block_types(4, 0.0), vec![H; 4]);
        assert_eq!(block_types(4, 1.0), vec![A; 4]);
    }

    #[test]
    fn block_run_is_split_every_s_vehicles() {
        // N = 10, 7 CAVs (3..9), S = 3: 3 LV1, 4 5 PV, 6 LV2, 7 8 PV, 9 LV2.
        let placements = place(&block_types(10, 0.7), 3);
        use Role::*;
        assert_eq!(
            roles(&placements),
            vec![HV, HV, HV, LV1, PV, PV, LV2, PV, PV, LV2]
        );
        assert_eq!(placements[5].leader, Some(3));
        assert_eq!(placements[5].tail, Some(5));
        assert_eq!(placements[8].leader, Some(6));
        assert_eq!(placements[9].leader, Some(9));
        assert_eq!(placements[9].tail, Some(9));
        assert_eq!(placements[0].leader, None);
    }

    #[test]
    fn all_cavs_start_with_an_lv2_at_vehicle_0() {
        use Role::*;
        let placements = place(&[A; 6], 4);
        assert_eq!(roles(&placements), vec![LV2, PV, PV, PV, LV2, PV]);
        assert_eq!(placements[3].tail, Some(3));
        assert_eq!(placements[5].leader, Some(4));
        assert_eq!(placements[5].tail, Some(5));
    }

    #[test]
    fn a_run_that_wraps_the_seam_is_one_platoon() {
        // CAVs 4, 5, 0, 1 behind HVs 2, 3: the run starts at 4 and wraps.
        use Role::*;
        let placements = place(&[A, A, H, H, A, A], 4);
        assert_eq!(roles(&placements), vec![PV, PV, HV, HV, LV1, PV]);
        for i in [0, 1, 5] {
            assert_eq!(placements[i].leader, Some(4));
            assert_eq!(placements[i].tail, Some(1));
        }
    }

    #[test]
    fn size_one_makes_every_cav_a_leader_and_no_cavs_all_human() {
        use Role::*;
        assert_eq!(roles(&place(&[H, A, A, A], 1)), vec![HV, LV1, LV2, LV2]);
        assert_eq!(roles(&place(&[H; 3], 4)), vec![HV; 3]);
    }

    #[test]
    fn theory_at_full_intensity_is_eq_5() {
        let shares = theory(0.6, 4, 1.0);
        assert_eq!(shares.lv1, 0.0);
        assert!((shares.lv2 - 0.15).abs() < 1e-15);
        assert!((shares.pv - 0.45).abs() < 1e-15);
    }

    #[test]
    fn theory_at_zero_intensity_by_hand() {
        // O = 0, p = 0.5, S = 2: t_AH = t_AA = t_HA = t_HH = 0.5.
        // Eq. 1: P_LV1 = 0.5*0.5 = 0.25; Eq. 2: 0.25*0.25/0.75 = 1/12;
        // Eq. 3: 0.5*(1 - 0.5)*0.25/(0.5*0.75) = 1/6.
        // Total CAV share 0.25 + 1/12 + 1/6 = 0.5 = p, as it must.
        let shares = theory(0.5, 2, 0.0);
        assert!((shares.lv1 - 0.25).abs() < 1e-15);
        assert!((shares.lv2 - 1.0 / 12.0).abs() < 1e-15);
        assert!((shares.pv - 1.0 / 6.0).abs() < 1e-15);
        // Eqs. 1-3 always add up to p.
        for p in [0.1, 0.37, 0.8] {
            for o in [0.0, 0.4, 0.9] {
                let s = theory(p, 4, o);
                assert!((s.lv1 + s.lv2 + s.pv - p).abs() < 1e-12, "p {p} O {o}");
            }
        }
    }

    #[test]
    fn markov_composition_approaches_the_theory() {
        // 200 000 vehicles at O = 0.5, p = 0.4, S = 4: the shares agree with
        // Eqs. 1-3 to about 1/sqrt(n).
        let types = markov_types(200_000, 0.4, 0.5, 7);
        let simulated = Shares::of(&place(&types, 4));
        let expected = theory(0.4, 4, 0.5);
        assert!(
            (simulated.lv1 - expected.lv1).abs() < 0.005,
            "{simulated:?} {expected:?}"
        );
        assert!((simulated.lv2 - expected.lv2).abs() < 0.005);
        assert!((simulated.pv - expected.pv).abs() < 0.005);
        // The same seed draws the same traffic.
        assert_eq!(markov_types(50, 0.4, 0.5, 7), types[..50].to_vec());
    }

    #[test]
    fn goodness_of_fit_by_hand() {
        // theory 1, 2, 3 (mean 2, total 2); sim 1, 2, 4: residual 1, R^2 = 0.5.
        assert_eq!(r_squared(&[1.0, 2.0, 4.0], &[1.0, 2.0, 3.0]), Some(0.5));
        assert_eq!(r_squared(&[0.1, 0.0], &[0.0, 0.0]), None);
        assert!((rmse(&[0.1, 0.0], &[0.0, 0.0]) - (0.005f64).sqrt()).abs() < 1e-15);
    }
}
