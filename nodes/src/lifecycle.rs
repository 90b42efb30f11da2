//! A run's life as its participants see it: what its nodes are called, and
//! when the run is over.
//!
//! # When a run is over
//!
//! For every participant (a host of vehicles, the recorder, an observer, a
//! controller, a playback) a run is over at the first of three pieces of
//! news from its clock: **Stop**, **Error**, or the clock's liveliness token
//! going. They and the last step's data take different routes and arrive in
//! any order: the token's end can overtake Stop and the last observation,
//! and Stop can overtake the last states. So from the first piece of news a
//! participant waits at most [`GRACE`] (a tenth of it when that news is an
//! Error: no last step is coming then, only what was in flight) for what
//! it still expects:
//!
//! - one that wants only the verdict ([`Wants::Verdict`]: hosts,
//!   controllers, playback) decides at Stop or Error; after the token's end
//!   alone it waits out the grace for them, since its own part of the last
//!   step says nothing of the others' (the clock may still fail the step);
//! - one that wants the data too ([`Wants::LastStep`]: the recorder,
//!   observers) decides once every state of the last step is in.
//!
//! Then the verdict is Stop or Error, whichever came first; without either,
//! a clock gone once the last step was in ended a complete run, and one
//! gone before aborted it. A participant's own failure (a publication that
//! failed, a forged state) ends the run for it at once, unless the clock's
//! verdict came first. The clock waits longer than [`GRACE`] for the
//! recorder and observers to leave (its farewell), since it may be what
//! routes their last states.

use std::fmt;
use std::ops::RangeInclusive;
use std::str::FromStr;
use std::time::Duration;

use platoon_messages::topics;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::Ended;

/// How long a participant waits, from the first news of the end, for what
/// it still expects of the last step.
pub const GRACE: Duration = Duration::from_secs(2);

/// The grace after an Error: only what was in flight is still coming.
const ERROR_GRACE: Duration = Duration::from_millis(GRACE.as_millis() as u64 / 10);

/// Why a participant that heard nothing of the end stopped listening.
pub const SESSION_CLOSED: &str = "the session closed";

/// What a participant waits for before it decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wants {
    /// Only the verdict: hosts, controllers, playback.
    Verdict,
    /// The verdict and every state of the last step: the recorder, observers.
    LastStep,
}

/// News of the end, from the run's clock (after [`crate::Follow`]) or the
/// participant itself.
#[derive(Debug, Clone, PartialEq)]
pub enum News {
    /// The clock's Stop.
    Stop,
    /// The clock's Error, with its message.
    Error(String),
    /// The clock's liveliness token went.
    ClockLeft,
    /// What the participant expects of the last step is in.
    AllIn,
    /// The participant itself failed, and why.
    Failed(String),
}

/// How a run ended for a participant.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Stop, or the clock gone once the last step was in; whether it was.
    Complete {
        /// Every state the participant expects of the last step is in.
        all_in: bool,
    },
    /// The clock's Error.
    Error(String),
    /// The clock went before the last step was in, and neither Stop nor
    /// Error came within the grace.
    ClockLeft,
    /// The participant's own failure.
    Failed(String),
}

impl Verdict {
    /// As a node reports it: a clock that left is named with the step the
    /// participant reached, when it knows one.
    pub fn ended(self, reached: Option<u64>) -> Ended {
        match self {
            Verdict::Complete { .. } => Ended::Stopped,
            Verdict::Error(why) | Verdict::Failed(why) => Ended::Aborted(why),
            Verdict::ClockLeft => Ended::Aborted(match reached {
                Some(step) => format!("the clock left the run at step {step}"),
                None => "the clock left the run".into(),
            }),
        }
    }
}

/// The news of the end one participant has heard, and when its grace ends.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    wants: Wants,
    /// The first Stop (`Ok`) or Error (`Err`).
    control: Option<Result<(), String>>,
    clock_left: bool,
    all_in: bool,
    failed: Option<String>,
    /// Set by the first of Stop, Error and the clock leaving.
    deadline: Option<Instant>,
}

impl RunEnd {
    /// Nothing heard yet, by a participant that waits for `wants`.
    pub fn new(wants: Wants) -> RunEnd {
        RunEnd {
            wants,
            control: None,
            clock_left: false,
            all_in: false,
            failed: None,
            deadline: None,
        }
    }

    /// Takes `news` heard at `now`; whether anything changed.
    pub fn note(&mut self, news: News, now: Instant) -> bool {
        let before = self.clone();
        let grace = match news {
            News::Stop => {
                self.control.get_or_insert(Ok(()));
                Some(GRACE)
            }
            News::Error(why) => {
                self.control.get_or_insert(Err(why));
                Some(ERROR_GRACE)
            }
            News::ClockLeft => {
                self.clock_left = true;
                Some(GRACE)
            }
            News::AllIn => {
                self.all_in = true;
                None
            }
            News::Failed(why) => {
                if self.control.is_none() {
                    self.failed.get_or_insert(why);
                }
                None
            }
        };
        if self.deadline.is_none() {
            self.deadline = grace.map(|grace| now + grace);
        }
        *self != before
    }

    /// Whether the end has begun: the clock said so or left, or the
    /// participant failed.
    pub fn begun(&self) -> bool {
        self.deadline.is_some() || self.failed.is_some()
    }

    /// When the grace ends, once the end has begun.
    pub fn deadline(&self) -> Option<Instant> {
        self.deadline
    }

    /// The verdict, once no news can change it or `now` is past the grace.
    pub fn settled(&self, now: Instant) -> Option<Verdict> {
        if let Some(why) = &self.failed {
            return Some(Verdict::Failed(why.clone()));
        }
        let deadline = self.deadline?;
        let certain = match self.wants {
            Wants::Verdict => self.control.is_some(),
            Wants::LastStep => self.all_in,
        };
        (certain || now >= deadline).then(|| self.verdict())
    }

    /// The verdict when no more news can come (the session closed).
    pub fn closed(&self) -> Verdict {
        match (&self.failed, self.deadline) {
            (Some(why), _) => Verdict::Failed(why.clone()),
            (None, Some(_)) => self.verdict(),
            (None, None) => Verdict::Failed(SESSION_CLOSED.into()),
        }
    }

    fn verdict(&self) -> Verdict {
        match &self.control {
            Some(Ok(())) => Verdict::Complete {
                all_in: self.all_in,
            },
            Some(Err(why)) => Verdict::Error(why.clone()),
            None if self.all_in => Verdict::Complete { all_in: true },
            None => Verdict::ClockLeft,
        }
    }
}

/// Notes `news` on a participant's end, from Zenoh's callback threads.
pub fn tell(end: &watch::Sender<RunEnd>, news: News) {
    end.send_if_modified(|end| end.note(news, Instant::now()));
}

/// Waits until the end watched by `news` is settled, or no sender is left.
pub async fn settle(news: &mut watch::Receiver<RunEnd>) -> Verdict {
    loop {
        let (deadline, settled) = {
            let end = news.borrow_and_update();
            (end.deadline(), end.settled(Instant::now()))
        };
        if let Some(verdict) = settled {
            return verdict;
        }
        let changed = match deadline {
            None => news.changed().await,
            Some(at) => match tokio::time::timeout_at(at, news.changed()).await {
                Ok(changed) => changed,
                Err(_) => return news.borrow().settled(at).expect("past the grace"),
            },
        };
        if changed.is_err() {
            return news.borrow().closed();
        }
    }
}

/// A node of a run, as its liveliness token (`platoon/<run>/alive/<node>`)
/// and its `Ready` name it. Parsing takes exactly what display writes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum NodeName {
    /// `clock`.
    Clock,
    /// `recorder`.
    Recorder,
    /// `vehicle/<id>`: one vehicle's token, and every vehicle's `Ready`.
    Vehicle(u32),
    /// `vehicles/<first>-<last>`: a host's run of consecutive vehicles.
    Host(RangeInclusive<u32>),
    /// `controller/<id>`: the controller of an external vehicle.
    Controller(u32),
    /// `observer/<name>`.
    Observer(String),
}

impl fmt::Display for NodeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NodeName::Clock => f.write_str("clock"),
            NodeName::Recorder => f.write_str("recorder"),
            NodeName::Vehicle(id) => write!(f, "vehicle/{id}"),
            NodeName::Host(ids) => write!(f, "vehicles/{}-{}", ids.start(), ids.end()),
            NodeName::Controller(id) => write!(f, "controller/{id}"),
            NodeName::Observer(name) => write!(f, "observer/{name}"),
        }
    }
}

/// A name that no node of a run goes by.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` names no node of a run")]
pub struct UnknownNode(pub String);

impl FromStr for NodeName {
    type Err = UnknownNode;

    fn from_str(text: &str) -> Result<NodeName, UnknownNode> {
        // Ids as display writes them: u32's parser also takes "+3" and "03".
        let id = |t: &str| t.parse::<u32>().ok().filter(|id| id.to_string() == t);
        let node = match text {
            "clock" => Some(NodeName::Clock),
            "recorder" => Some(NodeName::Recorder),
            _ => match text.split_once('/') {
                Some(("vehicle", id_text)) => id(id_text).map(NodeName::Vehicle),
                Some(("vehicles", ids)) => ids
                    .split_once('-')
                    .and_then(|(first, last)| Some(NodeName::Host(id(first)?..=id(last)?))),
                Some(("controller", id_text)) => id(id_text).map(NodeName::Controller),
                Some(("observer", name)) => Some(NodeName::Observer(name.into())),
                _ => None,
            },
        };
        node.ok_or_else(|| UnknownNode(text.into()))
    }
}

impl NodeName {
    /// The node's liveliness token in run `run`.
    pub fn key(&self, run: &str) -> String {
        topics::alive(run, &self.to_string())
    }

    /// The node a liveliness key of run `run` names, if it is one of the
    /// run's keys.
    pub fn of_key(run: &str, key: &str) -> Option<Result<NodeName, UnknownNode>> {
        match topics::parse(run, key)? {
            topics::Topic::Alive(node) => Some(node.parse()),
            _ => None,
        }
    }

    /// As messages name it: `vehicle 2`, `vehicles 0-99`, `observer view`.
    pub fn spoken(&self) -> String {
        self.to_string().replace('/', " ")
    }

    /// Whether it is the presence of one or more vehicles.
    pub fn is_vehicle(&self) -> bool {
        matches!(self, NodeName::Vehicle(_) | NodeName::Host(_))
    }

    /// The tokens of hosted vehicles `ids` (ascending): one per run of
    /// consecutive ids, so a host of N vehicles declares one token, not N
    /// (each token is a resource in Zenoh's routing tables, and their number
    /// slowed every publication).
    pub fn presence(ids: &[u32]) -> Vec<NodeName> {
        let mut runs: Vec<RangeInclusive<u32>> = Vec::new();
        for &id in ids {
            match runs.last_mut() {
                Some(run) if run.end().checked_add(1) == Some(id) => *run = *run.start()..=id,
                _ => runs.push(id..=id),
            }
        }
        runs.into_iter()
            .map(|ids| match ids.start() == ids.end() {
                true => NodeName::Vehicle(*ids.start()),
                false => NodeName::Host(ids),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back_what_they_show() {
        let names = [
            (NodeName::Clock, "clock"),
            (NodeName::Recorder, "recorder"),
            (NodeName::Vehicle(3), "vehicle/3"),
            (NodeName::Host(0..=99), "vehicles/0-99"),
            (NodeName::Controller(7), "controller/7"),
            (NodeName::Observer("view".into()), "observer/view"),
        ];
        for (node, text) in names {
            assert_eq!(node.to_string(), text);
            assert_eq!(text.parse::<NodeName>(), Ok(node));
        }
        assert_eq!(NodeName::Host(0..=99).spoken(), "vehicles 0-99");
        assert_eq!(
            NodeName::Vehicle(2).key("r"),
            platoon_messages::topics::alive("r", "vehicle/2")
        );
        assert_eq!(
            NodeName::of_key("r", "platoon/r/alive/controller/4"),
            Some(Ok(NodeName::Controller(4)))
        );
        assert_eq!(NodeName::of_key("r", "platoon/s/alive/clock"), None);
    }

    #[test]
    fn names_no_node_writes_are_unknown() {
        for text in [
            "vehicleX",
            "vehicle/03",
            "vehicle/+3",
            "vehicle/3/x",
            "vehicles/1",
            "vehicles/a-b",
            "controller/x",
            "controller/",
            "clock/1",
            "",
        ] {
            assert_eq!(
                text.parse::<NodeName>(),
                Err(UnknownNode(text.into())),
                "{text}"
            );
        }
    }

    #[test]
    fn presence_is_one_token_per_run_of_consecutive_ids() {
        use NodeName::{Host, Vehicle};
        assert_eq!(NodeName::presence(&[]), []);
        assert_eq!(NodeName::presence(&[4]), [Vehicle(4)]);
        assert_eq!(
            NodeName::presence(&[0, 1, 2, 5, 7, 8]),
            [Host(0..=2), Vehicle(5), Host(7..=8)]
        );
        assert_eq!(
            NodeName::presence(&[u32::MAX - 1, u32::MAX]),
            [Host(u32::MAX - 1..=u32::MAX)]
        );
    }

    fn after(news: &[News], wants: Wants) -> (RunEnd, Instant) {
        let start = Instant::now();
        let mut end = RunEnd::new(wants);
        for news in news {
            end.note(news.clone(), start);
        }
        (end, start)
    }

    #[test]
    fn a_verdict_waits_only_for_what_can_still_change_it() {
        use News::*;
        // Stop decides at once for a host; a recorder waits for the states.
        let (host, t) = after(&[Stop], Wants::Verdict);
        assert_eq!(host.settled(t), Some(Verdict::Complete { all_in: false }));
        let (recorder, t) = after(&[Stop], Wants::LastStep);
        assert_eq!(recorder.settled(t), None);
        assert_eq!(recorder.deadline(), Some(t + GRACE));
        assert_eq!(
            recorder.settled(t + GRACE),
            Some(Verdict::Complete { all_in: false })
        );
        let (recorder, t) = after(&[Stop, AllIn], Wants::LastStep);
        assert_eq!(
            recorder.settled(t),
            Some(Verdict::Complete { all_in: true })
        );
        // The token first, the last states after: a complete run.
        let (recorder, t) = after(&[ClockLeft, AllIn], Wants::LastStep);
        assert_eq!(
            recorder.settled(t),
            Some(Verdict::Complete { all_in: true })
        );
        // The token alone: an abort, once the grace is over.
        let (controller, t) = after(&[ClockLeft], Wants::Verdict);
        assert_eq!(controller.settled(t), None);
        assert_eq!(controller.settled(t + GRACE), Some(Verdict::ClockLeft));
        // Its own last step in, a controller still waits for the clock's
        // word (the step may fail for another vehicle); without it, the
        // run was complete.
        let (controller, t) = after(&[AllIn, ClockLeft], Wants::Verdict);
        assert_eq!(controller.settled(t), None);
        assert_eq!(
            controller.settled(t + GRACE),
            Some(Verdict::Complete { all_in: true })
        );
        let (controller, t) = after(
            &[AllIn, ClockLeft, Error("step 600".into())],
            Wants::Verdict,
        );
        assert_eq!(
            controller.settled(t),
            Some(Verdict::Error("step 600".into()))
        );
        // ... unless Stop comes within it.
        let (controller, t) = after(&[ClockLeft, Stop], Wants::Verdict);
        assert_eq!(
            controller.settled(t),
            Some(Verdict::Complete { all_in: false })
        );
    }

    #[test]
    fn the_first_word_of_the_clock_counts_and_an_error_waits_less() {
        use News::*;
        let (end, t) = after(&[Error("step 7: no state".into()), Stop], Wants::LastStep);
        assert_eq!(end.deadline(), Some(t + GRACE / 10));
        assert_eq!(
            end.settled(t + GRACE / 10),
            Some(Verdict::Error("step 7: no state".into()))
        );
        // A failure of one's own ends at once, but not after the clock's word.
        let (end, t) = after(&[Failed("publishing failed".into())], Wants::Verdict);
        assert_eq!(
            end.settled(t),
            Some(Verdict::Failed("publishing failed".into()))
        );
        let (end, t) = after(&[Stop, Failed("late".into())], Wants::Verdict);
        assert_eq!(end.settled(t), Some(Verdict::Complete { all_in: false }));
    }

    #[test]
    fn a_closed_session_ends_with_what_was_heard() {
        assert_eq!(
            RunEnd::new(Wants::Verdict).closed(),
            Verdict::Failed(SESSION_CLOSED.into())
        );
        let (end, _) = after(&[News::ClockLeft], Wants::LastStep);
        assert_eq!(end.closed(), Verdict::ClockLeft);
        assert_eq!(
            Verdict::ClockLeft.ended(Some(41)),
            Ended::Aborted("the clock left the run at step 41".into())
        );
        assert_eq!(
            Verdict::ClockLeft.ended(None),
            Ended::Aborted("the clock left the run".into())
        );
    }

    #[tokio::test]
    async fn settling_waits_out_the_grace_then_decides() {
        let (tell_end, mut news) = watch::channel(RunEnd::new(Wants::LastStep));
        let started = Instant::now();
        tell(&tell_end, News::ClockLeft);
        assert_eq!(settle(&mut news).await, Verdict::ClockLeft);
        assert!(started.elapsed() >= GRACE);
        // News within the grace settles it at once.
        let (tell_end, mut news) = watch::channel(RunEnd::new(Wants::LastStep));
        tell(&tell_end, News::Stop);
        let settling = tokio::spawn(async move { settle(&mut news).await });
        tokio::task::yield_now().await;
        tell(&tell_end, News::AllIn);
        assert_eq!(settling.await.unwrap(), Verdict::Complete { all_in: true });
        // A closed channel ends with what was heard.
        let (tell_end, mut news) = watch::channel(RunEnd::new(Wants::Verdict));
        drop(tell_end);
        assert_eq!(
            settle(&mut news).await,
            Verdict::Failed(SESSION_CLOSED.into())
        );
    }
}
