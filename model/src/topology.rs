//! Communication topologies: which vehicles' states a CAV receives.
//!
//! The topology says what information is on offer; a law takes what it can
//! use of it (CS uses the leader, BS the gap behind). A law that lacks what
//! it would use degrades in one defined way: CS without the leader is Eq. (9)
//! with `q3 = q4 = 0`, BS without the gap behind is Eq. (27) with
//! `lambda = 0`. Human drivers always read only their predecessor.

use serde::{Deserialize, Serialize};

/// A communication topology (`[topology] kind = ...`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Topology {
    /// The paper's (docs/model.md section 5): CS followers read their leader
    /// (LPF); BS reads its own follower in BS-BS and, as a BS-CS leader,
    /// the gap behind its platoon's tail (the "extended vehicle").
    #[default]
    Paper,
    /// Predecessor only.
    Pf,
    /// Predecessor and platoon leader.
    Plf,
    /// Predecessor and own follower (bidirectional).
    Bd,
    /// Predecessor, platoon leader and own follower.
    Bdl,
}

/// Where the gap behind a BS vehicle is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Behind {
    /// Behind the vehicle itself: `Df = D_{i+1}`.
    Own,
    /// Behind its platoon's tail (BS-CS, paper Fig. 7).
    PlatoonTail,
}

impl Topology {
    /// Every topology.
    pub const ALL: [Topology; 5] = [
        Topology::Paper,
        Topology::Pf,
        Topology::Plf,
        Topology::Bd,
        Topology::Bdl,
    ];

    /// Its name in launch files.
    pub fn name(self) -> &'static str {
        match self {
            Topology::Paper => "paper",
            Topology::Pf => "pf",
            Topology::Plf => "plf",
            Topology::Bd => "bd",
            Topology::Bdl => "bdl",
        }
    }

    /// The topology named `name`.
    pub fn parse(name: &str) -> Option<Topology> {
        Topology::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Whether a follower receives its platoon leader's state.
    pub fn offers_leader(self) -> bool {
        matches!(self, Topology::Paper | Topology::Plf | Topology::Bdl)
    }

    /// Where a BS vehicle measures the gap behind, if anywhere.
    /// `extended` is true for a BS leader whose followers run CS (BS-CS).
    pub fn gap_behind(self, extended: bool) -> Option<Behind> {
        match self {
            Topology::Paper if extended => Some(Behind::PlatoonTail),
            Topology::Paper | Topology::Bd | Topology::Bdl => Some(Behind::Own),
            Topology::Pf | Topology::Plf => None,
        }
    }
}

impl std::fmt::Display for Topology {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
