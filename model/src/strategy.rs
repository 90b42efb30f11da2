//! The ten LV-PV spacing strategy combinations of the paper (Table 6).

use serde::{Deserialize, Serialize};

use crate::laws::LawKind;

/// A strategy: the law of the platoon leaders and the law of the followers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Strategy {
    /// The law of platoon leaders (LV1, LV2).
    pub leader: LawKind,
    /// The law of platoon followers (PV).
    pub follower: LawKind,
}

/// The ten strategies, in the paper's order.
pub const STRATEGIES: [&str; 10] = [
    "CTG-CTG",
    "VTG1-VTG1",
    "VTG2-VTG2",
    "BS-BS",
    "CTG-CS",
    "VTG1-CTG",
    "VTG1-CS",
    "VTG2-CTG",
    "VTG2-CS",
    "BS-CS",
];

impl Strategy {
    /// The strategy named `name` (one of [`STRATEGIES`]).
    pub fn parse(name: &str) -> Option<Strategy> {
        if !STRATEGIES.contains(&name) {
            return None;
        }
        let (leader, follower) = name.split_once('-')?;
        Some(Strategy {
            leader: LawKind::parse(leader)?,
            follower: LawKind::parse(follower)?,
        })
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.leader, self.follower)
    }
}

impl TryFrom<String> for Strategy {
    type Error = String;
    fn try_from(name: String) -> Result<Self, String> {
        Strategy::parse(&name).ok_or_else(|| {
            format!(
                "unknown strategy {name:?}; expected one of {}",
                STRATEGIES.join(", ")
            )
        })
    }
}

impl From<Strategy> for String {
    fn from(strategy: Strategy) -> String {
        strategy.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ten_strategies_parse_and_print_back() {
        assert!(STRATEGIES
            .iter()
            .all(|name| Strategy::parse(name).is_some()));
        for name in STRATEGIES {
            assert_eq!(Strategy::parse(name).unwrap().to_string(), name);
        }
        let s = Strategy::parse("VTG1-CS").unwrap();
        assert_eq!((s.leader, s.follower), (LawKind::VTG1, LawKind::CS));
        // CS never leads, and combinations outside Table 6 are not strategies.
        assert_eq!(Strategy::parse("CS-CS"), None);
        assert_eq!(Strategy::parse("CTG-VTG1"), None);
        assert_eq!(Strategy::parse("vtg1-cs"), None);
    }
}
