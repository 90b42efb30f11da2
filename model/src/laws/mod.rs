//! The car-following laws (docs/model.md section 4), one per file behind one trait.
//!
//! A law is a pure function from what the vehicle knows at step k (its
//! [`Situation`]) to its command. Adding a law is adding its file here, its
//! name in [`LawKind`] (a variant, an entry of [`LawKind::ALL`] and an arm of
//! [`LawKind::name`]), its variant in [`Law`] (an arm of [`Law::kind`] and
//! one of the dispatch), its table in [`Laws`] and its keys in
//! [`crate::keys`]; its strategies are then names in
//! [`crate::strategy::STRATEGIES`].

mod bs;
mod cs;
mod ctg;
mod idm;
mod vtg1;
mod vtg2;

pub use bs::Bs;
pub use cs::Cs;
pub use ctg::{Ctg, CtgTable};
pub use idm::Idm;
pub use vtg1::Vtg1;
pub use vtg2::Vtg2;

use serde::{Deserialize, Serialize};

use platoon_messages::Observation;

use crate::composition::Role;
use crate::Kinematics;

/// Standstill gap `d0` common to the CAV laws (m).
pub const STANDSTILL_GAP: f64 = 2.0;

/// Speed and acceleration of another vehicle as the law sees them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Speed (m/s).
    pub v: f64,
    /// Latest realised acceleration (m/s²).
    pub a: f64,
}

/// What the platoon leader contributes to a follower's law (LPF topology).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderView {
    /// The leader's speed and latest realised acceleration.
    pub motion: Motion,
    /// `distance_ahead(lead, i)`: from this vehicle's front to the leader's.
    pub distance: f64,
    /// Vehicles from the leader back to this one (its first follower has 1).
    pub places: u32,
}

/// Everything a vehicle knows at step k when it computes its command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Situation {
    /// Own speed `v`.
    pub v: f64,
    /// Own gap `D_i` to the predecessor.
    pub gap: f64,
    /// The predecessor's speed `vp` and acceleration `ap`.
    pub predecessor: Motion,
    /// The platoon leader, where the topology provides it.
    pub leader: Option<LeaderView>,
    /// The gap behind `Df`, where the topology provides it (BS only).
    pub gap_behind: Option<f64>,
}

impl Situation {
    /// The observation an external controller receives for vehicle `id` at
    /// `step` (time `t`, own state `own`): this situation, field by field.
    pub fn observation(&self, id: u32, step: u64, t: f64, own: Kinematics) -> Observation {
        let leader = self.leader.unwrap_or(LeaderView {
            motion: Motion::default(),
            distance: 0.0,
            places: 0,
        });
        Observation {
            id,
            step,
            t,
            x: own.x,
            v: own.v,
            a: own.a,
            gap: self.gap,
            predecessor_v: self.predecessor.v,
            predecessor_a: self.predecessor.a,
            has_leader: self.leader.is_some(),
            leader_v: leader.motion.v,
            leader_a: leader.motion.a,
            leader_distance: leader.distance,
            leader_places: leader.places,
            has_gap_behind: self.gap_behind.is_some(),
            gap_behind: self.gap_behind.unwrap_or(0.0),
        }
    }

    /// The situation an observation carries (what a controller in Rust
    /// hands to a built-in law).
    pub fn from_observation(observation: &Observation) -> Situation {
        let o = observation;
        Situation {
            v: o.v,
            gap: o.gap,
            predecessor: Motion {
                v: o.predecessor_v,
                a: o.predecessor_a,
            },
            leader: o.has_leader.then_some(LeaderView {
                motion: Motion {
                    v: o.leader_v,
                    a: o.leader_a,
                },
                distance: o.leader_distance,
                places: o.leader_places,
            }),
            gap_behind: o.has_gap_behind.then_some(o.gap_behind),
        }
    }
}

/// A car-following law: the command of a vehicle in a situation.
pub trait CarFollowing {
    /// The commanded acceleration (m/s², before clamping).
    fn acceleration(&self, situation: &Situation) -> f64;
}

/// The name of a law, as it appears in strategies and rosters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LawKind {
    /// Intelligent Driver Model (human drivers).
    IDM,
    /// Constant spacing (Eqs. 7-9).
    CS,
    /// Constant time gap (Eqs. 10-12).
    CTG,
    /// Variable time gap with relative speed (Eqs. 13-17).
    VTG1,
    /// Variable time gap from own speed (Eqs. 18-21).
    VTG2,
    /// Balanced spacing, BDBM (Eqs. 27-29).
    BS,
}

impl LawKind {
    /// Every law.
    pub const ALL: [LawKind; 6] = [
        LawKind::IDM,
        LawKind::CS,
        LawKind::CTG,
        LawKind::VTG1,
        LawKind::VTG2,
        LawKind::BS,
    ];

    /// The law named `name` (as [`name`](Self::name) gives it).
    pub fn parse(name: &str) -> Option<LawKind> {
        LawKind::ALL.into_iter().find(|kind| kind.name() == name)
    }

    /// The name used in strategy names (`VTG1` in `VTG1-CS`).
    pub fn name(self) -> &'static str {
        match self {
            LawKind::IDM => "IDM",
            LawKind::CS => "CS",
            LawKind::CTG => "CTG",
            LawKind::VTG1 => "VTG1",
            LawKind::VTG2 => "VTG2",
            LawKind::BS => "BS",
        }
    }

    /// Its table in a launch file: `ctg` for CTG.
    pub fn table(self) -> &'static str {
        match self {
            LawKind::IDM => "idm",
            LawKind::CS => "cs",
            LawKind::CTG => "ctg",
            LawKind::VTG1 => "vtg1",
            LawKind::VTG2 => "vtg2",
            LawKind::BS => "bs",
        }
    }

    /// Whether the law can use the platoon leader's state.
    pub fn uses_leader(self) -> bool {
        self == LawKind::CS
    }

    /// Whether the law can use the gap behind the vehicle.
    pub fn uses_gap_behind(self) -> bool {
        self == LawKind::BS
    }
}

impl std::fmt::Display for LawKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One law with its parameters: the registry of laws. Serialised with the
/// law's name as its tag (`{"CTG": {"time_gap": 0.6, ...}}`), as rosters
/// record it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Law {
    /// See [`Idm`].
    #[serde(rename = "IDM")]
    Idm(Idm),
    /// See [`Cs`].
    #[serde(rename = "CS")]
    Cs(Cs),
    /// See [`Ctg`].
    #[serde(rename = "CTG")]
    Ctg(Ctg),
    /// See [`Vtg1`].
    #[serde(rename = "VTG1")]
    Vtg1(Vtg1),
    /// See [`Vtg2`].
    #[serde(rename = "VTG2")]
    Vtg2(Vtg2),
    /// See [`Bs`].
    #[serde(rename = "BS")]
    Bs(Bs),
}

impl Law {
    /// The law's name.
    pub fn kind(&self) -> LawKind {
        match self {
            Law::Idm(_) => LawKind::IDM,
            Law::Cs(_) => LawKind::CS,
            Law::Ctg(_) => LawKind::CTG,
            Law::Vtg1(_) => LawKind::VTG1,
            Law::Vtg2(_) => LawKind::VTG2,
            Law::Bs(_) => LawKind::BS,
        }
    }
}

/// Every law's parameters: the launch file's law tables (`[idm]`, `[cs]`,
/// `[ctg]`, `[vtg1]`, `[vtg2]`, `[bs]`), the paper's values by default
/// (docs/model.md section 4, Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Laws {
    /// The human drivers' IDM.
    pub idm: Idm,
    /// CS.
    pub cs: Cs,
    /// CTG, with its leaders' and followers' time gaps.
    pub ctg: CtgTable,
    /// VTG1.
    pub vtg1: Vtg1,
    /// VTG2.
    pub vtg2: Vtg2,
    /// BS.
    pub bs: Bs,
}

impl Laws {
    /// The law `kind` for a vehicle of `role` (CTG's time gap depends on
    /// the role: leaders keep the longer one).
    pub fn law(&self, kind: LawKind, role: Role) -> Law {
        match kind {
            LawKind::IDM => Law::Idm(self.idm),
            LawKind::CS => Law::Cs(self.cs),
            LawKind::CTG => Law::Ctg(self.ctg.for_role(role)),
            LawKind::VTG1 => Law::Vtg1(self.vtg1),
            LawKind::VTG2 => Law::Vtg2(self.vtg2),
            LawKind::BS => Law::Bs(self.bs),
        }
    }
}

impl CarFollowing for Law {
    // Always: the engine's loop calls it for every vehicle and step, and
    // left to itself the compiler stopped inlining it once the laws took
    // their parameters from the launch file (CS strategies ran 25 % slower).
    #[inline(always)]
    fn acceleration(&self, situation: &Situation) -> f64 {
        match self {
            Law::Idm(law) => law.acceleration(situation),
            Law::Cs(law) => law.acceleration(situation),
            Law::Ctg(law) => law.acceleration(situation),
            Law::Vtg1(law) => law.acceleration(situation),
            Law::Vtg2(law) => law.acceleration(situation),
            Law::Bs(law) => law.acceleration(situation),
        }
    }
}

#[cfg(test)]
pub(crate) fn follow(v: f64, gap: f64, vp: f64, ap: f64) -> Situation {
    Situation {
        v,
        gap,
        predecessor: Motion { v: vp, a: ap },
        leader: None,
        gap_behind: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_observation_carries_the_situation_field_by_field() {
        let own = Kinematics {
            x: 30.0,
            v: 8.0,
            a: 0.5,
        };
        let full = Situation {
            v: 8.0,
            gap: 12.5,
            predecessor: Motion { v: 9.0, a: -0.25 },
            leader: Some(LeaderView {
                motion: Motion { v: 10.0, a: 0.125 },
                distance: 41.0,
                places: 3,
            }),
            gap_behind: Some(7.5),
        };
        let o = full.observation(4, 17, 1.7, own);
        assert_eq!(
            (o.id, o.step, o.t, o.x, o.v, o.a),
            (4, 17, 1.7, 30.0, 8.0, 0.5)
        );
        assert_eq!(
            (o.gap, o.predecessor_v, o.predecessor_a),
            (12.5, 9.0, -0.25)
        );
        assert!(o.has_leader && o.has_gap_behind);
        assert_eq!(
            (
                o.leader_v,
                o.leader_a,
                o.leader_distance,
                o.leader_places,
                o.gap_behind
            ),
            (10.0, 0.125, 41.0, 3, 7.5)
        );
        assert_eq!(Situation::from_observation(&o), full);
        // What the topology does not offer is flagged absent and zero.
        let bare = Situation {
            leader: None,
            gap_behind: None,
            ..full
        };
        let o = bare.observation(4, 17, 1.7, own);
        assert!(!o.has_leader && !o.has_gap_behind);
        assert_eq!(
            (o.leader_v, o.leader_distance, o.leader_places, o.gap_behind),
            (0.0, 0.0, 0, 0.0)
        );
        assert_eq!(Situation::from_observation(&o), bare);
    }
}
