//! The clock node: serves the run's spec, holds the handshake, then steps
//! time. Tick k goes out only after all N step-k states are in, so every
//! vehicle computes from a complete step. The clock also folds every state
//! into the run's metrics, so the run ends with the same summary as the
//! inline engine's.

use std::collections::BTreeSet;
use std::future::Future;
use std::time::{Duration, Instant};

use anyhow::bail;
use platoon_messages::{codec, topics, Control, Ready, Tick, VehicleState};
use platoon_model::engine::Summary;
use platoon_model::metrics::Metrics;
use platoon_model::run::RunSpec;
use platoon_model::Kinematics;
use tokio::sync::mpsc;
use zenoh::Session;

use crate::bus::{forward, lockstep_publisher, on_departure, zerr};
use crate::{vehicle_node, RECORDER_NODE};

/// How patient the clock is.
#[derive(Debug, Clone)]
pub struct ClockOptions {
    /// Whether a recorder must be ready before the first step.
    pub expect_recorder: bool,
    /// How long every node has to appear and answer the handshake.
    pub startup_timeout: Duration,
    /// How long a step may wait for its states before the run fails.
    pub step_timeout: Duration,
}

impl Default for ClockOptions {
    fn default() -> Self {
        ClockOptions {
            expect_recorder: false,
            startup_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(10),
        }
    }
}

/// A finished run as the clock saw it.
#[derive(Debug, Clone)]
pub struct ClockReport {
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
    Ready(String),
    Left(String),
    Malformed(String),
}

/// Runs the clock of `spec` on `session`. `progress` is told every finished
/// step; `cancel` (Ctrl-C) aborts the run. On failure every node is told
/// (`Control::Error`) before the error returns.
pub async fn run(
    session: &Session,
    spec: &RunSpec,
    options: &ClockOptions,
    mut progress: impl FnMut(u64),
    cancel: impl Future<Output = ()>,
) -> anyhow::Result<ClockReport> {
    let run = spec.run.as_str();
    let _roster = crate::spec::serve(session, spec).await?;
    let (events, mut inbox) = mpsc::unbounded_channel();
    let _states = forward(
        session,
        topics::all_vehicle_states(run),
        events.clone(),
        |key, payload| {
            Some(match codec::decode::<VehicleState>(payload) {
                Ok(state) => Event::State(state),
                Err(e) => Event::Malformed(format!("{key}: {e}")),
            })
        },
    )
    .await?;
    let _ready = forward(
        session,
        topics::ready(run),
        events.clone(),
        |key, payload| {
            Some(match codec::decode::<Ready>(payload) {
                Ok(ready) => Event::Ready(ready.node),
                Err(e) => Event::Malformed(format!("{key}: {e}")),
            })
        },
    )
    .await?;
    let prefix = topics::alive(run, "");
    let _presence = on_departure(session, topics::alive_all(run), move |key| {
        let node = key.strip_prefix(&prefix).unwrap_or("?").to_string();
        let _ = events.send(Event::Left(node));
    })
    .await?;
    let _token = session
        .liveliness()
        .declare_token(topics::alive(run, "clock"))
        .await
        .map_err(zerr)?;
    let ticks = lockstep_publisher(session, topics::clock(run)).await?;
    let control = lockstep_publisher(session, topics::control(run)).await?;

    let n = spec.roster.ring.vehicles as usize;
    let steps = spec.scenario.steps();
    let mut lockstep = Lockstep::new(n);
    let mut metrics = Metrics::new(spec.roster.ring(), spec.scenario.warmup);
    let mut malformed = 0u64;
    tokio::pin!(cancel);

    let outcome: anyhow::Result<Instant> = async {
        // Handshake: Hello until every vehicle and the recorder are ready.
        let mut expected: BTreeSet<String> = (0..n as u32).map(vehicle_node).collect();
        if options.expect_recorder {
            expected.insert(RECORDER_NODE.to_string());
        }
        let started = Instant::now();
        let mut hello = tokio::time::interval(Duration::from_millis(20));
        while !(expected.is_empty() && lockstep.complete()) {
            tokio::select! {
                biased;
                _ = &mut cancel => bail!("interrupted during the handshake"),
                _ = hello.tick() => {
                    if started.elapsed() > options.startup_timeout {
                        let missing: Vec<_> = expected.iter().take(10).cloned().collect();
                        bail!("handshake timed out after {:?}: no answer from {}", options.startup_timeout, missing.join(", "));
                    }
                    control.put(codec::encode(&Control::Hello)).await.map_err(zerr)?;
                }
                event = inbox.recv() => match event {
                    Some(Event::State(s)) => lockstep.receive(&s, 0),
                    Some(Event::Ready(node)) => { expected.remove(&node); }
                    Some(Event::Left(_)) => {}
                    Some(Event::Malformed(what)) => { malformed += 1; tracing::warn!("ignored a malformed message: {what}"); }
                    None => bail!("the session closed"),
                }
            }
        }
        metrics.observe(spec.scenario.time(0), &lockstep.states);
        control.put(codec::encode(&Control::Start { steps })).await.map_err(zerr)?;
        let lockstep_started = Instant::now();
        progress(0);
        for k in 0..steps {
            lockstep.expect();
            ticks.put(codec::encode(&Tick { step: k, t: spec.scenario.time(k) })).await.map_err(zerr)?;
            let next = k + 1;
            // One deadline for the step: other traffic does not extend it.
            let deadline = tokio::time::Instant::now() + options.step_timeout;
            while !lockstep.complete() {
                tokio::select! {
                    biased;
                    _ = &mut cancel => bail!("interrupted at step {next}"),
                    event = tokio::time::timeout_at(deadline, inbox.recv()) => match event {
                        Err(_) => bail!(
                            "step {next}: no state from vehicle(s) {:?} within {:?}",
                            lockstep.missing(), options.step_timeout
                        ),
                        Ok(Some(Event::State(s))) => lockstep.receive(&s, next),
                        Ok(Some(Event::Left(node))) if node.starts_with("vehicle/") || node == RECORDER_NODE => {
                            bail!("{} left the run at step {next}", node.replace('/', " "))
                        }
                        Ok(Some(Event::Ready(_) | Event::Left(_))) => {}
                        Ok(Some(Event::Malformed(what))) => { malformed += 1; tracing::warn!("ignored a malformed message: {what}"); }
                        Ok(None) => bail!("the session closed"),
                    }
                }
            }
            metrics.observe(spec.scenario.time(next), &lockstep.states);
            progress(next);
        }
        Ok(lockstep_started)
    }
    .await;
    match outcome {
        Ok(started) => {
            control
                .put(codec::encode(&Control::Stop))
                .await
                .map_err(zerr)?;
            Ok(ClockReport {
                summary: Summary::new(&spec.scenario, &spec.roster, metrics.per_vehicle()),
                elapsed: started.elapsed(),
                malformed,
                per_vehicle: metrics.per_vehicle().to_vec(),
            })
        }
        Err(error) => {
            let message = format!("{error:#}");
            let _ = control
                .put(codec::encode(&Control::Error { message }))
                .await;
            Err(error)
        }
    }
}

/// The states of the step being collected.
struct Lockstep {
    step: u64,
    states: Vec<Kinematics>,
    have: Vec<bool>,
    count: usize,
}

impl Lockstep {
    fn new(n: usize) -> Lockstep {
        Lockstep {
            step: 0,
            states: vec![Kinematics::default(); n],
            have: vec![false; n],
            count: 0,
        }
    }

    /// Starts collecting the next step.
    fn expect(&mut self) {
        self.step += 1;
        self.have.iter_mut().for_each(|h| *h = false);
        self.count = 0;
    }

    fn receive(&mut self, s: &VehicleState, step: u64) {
        let i = s.id as usize;
        if s.step == step && step == self.step && i < self.have.len() && !self.have[i] {
            self.have[i] = true;
            self.states[i] = Kinematics {
                x: s.x,
                v: s.v,
                a: s.a,
            };
            self.count += 1;
        }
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
