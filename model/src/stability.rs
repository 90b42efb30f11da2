//! String stability of a homogeneous flow (docs/model.md section 9, paper Eqs.
//! 22-26), from partial derivatives of the implemented laws taken
//! numerically, so the check can never drift from the code.

use serde::Serialize;

use crate::composition::Role;
use crate::laws::{CarFollowing, Law, LawKind, Laws, Motion, Situation};

/// The partial derivatives of `u = g(v, gap, dv) + k ap` at an equilibrium.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Partials {
    /// Equilibrium speed (m/s).
    pub speed: f64,
    /// Equilibrium gap (m), where `g(v, gap, 0) = 0`.
    pub gap: f64,
    /// `g_v = dg/dv` holding gap and dv (vp moves with v).
    pub g_v: f64,
    /// `g_x = dg/dgap`.
    pub g_gap: f64,
    /// `g_dv = dg/d(vp - v)`.
    pub g_dv: f64,
    /// Gain on the predecessor's acceleration `k = du/dap`.
    pub k: f64,
}

impl Partials {
    /// Eq. (26), second line: `g_v² - 2 g_v g_dv - 2 (1 - k) g_x`.
    pub fn criterion(&self) -> f64 {
        self.g_v * self.g_v - 2.0 * self.g_v * self.g_dv - 2.0 * (1.0 - self.k) * self.g_gap
    }

    /// Eq. (26): `0 <= k <= 1` and the criterion is non-negative.
    pub fn is_string_stable(&self) -> bool {
        (0.0..=1.0).contains(&self.k) && self.criterion() >= -1e-9
    }

    /// Eq. (25): `|G(jω)|`, the amplification of a speed disturbance from
    /// one vehicle to the next at angular frequency `omega`.
    pub fn transfer_magnitude(&self, omega: f64) -> f64 {
        let w2 = omega * omega;
        let num_re = self.g_gap - self.k * w2;
        let num_im = omega * self.g_dv;
        let den_re = self.g_gap - w2;
        let den_im = omega * (self.g_dv - self.g_v);
        ((num_re * num_re + num_im * num_im) / (den_re * den_re + den_im * den_im)).sqrt()
    }
}

fn command(law: &Law, v: f64, gap: f64, dv: f64, ap: f64) -> f64 {
    law.acceleration(&Situation {
        v,
        gap,
        predecessor: Motion { v: v + dv, a: ap },
        leader: None,
        gap_behind: None,
    })
}

/// The equilibrium gap of `law` at `speed`: the root of `g(v, gap, 0)` by
/// bisection, or None where the law has none below 10 km.
pub fn equilibrium_gap(law: &Law, speed: f64) -> Option<f64> {
    let g = |gap: f64| command(law, speed, gap, 0.0, 0.0);
    let (mut low, mut high) = (1e-3, 1e4);
    if g(low) > 0.0 || g(high) < 0.0 {
        return None;
    }
    for _ in 0..200 {
        let mid = 0.5 * (low + high);
        if g(mid) < 0.0 {
            low = mid;
        } else {
            high = mid;
        }
    }
    Some(0.5 * (low + high))
}

/// The partial derivatives of `law` at its equilibrium at `speed`, by central
/// differences. Leader and follower information is absent (a homogeneous
/// predecessor-following flow: CS is Eq. 9 without the leader terms, BS is
/// Eq. 27 with `lambda = 0`).
pub fn partials(law: &Law, speed: f64) -> Option<Partials> {
    let gap = equilibrium_gap(law, speed)?;
    let h = 1e-5;
    let diff = |f: &dyn Fn(f64) -> f64| (f(h) - f(-h)) / (2.0 * h);
    Some(Partials {
        speed,
        gap,
        g_v: diff(&|d| command(law, speed + d, gap, 0.0, 0.0)),
        g_gap: diff(&|d| command(law, speed, gap + d, 0.0, 0.0)),
        g_dv: diff(&|d| command(law, speed, gap, d, 0.0)),
        k: diff(&|d| command(law, speed, gap, 0.0, d)),
    })
}

/// The laws the check covers, with the parameters of `laws` and the role
/// that sets them.
pub fn checked_laws(laws: &Laws) -> Vec<(&'static str, Law)> {
    vec![
        ("IDM", laws.law(LawKind::IDM, Role::HV)),
        ("CS", laws.law(LawKind::CS, Role::PV)),
        ("CTG (leader, h = 1.1 s)", laws.law(LawKind::CTG, Role::LV1)),
        (
            "CTG (follower, h = 0.6 s)",
            laws.law(LawKind::CTG, Role::PV),
        ),
        ("VTG1", laws.law(LawKind::VTG1, Role::PV)),
        ("VTG2", laws.law(LawKind::VTG2, Role::PV)),
        ("BS", laws.law(LawKind::BS, Role::PV)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vtg1_gives_table_4_at_every_speed() {
        // g_v = -k_e c1 = -0.06, g_x = 0.1, g_dv = k_e mu + k_v = 0.99, k = 0.7:
        // 0.0036 + 0.1188 - 0.06 = 0.0624.
        let law = Laws::default().law(LawKind::VTG1, Role::PV);
        for speed in [0.0, 5.0, 15.0, 30.0] {
            let p = partials(&law, speed).unwrap();
            assert!((p.g_v + 0.06).abs() < 1e-8, "{p:?}");
            assert!((p.g_gap - 0.1).abs() < 1e-8);
            assert!((p.g_dv - 0.99).abs() < 1e-8);
            assert!((p.k - 0.7).abs() < 1e-8);
            assert!((p.criterion() - 0.0624).abs() < 1e-7, "{}", p.criterion());
            assert!((p.gap - (0.6 * speed + 2.0)).abs() < 1e-8);
            assert!(p.is_string_stable());
        }
    }

    #[test]
    fn vtg2_depends_on_speed_as_its_exponential_spacing() {
        // g_v = -k_e d/(2m) exp(v/2m), g_x = 0.1, g_dv = 0.98, k = 0.7.
        let law = Laws::default().law(LawKind::VTG2, Role::PV);
        for speed in [0.0, 10.0, 20.0] {
            let g_v: f64 = -0.1 * 7.0 / (2.0 * 8.83) * (speed / (2.0f64 * 8.83)).exp();
            let by_hand = g_v * g_v - 2.0 * g_v * 0.98 - 2.0 * 0.3 * 0.1;
            let p = partials(&law, speed).unwrap();
            assert!(
                (p.criterion() - by_hand).abs() < 1e-7,
                "{} vs {by_hand}",
                p.criterion()
            );
        }
        // At rest: g_v = -0.0396376, criterion 0.0192608...: still stable.
        let p = partials(&law, 0.0).unwrap();
        assert!((p.criterion() - 0.019_261).abs() < 1e-5);
    }

    #[test]
    fn ctg_by_hand_and_transfer_function_limits() {
        // Follower h = 0.6: 0.0036 + 2*0.06*0.98 - 0.06 = 0.0612.
        let p = partials(&Laws::default().law(LawKind::CTG, Role::PV), 20.0).unwrap();
        assert!((p.criterion() - 0.0612).abs() < 1e-7);
        // |G(0)| = 1 (a constant speed change passes unchanged), and
        // |G(inf)| -> k.
        assert!((p.transfer_magnitude(0.0) - 1.0).abs() < 1e-12);
        assert!((p.transfer_magnitude(1e4) - 0.7).abs() < 1e-6);
        // Stable: no frequency amplifies.
        assert!((1..200).all(|i| p.transfer_magnitude(i as f64 * 0.01) <= 1.0 + 1e-12));
    }

    #[test]
    fn idm_equilibrium_and_cs_weak_stability() {
        // IDM at 20 m/s: gap = (2 + 30)/sqrt(1 - (20/33.3)^4).
        let p = partials(&Laws::default().law(LawKind::IDM, Role::HV), 20.0).unwrap();
        let gap = 32.0 / (1.0 - (20.0f64 / 33.3).powi(4)).sqrt();
        assert!((p.gap - gap).abs() < 1e-8);
        assert_eq!(p.k, 0.0);
        // CS without its leader: g_v = 0, k = 1 -> criterion 0 (weak stability).
        let p = partials(&Laws::default().law(LawKind::CS, Role::PV), 20.0).unwrap();
        assert!((p.gap - 2.0).abs() < 1e-8);
        assert!(p.criterion().abs() < 1e-8);
        assert!((p.k - 1.0).abs() < 1e-8);
    }
}
