//! Zenoh key expressions of a run. `<run>` is in every key, so two runs on
//! one Zenoh network never see each other's messages.

/// The prefix every key of a run starts with: `platoon/<run>`.
pub fn run_prefix(run: &str) -> String {
    format!("platoon/{run}")
}

/// Everything of a run, for a recorder: `platoon/<run>/**`.
pub fn run_all(run: &str) -> String {
    format!("platoon/{run}/**")
}

/// Clock ticks: `platoon/<run>/clock`.
pub fn clock(run: &str) -> String {
    format!("platoon/{run}/clock")
}

/// One vehicle's states: `platoon/<run>/vehicle/<id>/state`.
pub fn vehicle_state(run: &str, id: u32) -> String {
    format!("platoon/{run}/vehicle/{id}/state")
}

/// What an external vehicle's law would see: `platoon/<run>/vehicle/<id>/observation`.
pub fn observation(run: &str, id: u32) -> String {
    format!("platoon/{run}/vehicle/{id}/observation")
}

/// An external controller's commands: `platoon/<run>/vehicle/<id>/command`.
pub fn command(run: &str, id: u32) -> String {
    format!("platoon/{run}/vehicle/{id}/command")
}

/// All vehicles' states: `platoon/<run>/vehicle/*/state`.
pub fn all_vehicle_states(run: &str) -> String {
    format!("platoon/{run}/vehicle/*/state")
}

/// The roster, for late joiners and tools: `platoon/<run>/roster`.
pub fn roster(run: &str) -> String {
    format!("platoon/{run}/roster")
}

/// The roster as JSON, for clients in any language: `platoon/<run>/roster/json`.
pub fn roster_json(run: &str) -> String {
    format!("platoon/{run}/roster/json")
}

/// Run control: `platoon/<run>/control`.
pub fn control(run: &str) -> String {
    format!("platoon/{run}/control")
}

/// Handshake answers: `platoon/<run>/ready`.
pub fn ready(run: &str) -> String {
    format!("platoon/{run}/ready")
}

/// Liveliness tokens of all nodes of a run: `platoon/<run>/alive/**`.
pub fn alive_all(run: &str) -> String {
    format!("platoon/{run}/alive/**")
}

/// Liveliness token of a node: `platoon/<run>/alive/<node>`.
pub fn alive(run: &str, node: &str) -> String {
    format!("platoon/{run}/alive/{node}")
}

/// What a key of a run is: the one parser of the keys above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic<'a> {
    /// `vehicle/<id>/state`.
    State(u32),
    /// `vehicle/<id>/observation`.
    Observation(u32),
    /// `vehicle/<id>/command`.
    Command(u32),
    /// `clock`.
    Clock,
    /// `control`.
    Control,
    /// `ready`.
    Ready,
    /// `roster`, and `roster/json`.
    Roster,
    /// `alive/<node>`, with the node's name.
    Alive(&'a str),
}

/// What `key` is among run `run`'s keys, if it is one.
pub fn parse<'a>(run: &str, key: &'a str) -> Option<Topic<'a>> {
    let rest = key
        .strip_prefix("platoon/")?
        .strip_prefix(run)?
        .strip_prefix('/')?;
    if let Some(vehicle) = rest.strip_prefix("vehicle/") {
        let (id, what) = vehicle.split_once('/')?;
        let id = id.parse().ok()?;
        return match what {
            "state" => Some(Topic::State(id)),
            "observation" => Some(Topic::Observation(id)),
            "command" => Some(Topic::Command(id)),
            _ => None,
        };
    }
    match rest {
        "clock" => Some(Topic::Clock),
        "control" => Some(Topic::Control),
        "ready" => Some(Topic::Ready),
        "roster" | "roster/json" => Some(Topic::Roster),
        _ => rest.strip_prefix("alive/").map(Topic::Alive),
    }
}

/// The vehicle id in a state key, if `key` is one of `run`'s state keys.
pub fn vehicle_of_state_key(run: &str, key: &str) -> Option<u32> {
    match parse(run, key)? {
        Topic::State(id) => Some(id),
        _ => None,
    }
}

/// The longest run id.
pub const MAX_RUN_ID_LEN: usize = 100;

/// True when `run` can be used inside a key expression (no wildcards,
/// separators or empty chunks).
pub fn is_valid_run_id(run: &str) -> bool {
    // It also names the default recording: no path separators, no hidden or
    // `..` names, a length any file system takes.
    !run.is_empty()
        && run.len() <= MAX_RUN_ID_LEN
        && !run.starts_with('.')
        && run
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_the_run_id() {
        assert_eq!(vehicle_state("r1", 42), "platoon/r1/vehicle/42/state");
        assert_eq!(clock("r1"), "platoon/r1/clock");
        assert_eq!(roster("r1"), "platoon/r1/roster");
        assert_eq!(control("r1"), "platoon/r1/control");
        assert_eq!(run_all("r1"), "platoon/r1/**");
        assert_eq!(
            vehicle_of_state_key("r1", "platoon/r1/vehicle/42/state"),
            Some(42)
        );
        assert_eq!(
            vehicle_of_state_key("r2", "platoon/r1/vehicle/42/state"),
            None
        );
        assert_eq!(
            vehicle_of_state_key("r1", "platoon/r1/vehicle/x/state"),
            None
        );
        assert_eq!(
            vehicle_of_state_key("r1", "platoon/r1/vehicle/4xstate"),
            None
        );
        assert_eq!(observation("r1", 4), "platoon/r1/vehicle/4/observation");
        assert_eq!(parse("r1", &command("r1", 4)), Some(Topic::Command(4)));
        assert_eq!(
            parse("r1", &observation("r1", 4)),
            Some(Topic::Observation(4))
        );
        assert_eq!(parse("r1", &clock("r1")), Some(Topic::Clock));
        assert_eq!(parse("r1", &control("r1")), Some(Topic::Control));
        assert_eq!(parse("r1", &ready("r1")), Some(Topic::Ready));
        assert_eq!(parse("r1", &roster_json("r1")), Some(Topic::Roster));
        assert_eq!(
            parse("r1", &alive("r1", "vehicle/3")),
            Some(Topic::Alive("vehicle/3"))
        );
        assert_eq!(parse("r1", &clock("r12")), None);
        assert_eq!(parse("r1", "platoon/r1/vehicle/4/speed"), None);
        assert!(is_valid_run_id("ring-20261212.1"));
        assert!(!is_valid_run_id("a/b"));
        assert!(!is_valid_run_id("*"));
        assert!(!is_valid_run_id(""));
    }
}
