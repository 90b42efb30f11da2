//! The platoon nodes on Zenoh: vehicle, clock, recorder and worker.
//!
//! Every node of a run shares the same key expressions
//! (`platoon_messages::topics`), codec and session set-up ([`bus`]). The
//! clock is an async loop; the vehicle and the recorder are I/O-free state
//! machines that their subscription callbacks drive (a step is microseconds
//! of work, less than a hand-over to a task would cost). The lockstep:
//!
//! 1. The clock serves the run's spec (scenario and roster) on a queryable,
//!    so a node started anywhere fetches it by run id alone.
//! 2. Handshake: the clock repeats `Control::Hello` until every vehicle has
//!    answered with its step-0 state and a `Ready` (it holds the step-0
//!    states it reads: every link it depends on is live), and the recorder
//!    likewise. Declarations propagate asynchronously in Zenoh; this proves
//!    they have arrived before anything depends on them.
//! 3. `Control::Start`, then tick k for k = 0..K-1: every vehicle, once it
//!    holds the step-k states it reads, steps its law (the same
//!    [`platoon_model::step::StepRule::step`] the inline engine runs) and
//!    publishes its step-(k+1) state; the clock sends tick k+1 only when all N
//!    step-(k+1) states are in.
//! 4. `Control::Stop` (or `Control::Error`): every node exits.
//!
//! Nodes announce themselves with liveliness tokens; the clock treats a
//! token that disappears mid-run as a node that died.

#![warn(missing_docs)]

pub mod bus;
pub mod clock;
pub mod host;
mod neighbours;
pub mod playback;
pub mod recorder;
pub mod spec;
mod vehicle;
pub mod worker;

/// How a node's run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ended {
    /// The clock stopped the run after the last step.
    Stopped,
    /// The run was aborted; the text says why.
    Aborted(String),
}

/// Node names as they appear in liveliness tokens and `Ready` messages.
pub(crate) fn vehicle_node(id: u32) -> String {
    format!("vehicle/{id}")
}

/// The recorder's node name.
pub(crate) const RECORDER_NODE: &str = "recorder";

/// The malformed messages a node ignored, by kind (the topic's last part:
/// `state`, `clock`, `control`, `ready`). Each kind is logged at its 1st,
/// 2nd, 4th, 8th, ... message, so a flood costs a few lines, not one per
/// message; the total goes into the node's report.
#[derive(Debug, Default)]
pub(crate) struct Malformed {
    counts: std::collections::BTreeMap<String, u64>,
}

impl Malformed {
    /// Notes one malformed message of `key` for `node`.
    pub(crate) fn note(&mut self, node: &str, key: &str, what: &dyn std::fmt::Display) {
        let kind = key.rsplit('/').next().unwrap_or(key);
        let count = self.counts.entry(kind.to_string()).or_insert(0);
        *count += 1;
        if count.is_power_of_two() {
            tracing::warn!("{node} ignored malformed {kind} messages ({count} so far): {what}");
        }
    }

    /// Every malformed message noted.
    pub(crate) fn total(&self) -> u64 {
        self.counts.values().sum()
    }
}
