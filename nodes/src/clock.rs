//! The clock node: serves the run's spec, holds the handshake, then steps
//! time. Tick k goes out only after all N step-k states are in, so every
//! vehicle computes from a complete step. The clock also folds every state
//! into the run's metrics, so the run ends with the same summary as the
//! inline engine's.

use std::collections::BTreeSet;
use std::future::Future;
use std::pin::Pin;
use std::time::{Duration, Instant};

use anyhow::bail;
use platoon_messages::{codec, topics, Control, Ready, Tick, VehicleState};
use platoon_model::engine::Summary;
use platoon_model::metrics::Metrics;
use platoon_model::run::RunSpec;
use platoon_model::Kinematics;
use tokio::sync::mpsc;
use zenoh::pubsub::Publisher;
use zenoh::Session;

use crate::bus::{forward, forward_decoded, lockstep_publisher, on_presence, zerr, LocalStates};
use crate::lifecycle::{self, NodeName};
use crate::{ClockId, Malformed};

/// How patient the clock is, and how many observers it waits for.
#[derive(Debug, Clone)]
pub struct ClockOptions {
    /// How long every node has to appear and answer the handshake.
    pub startup_timeout: Duration,
    /// How long a step may wait for its states before the run fails.
    pub step_timeout: Duration,
    /// Outside observers (liveliness tokens `alive/observer/<name>`) that
    /// must be present before the first step.
    pub observers: u32,
}

impl Default for ClockOptions {
    fn default() -> Self {
        ClockOptions {
            startup_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(10),
            observers: 0,
        }
    }
}

impl ClockOptions {
    /// The defaults for a run of `vehicles`: the start-up timeout grows with
    /// N ([`startup_timeout`]).
    pub fn for_vehicles(vehicles: u32) -> ClockOptions {
        ClockOptions {
            startup_timeout: startup_timeout(vehicles),
            ..ClockOptions::default()
        }
    }
}

/// The default start-up timeout of a run of `vehicles`: 60 s, and 5 ms
/// more per vehicle (10 000 vehicles were ready within 5 s in `tasks` and
/// 9 s in `workers:2`; docs/performance.md).
pub fn startup_timeout(vehicles: u32) -> Duration {
    Duration::from_secs(60) + Duration::from_millis(5) * vehicles
}

/// A finished run as the clock saw it.
#[derive(Debug, Clone)]
pub struct ClockReport {
    /// The run's summary, the same as the inline engine's.
    pub summary: Summary,
    /// Wall time of the lockstep (after the handshake).
    pub elapsed: Duration,
    /// Malformed payloads seen on the run's topics.
    pub malformed: u64,
    /// Every vehicle's sums, for summaries of some of them.
    pub per_vehicle: Vec<platoon_model::metrics::Totals>,
}

enum Event {
    State(VehicleState),
    Ready(NodeName),
    /// A node's liveliness token appeared (`observer/x`, `vehicle/3`).
    Arrived(NodeName),
    Left(NodeName),
    /// A node ended the run with an error (a host whose controller broke
    /// the protocol).
    Failed(String),
    Malformed {
        key: String,
        what: String,
    },
}

/// A finished step, as the clock tells its watcher (a progress bar, the
/// view): every vehicle's state of the step and the run's metrics so far.
#[derive(Debug, Clone, Copy)]
pub struct Finished<'a> {
    /// The step k whose states are all in.
    pub step: u64,
    /// Every vehicle's state of step k, by id.
    pub states: &'a [Kinematics],
    /// The run's metrics up to and including step k.
    pub metrics: &'a Metrics,
}

/// Runs the clock of `spec` on `session`, hearing the states of the hosts
/// on that session through `local` if they deliver there; with `recorder`,
/// a recorder must be ready before the first step and stay. `progress` is
/// told every finished step; `cancel` (a signal, whose name it gives)
/// aborts the run. A failure once the clock is on the bus (in the
/// handshake or a step) is told to every node (`Control::Error`) before
/// the error returns.
pub async fn run(
    session: &Session,
    local: Option<&LocalStates>,
    spec: &RunSpec,
    options: &ClockOptions,
    recorder: bool,
    mut progress: impl FnMut(Finished),
    cancel: impl Future<Output = String>,
) -> anyhow::Result<ClockReport> {
    let run = spec.run.as_str();
    let id: ClockId = session.zid().to_le_bytes();
    let _roster = crate::spec::serve(session, spec).await?;
    let (events, inbox) = mpsc::unbounded_channel();
    let _listening = listen(session, local, run, id, events).await?;
    let _token = session
        .liveliness()
        .declare_token(NodeName::Clock.key(run))
        .await
        .map_err(zerr)?;
    let n = spec.roster.ring.vehicles as usize;
    let mut clock = Clock {
        spec,
        options,
        expect_recorder: recorder,
        id,
        inbox,
        ticks: lockstep_publisher(session, topics::clock(run)).await?,
        control: lockstep_publisher(session, topics::control(run)).await?,
        lockstep: Lockstep::new(n),
        metrics: Metrics::new(spec.roster.ring(), spec.scenario.warmup),
        malformed: Malformed::default(),
        recorder_ready: false,
        recorder_left: false,
        observers: BTreeSet::new(),
    };
    tokio::pin!(cancel);
    let outcome = clock.steps(&mut progress, &mut cancel).await;
    clock.finish(outcome).await
}

/// A run has one clock: if another clock's token for `run` is live on the
/// network, this one refuses to start (it would serve another roster, and
/// its Hellos and errors would reach the other run's nodes). Called before
/// the run's own nodes start, so that none of them meets the other clock.
pub async fn refuse_a_second_clock(session: &Session, run: &str) -> anyhow::Result<()> {
    if has_a_clock(session, run).await? {
        bail!(
            "run {run} already has a clock on this network (its token {} is live): \
             choose another --run",
            NodeName::Clock.key(run)
        );
    }
    Ok(())
}

/// Whether a clock's token for `run` is live on the network (asked for
/// half a second).
pub async fn has_a_clock(session: &Session, run: &str) -> anyhow::Result<bool> {
    let replies = session
        .liveliness()
        .get(NodeName::Clock.key(run))
        .timeout(Duration::from_millis(500))
        .await
        .map_err(zerr)?;
    Ok(replies
        .recv_async()
        .await
        .is_ok_and(|reply| reply.result().is_ok()))
}

/// The clock's subscriptions: every vehicle's state, the ready answers,
/// errors on run control, and the arrivals and departures of the run's
/// nodes, all into `events`.
async fn listen(
    session: &Session,
    local: Option<&LocalStates>,
    run: &str,
    id: ClockId,
    events: mpsc::UnboundedSender<Event>,
) -> anyhow::Result<[zenoh::pubsub::Subscriber<()>; 4]> {
    let malformed = |key: &str, what: String| Event::Malformed {
        key: key.to_string(),
        what,
    };
    let states = forward_decoded(
        session,
        topics::all_vehicle_states(run),
        local,
        events.clone(),
        |state, _| Some(Event::State(state)),
        malformed,
    )
    .await?;
    let ready = forward_decoded(
        session,
        topics::ready(run),
        None,
        events.clone(),
        move |ready: Ready, _| {
            Some(match ready.node.parse() {
                Ok(node) => Event::Ready(node),
                Err(unknown) => malformed("ready", format!("{unknown}")),
            })
        },
        malformed,
    )
    .await?;
    // Its own Hello, Start and Stop come back here too: only an Error
    // counts, and only one for this clock (a node of this run's).
    let failures = forward(
        session,
        topics::control(run),
        None,
        events.clone(),
        move |key, payload, from| match codec::decode::<Control>(payload) {
            Ok(Control::Error { message }) if from == Some(id) => Some(Event::Failed(message)),
            Ok(Control::Error { message }) => Some(Event::Malformed {
                key: key.to_string(),
                what: format!("an error not for this run's clock: {message}"),
            }),
            _ => None,
        },
    )
    .await?;
    let run = run.to_string();
    let presence = on_presence(session, topics::alive_all(&run), true, move |key, alive| {
        let _ = events.send(match (NodeName::of_key(&run, key), alive) {
            (Some(Ok(node)), true) => Event::Arrived(node),
            (Some(Ok(node)), false) => Event::Left(node),
            // A token that names no node of a run is no node of this one.
            (Some(Err(unknown)), _) => malformed("alive", unknown.to_string()),
            (None, _) => malformed("alive", format!("a token outside the run: {key}")),
        });
    })
    .await?;
    Ok([states, ready, failures, presence])
}

/// The clock of one run while it steps.
struct Clock<'a> {
    spec: &'a RunSpec,
    options: &'a ClockOptions,
    /// A recorder must be ready before the first step and stay.
    expect_recorder: bool,
    /// Attached to every tick and control message ([`crate::Follow`]).
    id: ClockId,
    inbox: mpsc::UnboundedReceiver<Event>,
    ticks: Publisher<'static>,
    control: Publisher<'static>,
    lockstep: Lockstep,
    metrics: Metrics,
    malformed: Malformed,
    /// The recorder answered the handshake, and its token vanished.
    recorder_ready: bool,
    recorder_left: bool,
    /// The observers present (their tokens).
    observers: BTreeSet<String>,
}

impl Clock<'_> {
    /// The handshake, then every step; the wall time the lockstep started.
    async fn steps(
        &mut self,
        progress: &mut impl FnMut(Finished),
        cancel: &mut Pin<&mut impl Future<Output = String>>,
    ) -> anyhow::Result<Instant> {
        let handshake = Instant::now();
        self.handshake(cancel).await?;
        tracing::info!(
            "every node ready after a handshake of {:.3} s",
            handshake.elapsed().as_secs_f64()
        );
        let steps = self.spec.scenario.steps();
        self.metrics
            .observe(self.spec.scenario.time(0), &self.lockstep.states);
        self.publish(&self.control, &Control::Start { steps })
            .await?;
        let started = Instant::now();
        progress(self.finished(0));
        for k in 0..steps {
            self.step(k, cancel).await?;
            let next = k + 1;
            self.metrics
                .observe(self.spec.scenario.time(next), &self.lockstep.states);
            progress(self.finished(next));
        }
        Ok(started)
    }

    fn finished(&self, step: u64) -> Finished<'_> {
        Finished {
            step,
            states: &self.lockstep.states,
            metrics: &self.metrics,
        }
    }

    /// Repeats Hello until every vehicle and the recorder are ready and
    /// every step-0 state is in.
    async fn handshake(
        &mut self,
        cancel: &mut Pin<&mut impl Future<Output = String>>,
    ) -> anyhow::Result<()> {
        let n = self.lockstep.states.len() as u32;
        // By name, so "no answer from" lists them as their tokens sort.
        let mut expected: BTreeSet<String> =
            (0..n).map(|id| NodeName::Vehicle(id).to_string()).collect();
        if self.expect_recorder {
            expected.insert(NodeName::Recorder.to_string());
        }
        let wanted = self.options.observers as usize;
        let timeout = self.options.startup_timeout;
        let started = Instant::now();
        // Every Hello makes every vehicle answer, so Hellos back off: an
        // answer storm must not outgrow the time it takes to deliver.
        let mut pause = HELLO_FIRST;
        let mut hello = tokio::time::Instant::now();
        while !(expected.is_empty() && self.lockstep.complete() && self.observers.len() >= wanted) {
            tokio::select! {
                biased;
                why = cancel.as_mut() => bail!("interrupted by {why} during the handshake"),
                _ = tokio::time::sleep_until(hello) => {
                    if started.elapsed() > timeout {
                        bail!("handshake timed out after {timeout:?}: {}", self.missing(&expected, self.observers.len()));
                    }
                    self.publish(&self.control, &Control::Hello).await?;
                    hello = tokio::time::Instant::now() + pause;
                    pause = (pause * 2).min(HELLO_LAST);
                }
                event = self.inbox.recv() => match event {
                    Some(Event::State(s)) => self.receive(&s, 0)?,
                    Some(Event::Ready(node)) => {
                        self.recorder_ready |= node == NodeName::Recorder;
                        expected.remove(&node.to_string());
                    }
                    Some(Event::Arrived(NodeName::Observer(name))) => {
                        self.observers.insert(name);
                    }
                    Some(Event::Arrived(_)) => {}
                    Some(Event::Left(node)) => self.left_quietly(&node),
                    Some(Event::Failed(message)) => bail!("{message}"),
                    Some(Event::Malformed { key, what }) => self.malformed.note("the clock", &key, &what),
                    None => bail!("the session closed"),
                }
            }
        }
        if wanted > 0 {
            // The observers may have come after the step-0 states went out:
            // one more Hello makes every vehicle publish its step-0 state
            // again (a late copy of step 0 is ignored by every node).
            self.publish(&self.control, &Control::Hello).await?;
        }
        Ok(())
    }

    /// Tick k, then every vehicle's step-(k+1) state within one deadline
    /// (other traffic does not extend it).
    async fn step(
        &mut self,
        k: u64,
        cancel: &mut Pin<&mut impl Future<Output = String>>,
    ) -> anyhow::Result<()> {
        self.lockstep.expect();
        let tick = Tick {
            step: k,
            t: self.spec.scenario.time(k),
        };
        self.publish(&self.ticks, &tick).await?;
        let next = k + 1;
        let timeout = self.options.step_timeout;
        let deadline = tokio::time::Instant::now() + timeout;
        while !self.lockstep.complete() {
            let event = tokio::select! {
                biased;
                why = cancel.as_mut() => bail!("interrupted by {why} at step {next}"),
                event = tokio::time::timeout_at(deadline, self.inbox.recv()) => event,
            };
            match event {
                Err(_) => {
                    let missing = self.lockstep.missing();
                    let external: Vec<usize> = missing
                        .iter()
                        .copied()
                        .filter(|&i| self.spec.roster.vehicles[i].external)
                        .collect();
                    let controllers = match external.as_slice() {
                        [] => String::new(),
                        ids => format!(
                            " (external {ids:?}: no command for step {k} from the controller)"
                        ),
                    };
                    bail!("step {next}: no state from vehicle(s) {missing:?} within {timeout:?}{controllers}")
                }
                Ok(Some(Event::State(s))) => self.receive(&s, next)?,
                // A recorder the run does not wait for may come and go.
                Ok(Some(Event::Left(node)))
                    if node.is_vehicle()
                        || (node == NodeName::Recorder && self.expect_recorder) =>
                {
                    self.left_quietly(&node);
                    bail!("{} left the run at step {next}", node.spoken())
                }
                Ok(Some(Event::Left(NodeName::Controller(id)))) => {
                    bail!("the controller of vehicle {id} left the run at step {next}")
                }
                Ok(Some(Event::Left(node))) => {
                    if let NodeName::Observer(_) = node {
                        tracing::warn!("{} left the run at step {next}", node.spoken());
                    }
                    self.left_quietly(&node);
                }
                Ok(Some(Event::Failed(message))) => bail!("{message}"),
                Ok(Some(Event::Arrived(NodeName::Observer(name)))) => {
                    self.observers.insert(name);
                }
                Ok(Some(Event::Ready(_) | Event::Arrived(_))) => {}
                Ok(Some(Event::Malformed { key, what })) => {
                    self.malformed.note("the clock", &key, &what)
                }
                Ok(None) => bail!("the session closed"),
            }
        }
        Ok(())
    }

    /// Notes a departure that ends nothing by itself: the recorder's (a
    /// run that waits for it ends when it leaves mid-run), an observer's.
    fn left_quietly(&mut self, node: &NodeName) {
        match node {
            NodeName::Recorder => self.recorder_left = true,
            NodeName::Observer(name) => {
                self.observers.remove(name);
            }
            _ => {}
        }
    }

    /// A state for the step being collected; a different second state of
    /// one vehicle and step fails the run, and a state of a later step
    /// (none can be sent before this step completes) is counted and logged.
    fn receive(&mut self, state: &VehicleState, step: u64) -> anyhow::Result<()> {
        match self.lockstep.receive(state, step) {
            Receipt::Taken | Receipt::Earlier => Ok(()),
            Receipt::Conflict => bail!(
                "two different states of vehicle {} at step {}",
                state.id,
                state.step
            ),
            Receipt::Outside => {
                let what = format!(
                    "a state of vehicle {} for step {}, outside the lockstep's window",
                    state.id, state.step
                );
                self.malformed.note("the clock", "state", &what);
                Ok(())
            }
        }
    }

    /// Who the handshake still waits for, at most ten of them.
    fn missing(&self, expected: &BTreeSet<String>, observers: usize) -> String {
        let mut missing: Vec<String> = expected
            .iter()
            .take(10)
            .map(|node| {
                let external = match node.parse::<NodeName>() {
                    Ok(NodeName::Vehicle(id)) => self.spec.roster.vehicles[id as usize].external,
                    _ => false,
                };
                match external {
                    true => format!("{node} (external: no command from its controller for its step-0 observation)"),
                    false => node.clone(),
                }
            })
            .collect();
        let wanted = self.options.observers as usize;
        if observers < wanted {
            missing.push(format!("observers ({observers} of {wanted} present)"));
        }
        format!("no answer from {}", missing.join(", "))
    }

    async fn publish(
        &self,
        publisher: &Publisher<'static>,
        message: &impl serde::Serialize,
    ) -> anyhow::Result<()> {
        publisher
            .put(codec::encode(message))
            .attachment(self.id.to_vec())
            .await
            .map_err(zerr)
    }

    /// Stop and the report after the last step; Error to every node after
    /// a failure.
    async fn finish(mut self, outcome: anyhow::Result<Instant>) -> anyhow::Result<ClockReport> {
        match outcome {
            Ok(started) => {
                self.publish(&self.control, &Control::Stop).await?;
                self.see_them_off().await;
                let per_vehicle = self.metrics.per_vehicle();
                Ok(ClockReport {
                    summary: Summary::new(&self.spec.scenario, &self.spec.roster, per_vehicle),
                    elapsed: started.elapsed(),
                    malformed: self.malformed.total(),
                    per_vehicle: per_vehicle.to_vec(),
                })
            }
            Err(error) => {
                let message = format!("{error:#}");
                let _ = self
                    .publish(&self.control, &Control::Error { message })
                    .await;
                self.see_them_off().await;
                Err(error)
            }
        }
    }

    /// Waits, at most [`FAREWELL`], for the recorder the run waited for
    /// (and that answered the handshake) and the observers it waited for to
    /// leave. Nodes started by hand and observers connect to the clock's
    /// session, so it may be what routes the last states to them: closing
    /// at once could drop those still queued while Stop, published on
    /// another thread, got through.
    async fn see_them_off(&mut self) {
        let mut recorder = self.expect_recorder && self.recorder_ready && !self.recorder_left;
        if self.options.observers == 0 {
            self.observers.clear();
        }
        if !recorder && self.observers.is_empty() {
            return;
        }
        let left = async {
            while let Some(event) = self.inbox.recv().await {
                if let Event::Left(node) = event {
                    recorder &= node != NodeName::Recorder;
                    self.left_quietly(&node);
                    if !recorder && self.observers.is_empty() {
                        return;
                    }
                }
            }
        };
        if tokio::time::timeout(FAREWELL, left).await.is_err() {
            tracing::warn!(
                "the recorder or an observer did not leave within {FAREWELL:?} of the end"
            );
        }
    }
}

/// The pause after the first Hello; each next one doubles, up to
/// [`HELLO_LAST`].
const HELLO_FIRST: Duration = Duration::from_millis(20);

/// The longest pause between Hellos.
const HELLO_LAST: Duration = Duration::from_millis(500);

/// How long the clock waits for the recorder and observers to leave at
/// the end: longer than they wait for the last states.
const FAREWELL: Duration = Duration::from_secs(5);
const _: () = assert!(FAREWELL.as_millis() > lifecycle::GRACE.as_millis());

/// What became of a state the clock received.
enum Receipt {
    Taken,
    /// Of an earlier step, or the same state again (Hello's repeats).
    Earlier,
    /// A second, different state of one vehicle and step.
    Conflict,
    /// Of a later step, or of no vehicle of the run.
    Outside,
}

/// The states of the step being collected.
struct Lockstep {
    step: u64,
    states: Vec<Kinematics>,
    /// The states of the step completed before.
    previous: Vec<Kinematics>,
    have: Vec<bool>,
    count: usize,
}

impl Lockstep {
    fn new(n: usize) -> Lockstep {
        Lockstep {
            step: 0,
            states: vec![Kinematics::default(); n],
            previous: vec![Kinematics::default(); n],
            have: vec![false; n],
            count: 0,
        }
    }

    /// Starts collecting the next step.
    fn expect(&mut self) {
        std::mem::swap(&mut self.states, &mut self.previous);
        self.step += 1;
        self.have.iter_mut().for_each(|h| *h = false);
        self.count = 0;
    }

    fn receive(&mut self, s: &VehicleState, step: u64) -> Receipt {
        let i = s.id as usize;
        if i >= self.have.len() || s.step > step {
            return Receipt::Outside;
        }
        let state = Kinematics::from(s);
        // A copy of the step just completed is checked too: a forged state
        // taken first must not pass for the real one that comes after it.
        let held = match (step == self.step, s.step == step) {
            (true, true) if self.have[i] => Some(&self.states[i]),
            (true, true) => None,
            (true, false) if s.step + 1 == step && step > 0 => Some(&self.previous[i]),
            _ => return Receipt::Earlier,
        };
        if let Some(held) = held {
            return match held.same_bits(&state) {
                true => Receipt::Earlier,
                false => Receipt::Conflict,
            };
        }
        self.have[i] = true;
        self.states[i] = state;
        self.count += 1;
        Receipt::Taken
    }

    fn complete(&self) -> bool {
        self.count == self.have.len()
    }

    fn missing(&self) -> Vec<usize> {
        (0..self.have.len())
            .filter(|&i| !self.have[i])
            .take(10)
            .collect()
    }
}
