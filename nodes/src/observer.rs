//! An outside observer of a run (`platoon view --connect`): it takes no
//! part in the lockstep, only listens. It gathers each step's states, folds
//! the run's metrics as the clock does, and tells its watcher every complete
//! step in order, with the same [`Finished`] the clock gives. It follows the
//! clock of the first Hello or tick it hears ([`crate::Follow`]), and it may
//! join a run under way: it starts at the first step it sees complete.
//!
//! While it watches, it holds the token `alive/observer/<name>`, so a
//! launcher started with `--observers 1` waits for it before the first step.

use std::collections::BTreeMap;

use platoon_messages::{topics, Control, Tick, VehicleState};
use platoon_model::metrics::Metrics;
use platoon_model::run::RunSpec;
use platoon_model::Kinematics;
use tokio::sync::mpsc;
use zenoh::Session;

use crate::bus::{forward_decoded, on_presence, zerr};
use crate::clock::Finished;
use crate::lifecycle::{News, NodeName, RunEnd, Verdict, Wants};
use crate::{ClockId, Ended, Follow, Malformed};

/// How long the observer waits to be told that the run's clock is there
/// (as `clock::has_a_clock` asks).
const CLOCK_ANSWERS: std::time::Duration = std::time::Duration::from_millis(500);

/// Steps gathered at once: a step is complete a few messages after it
/// began, so more in flight means states of steps long gone (from before
/// the observer joined, or forged).
const IN_FLIGHT: usize = 8;

enum Event {
    State(VehicleState),
    Tick(Option<ClockId>),
    Control(Control, Option<ClockId>),
    ClockLeft,
    Malformed(String, String),
}

/// Watches run `spec` on `session` as observer `name`, telling `each` every
/// complete step, until the run is over by [`crate::lifecycle`]'s rule: it
/// stopped (Ok(Stopped), even if its last states did not come within the
/// grace), failed or its clock left, or it has no clock when the watch
/// begins (Ok(Aborted)).
pub async fn watch(
    session: &Session,
    spec: &RunSpec,
    name: &str,
    mut each: impl FnMut(Finished),
) -> anyhow::Result<Ended> {
    let run = spec.run.as_str();
    let (events, mut inbox) = mpsc::unbounded_channel();
    let (there, mut clock) = tokio::sync::watch::channel(false);
    let _listening = listen(session, run, events, there).await?;
    // The watch on the clock's token has history: a clock there now is
    // told at once, and one that left before is never heard leaving.
    let told = tokio::time::timeout(CLOCK_ANSWERS, clock.wait_for(|&there| there)).await;
    if !matches!(told, Ok(Ok(_))) {
        return Ok(Ended::Aborted(format!(
            "run {run} has no clock on the bus (it is over, or not started)"
        )));
    }
    let _token = session
        .liveliness()
        .declare_token(NodeName::Observer(name.into()).key(run))
        .await
        .map_err(zerr)?;

    let mut gather = Gather::new(spec);
    let mut follow = Follow::default();
    let mut malformed = Malformed::default();
    let node = format!("observer {name}");
    let mut end = RunEnd::new(Wants::LastStep);
    let verdict = loop {
        let now = tokio::time::Instant::now();
        if let Some(verdict) = end.settled(now) {
            break verdict;
        }
        let event = match end.deadline() {
            None => inbox.recv().await,
            Some(deadline) => match tokio::time::timeout_at(deadline, inbox.recv()).await {
                Ok(event) => event,
                Err(_) => continue,
            },
        };
        let news = match event {
            None => break end.closed(),
            Some(Event::State(state)) => {
                if let Some(step) = gather.offer(&state) {
                    each(gather.finished(step));
                }
                gather.seen_last().then_some(News::AllIn)
            }
            Some(Event::Tick(from)) => {
                follow.admits(true, from);
                None
            }
            Some(Event::Control(control, from)) => {
                let binds = matches!(control, Control::Hello);
                match (follow.admits(binds, from), control) {
                    (true, Control::Stop) => Some(News::Stop),
                    (true, Control::Error { message }) => Some(News::Error(message)),
                    _ => None,
                }
            }
            Some(Event::ClockLeft) => Some(News::ClockLeft),
            Some(Event::Malformed(key, why)) => {
                malformed.note(&node, &key, &why);
                None
            }
        };
        if let Some(news) = news {
            end.note(news, tokio::time::Instant::now());
        }
    };
    if verdict == (Verdict::Complete { all_in: false }) {
        // The run is complete; only its last states did not come in time
        // (a launcher that waits for no observer may close first).
        tracing::warn!(
            "{node}: the run stopped; the last step seen was {}",
            gather.last_seen().map_or("none".into(), |k| k.to_string())
        );
    }
    Ok(verdict.ended(None))
}

/// What an observer hears of run `run`, as events: every state, tick and
/// control message, and the clock's token leaving; `there` is told when the
/// clock's token is (or is already) on the network.
async fn listen(
    session: &Session,
    run: &str,
    events: mpsc::UnboundedSender<Event>,
    there: tokio::sync::watch::Sender<bool>,
) -> anyhow::Result<[zenoh::pubsub::Subscriber<()>; 4]> {
    let malformed = |key: &str, why: String| Event::Malformed(key.into(), why);
    let states = forward_decoded(
        session,
        topics::all_vehicle_states(run),
        None,
        events.clone(),
        |state, _| Some(Event::State(state)),
        malformed,
    )
    .await?;
    let ticks = forward_decoded(
        session,
        topics::clock(run),
        None,
        events.clone(),
        |_: Tick, from| Some(Event::Tick(from)),
        malformed,
    )
    .await?;
    let control = forward_decoded(
        session,
        topics::control(run),
        None,
        events.clone(),
        |control, from| Some(Event::Control(control, from)),
        malformed,
    )
    .await?;
    let clock = on_presence(
        session,
        NodeName::Clock.key(run),
        true,
        move |_, alive| match alive {
            true => {
                let _ = there.send(true);
            }
            false => {
                let _ = events.send(Event::ClockLeft);
            }
        },
    )
    .await?;
    Ok([states, ticks, control, clock])
}

/// The states of the steps in flight, free of I/O: states in, complete
/// steps out, in order, with the metrics folded.
struct Gather {
    n: usize,
    last_step: u64,
    dt: f64,
    /// Step → its states, which vehicles are in, how many.
    pending: BTreeMap<u64, (Vec<Kinematics>, Vec<bool>, usize)>,
    /// The next step to complete, once one has.
    next: Option<u64>,
    states: Vec<Kinematics>,
    metrics: Metrics,
}

impl Gather {
    fn new(spec: &RunSpec) -> Gather {
        let ring = spec.roster.ring();
        Gather {
            n: ring.vehicles as usize,
            last_step: spec.scenario.steps(),
            dt: spec.scenario.dt,
            pending: BTreeMap::new(),
            next: None,
            states: Vec::new(),
            metrics: Metrics::new(ring, spec.scenario.warmup),
        }
    }

    /// Takes a state (the first of each vehicle and step; a state of no
    /// vehicle or step of the run, of a step done, or not finite, is
    /// dropped); returns the step it completes, if any. Steps that can no
    /// longer complete (begun before the observer joined) are dropped.
    fn offer(&mut self, state: &VehicleState) -> Option<u64> {
        let i = state.id as usize;
        let finite = [state.x, state.v, state.a].iter().all(|x| x.is_finite());
        let done = self.next.is_some_and(|next| state.step < next);
        if i >= self.n || state.step > self.last_step || !finite || done {
            return None;
        }
        if !self.pending.contains_key(&state.step) && self.pending.len() == IN_FLIGHT {
            let oldest = *self.pending.keys().next().expect("steps in flight");
            if oldest > state.step {
                return None;
            }
            self.pending.remove(&oldest);
        }
        let n = self.n;
        let (states, have, count) = self
            .pending
            .entry(state.step)
            .or_insert_with(|| (vec![Kinematics::default(); n], vec![false; n], 0));
        if have[i] {
            return None;
        }
        have[i] = true;
        states[i] = Kinematics::from(state);
        *count += 1;
        if *count < n {
            return None;
        }
        let step = state.step;
        // Earlier steps still gathering will not complete now.
        self.pending = self.pending.split_off(&step);
        let (states, _, _) = self.pending.remove(&step).expect("the completed step");
        self.metrics.observe(step as f64 * self.dt, &states);
        self.states = states;
        self.next = Some(step + 1);
        Some(step)
    }

    fn finished(&self, step: u64) -> Finished<'_> {
        Finished {
            step,
            states: &self.states,
            metrics: &self.metrics,
        }
    }

    fn last_seen(&self) -> Option<u64> {
        self.next.map(|next| next - 1)
    }

    fn seen_last(&self) -> bool {
        self.last_seen() == Some(self.last_step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use platoon_model::scenario::Scenario;

    fn state(id: u32, step: u64, x: f64) -> VehicleState {
        VehicleState {
            id,
            step,
            t: step as f64 * 0.1,
            x,
            v: 1.0,
            a: 0.0,
        }
    }

    #[test]
    fn steps_complete_in_order_from_the_first_seen_whole() {
        let scenario = Scenario {
            ring_length: 100.0,
            vehicles: Some(3),
            duration: 1.0,
            ..Scenario::default()
        };
        let spec = RunSpec::new("r", scenario, "");
        assert_eq!(spec.roster.ring.vehicles, 3);
        let mut gather = Gather::new(&spec);
        // Joined during step 4: vehicle 0's step-4 state was missed.
        assert_eq!(gather.offer(&state(1, 4, 50.0)), None);
        assert_eq!(gather.offer(&state(2, 4, 20.0)), None);
        for id in 0..2 {
            assert_eq!(gather.offer(&state(id, 5, 80.0 - 30.0 * id as f64)), None);
        }
        // A second state of vehicle 1 at step 5 is not taken.
        assert_eq!(gather.offer(&state(1, 5, 0.0)), None);
        assert_eq!(gather.offer(&state(2, 5, 20.0)), Some(5));
        assert_eq!(gather.states[1].x, 50.0);
        // Step 4 can no longer complete: dropped, and later states of it too.
        assert!(gather.pending.is_empty());
        assert_eq!(gather.offer(&state(0, 4, 90.0)), None);
        assert!(gather.pending.is_empty());
        // States of no vehicle, beyond the last step, or not finite.
        assert_eq!(gather.offer(&state(3, 6, 1.0)), None);
        assert_eq!(gather.offer(&state(0, 11, 1.0)), None);
        assert_eq!(gather.offer(&state(0, 6, f64::NAN)), None);
        assert!(gather.pending.is_empty());
        // The metrics saw step 5 only: vehicle 0's gap to vehicle 2 across
        // the seam, 20 + 100 - 80 - 5.
        assert_eq!(gather.metrics.per_vehicle()[0].min_gap, 35.0);
        assert_eq!(gather.last_seen(), Some(5));
        assert!(!gather.seen_last());
    }

    #[test]
    fn forged_far_steps_do_not_pile_up() {
        let scenario = Scenario {
            duration: 1000.0,
            ..Scenario::default()
        };
        let spec = RunSpec::new("r", scenario, "");
        let mut gather = Gather::new(&spec);
        for step in 0..100 {
            gather.offer(&state(0, 1000 + step, 1.0));
        }
        assert_eq!(gather.pending.len(), IN_FLIGHT);
        assert_eq!(*gather.pending.keys().next().unwrap(), 1092);
    }
}
