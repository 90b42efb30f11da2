//! The platoon nodes on Zenoh: vehicles (on a [`host`]), clock, recorder
//! and worker.
//!
//! Every node of a run shares the same key expressions
//! (`platoon_messages::topics`), codec and session set-up ([`bus`]). The
//! clock is an async loop; a host (the vehicles of one session) and the
//! recorder are I/O-free state machines that their subscription callbacks
//! drive (a step is microseconds of work, less than a hand-over to a task
//! would cost). The lockstep:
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
//! Nodes announce themselves with liveliness tokens, named by
//! [`lifecycle::NodeName`]; the clock treats a token that disappears mid-run
//! as a node that died, and every participant decides that the run is over
//! by one rule ([`lifecycle`]).

#![warn(missing_docs)]

pub mod bus;
pub mod clock;
pub mod controller;
pub mod host;
pub mod lifecycle;
mod neighbours;
pub mod observer;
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

/// A clock's identity on the bus: its session's Zenoh id, which it attaches
/// (16 bytes) to every tick and control message it publishes.
pub type ClockId = [u8; 16];

/// The identity a message's attachment carries, if it is one.
pub(crate) fn clock_id(attachment: Option<&[u8]>) -> Option<ClockId> {
    attachment?.try_into().ok()
}

/// The clock a node follows: the one of the first Hello it heard (for a
/// recorder, which may join a run under way, or tick). From then on ticks and control
/// from any other clock are foreign (a second run under the same id, a
/// program that publishes on the run's keys) and the node ignores them.
/// Until then a node takes a Stop or an Error from anyone: a run may fail
/// before its nodes meet the clock.
#[derive(Debug, Default)]
pub(crate) struct Follow {
    clock: Option<ClockId>,
}

impl Follow {
    /// Whether to act on a tick or control message from `from`; one that
    /// `binds` (a Hello or a tick) makes a node that follows no clock yet
    /// follow its clock.
    pub(crate) fn admits(&mut self, binds: bool, from: Option<ClockId>) -> bool {
        match (self.clock, from) {
            (Some(clock), from) => from == Some(clock),
            (None, Some(from)) if binds => {
                self.clock = Some(from);
                true
            }
            (None, _) => !binds,
        }
    }

    /// The clock followed, to attach to the errors the node reports.
    pub(crate) fn clock(&self) -> Option<ClockId> {
        self.clock
    }
}

/// The presence of vehicles `ids` (ascending): a liveliness token for each
/// run of consecutive ids ([`lifecycle::NodeName::presence`]).
pub(crate) async fn declare_presence(
    session: &zenoh::Session,
    run: &str,
    ids: &[u32],
) -> anyhow::Result<Vec<zenoh::liveliness::LivelinessToken>> {
    let mut tokens = Vec::new();
    for node in lifecycle::NodeName::presence(ids) {
        let token = session
            .liveliness()
            .declare_token(node.key(run))
            .await
            .map_err(bus::zerr)?;
        tokens.push(token);
    }
    Ok(tokens)
}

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
