//! The vehicle node: one vehicle of the roster on the bus.
//!
//! It subscribes to exactly the states its roster entry reads, to the clock
//! and to run control. On tick k, once it holds every step-k state it reads,
//! it steps its law with [`StepRule::step`] (the inline engine's) and
//! publishes its step-(k+1) state. It never sees another vehicle's state
//! except through the bus.
//!
//! The vehicle steps inside Zenoh's subscriber callbacks, as zenoh's own
//! `z_pong` answers its pings: a step is a few microseconds of arithmetic and
//! one publication, and handing each message to a task would add a thread
//! wake-up per message to the lockstep's critical path (in a process of its
//! own, that doubled the time of a step). The callbacks share one
//! [`Vehicle`] behind a mutex, which is never held while publishing: inside
//! one session a publication runs its subscribers' callbacks on the spot, and
//! a neighbour's callback may publish back to this vehicle.

use std::sync::{Arc, Mutex};

use anyhow::Context;
use platoon_messages::{codec, topics, Control, Ready, Tick, VehicleState};
use platoon_model::ring::Ring;
use platoon_model::run::RunSpec;
use platoon_model::step::{Driver, StepRule};
use platoon_model::v2v::Received;
use platoon_model::Kinematics;
use tokio::sync::watch;
use zenoh::pubsub::Publisher;
use zenoh::{Session, Wait};

use crate::bus::{lockstep_publisher, on_departure, on_sample, zerr};
use crate::neighbours::Neighbours;
use crate::{vehicle_node, Malformed};

/// How a node's run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ended {
    /// The clock stopped the run after the last step.
    Stopped,
    /// The run was aborted; the text says why.
    Aborted(String),
}

/// A message that reached the vehicle.
enum Event {
    State(VehicleState),
    Tick(Tick),
    Control(Control),
    ClockLeft,
    Malformed { key: String, what: String },
}

fn decode_event(key: &str, payload: &[u8]) -> Event {
    let decoded = if key.ends_with("/state") {
        codec::decode(payload).map(Event::State)
    } else if key.ends_with("/clock") {
        codec::decode(payload).map(Event::Tick)
    } else {
        codec::decode(payload).map(Event::Control)
    };
    decoded.unwrap_or_else(|e| Event::Malformed {
        key: key.to_string(),
        what: e.to_string(),
    })
}

/// What the vehicle answers to one event.
#[derive(Debug, Default, PartialEq)]
struct Answer {
    /// A state to publish (step 0 on Hello, step k+1 after tick k).
    state: Option<VehicleState>,
    /// Whether to tell the clock this vehicle is ready.
    ready: bool,
    /// The run ended for this vehicle.
    ended: Option<Ended>,
}

/// One vehicle's state machine, free of I/O: events in, answers out.
struct Vehicle {
    id: u32,
    spec: Arc<RunSpec>,
    driver: Driver,
    rule: StepRule,
    ring: Ring,
    own: Kinematics,
    step: u64,
    tick: Option<u64>,
    neighbours: Neighbours,
    received: Received,
    malformed: Malformed,
}

impl Vehicle {
    fn new(spec: Arc<RunSpec>, id: u32) -> anyhow::Result<Vehicle> {
        let entry = spec
            .roster
            .vehicles
            .get(id as usize)
            .with_context(|| format!("vehicle {id} is not in the roster of run {}", spec.run))?
            .clone();
        let rule = StepRule::new(&spec.scenario);
        let ring = spec.roster.ring();
        let initial = ring.initial_states();
        // Two steps in flight, plus the delay's worth of history for V2V values.
        let depth = rule.link.delay as usize + 2;
        Ok(Vehicle {
            id,
            driver: Driver::new(&entry),
            own: initial[id as usize],
            step: 0,
            tick: None,
            neighbours: Neighbours::new(entry.reads.clone(), depth),
            received: rule.received(&entry, &initial),
            malformed: Malformed::default(),
            rule,
            ring,
            spec,
        })
    }

    fn handle(&mut self, event: Event) -> Answer {
        let mut answer = Answer::default();
        match event {
            Event::State(s) => {
                self.neighbours.insert(s.id, s.step, Kinematics::from(&s));
            }
            Event::Tick(t) => self.tick = Some(t.step),
            Event::Control(Control::Hello) if self.step == 0 => {
                answer.state = Some(self.spec.state_message(self.id, 0, self.own));
                answer.ready = self.neighbours.complete(0);
            }
            Event::Control(Control::Hello | Control::Start { .. }) => {}
            Event::Control(Control::Stop) => answer.ended = Some(Ended::Stopped),
            Event::Control(Control::Error { message }) => {
                answer.ended = Some(Ended::Aborted(message))
            }
            // The clock's token may vanish before its Stop arrives.
            Event::ClockLeft if self.step == self.spec.scenario.steps() => {
                answer.ended = Some(Ended::Stopped)
            }
            Event::ClockLeft => {
                let step = self.step;
                answer.ended = Some(Ended::Aborted(format!(
                    "the clock left the run at step {step}"
                )))
            }
            Event::Malformed { key, what } => {
                self.malformed
                    .note(&format!("vehicle {}", self.id), &key, &what)
            }
        }
        if self.tick == Some(self.step) && self.neighbours.complete(self.step) {
            self.advance();
            answer.state = Some(self.spec.state_message(self.id, self.step, self.own));
        }
        answer
    }

    /// Steps the law from the complete step-k states to step k+1.
    fn advance(&mut self) {
        let (id, step, own) = (self.id, self.step, self.own);
        let neighbours = &self.neighbours;
        let sensed = |j: u32| {
            if j == id {
                own
            } else {
                neighbours.get(j, step).expect("complete")
            }
        };
        self.own = self.rule.step(
            &self.driver,
            &self.ring,
            step,
            &mut self.received,
            sensed,
            |j, m| neighbours.get(j, m).expect("held for the delay"),
        );
        self.step += 1;
        self.tick = None;
    }
}

/// The vehicle on the bus: its state machine, its publishers, and where the
/// end of its run is announced.
struct Node {
    vehicle: Mutex<Vehicle>,
    publisher: Publisher<'static>,
    ready: Publisher<'static>,
    ready_message: Vec<u8>,
    ended: watch::Sender<Option<Ended>>,
}

impl Node {
    /// Runs on Zenoh's callback thread: steps the vehicle under the lock,
    /// publishes after releasing it.
    fn deliver(&self, event: Event) {
        // Poisoned: a step panicked (reported once, in `bus`); stay silent.
        let Ok(mut vehicle) = self.vehicle.lock() else {
            return;
        };
        let answer = vehicle.handle(event);
        drop(vehicle);
        let mut published = Ok(());
        if let Some(state) = answer.state {
            published = self.publisher.put(codec::encode(&state)).wait();
        }
        if answer.ready && published.is_ok() {
            published = self.ready.put(self.ready_message.clone()).wait();
        }
        let ended = match published {
            Err(e) => Some(Ended::Aborted(format!("publishing failed: {e}"))),
            Ok(()) => answer.ended,
        };
        if let Some(ended) = ended {
            // The first end counts.
            self.ended.send_if_modified(|slot| {
                let first = slot.is_none();
                if first {
                    *slot = Some(ended);
                }
                first
            });
        }
    }
}

/// Runs vehicle `id` of `spec` on `session` until the run stops.
pub async fn run(session: Session, spec: Arc<RunSpec>, id: u32) -> anyhow::Result<Ended> {
    let run = spec.run.clone();
    let vehicle = Vehicle::new(spec.clone(), id)?;
    let reads = spec.roster.vehicles[id as usize].reads.clone();
    let (ended, mut end) = watch::channel(None);
    let node = Arc::new(Node {
        vehicle: Mutex::new(vehicle),
        publisher: lockstep_publisher(&session, topics::vehicle_state(&run, id)).await?,
        ready: lockstep_publisher(&session, topics::ready(&run)).await?,
        ready_message: codec::encode(&Ready {
            node: vehicle_node(id),
        }),
        ended,
    });
    let keys = reads
        .iter()
        .map(|&j| topics::vehicle_state(&run, j))
        .chain([topics::clock(&run), topics::control(&run)]);
    let mut subscriptions = Vec::new();
    for key in keys {
        let node = node.clone();
        let subscription = on_sample(&session, key, move |key, payload| {
            node.deliver(decode_event(key, payload))
        });
        subscriptions.push(subscription.await?);
    }
    let clock_watch = {
        let node = node.clone();
        on_departure(&session, topics::alive(&run, "clock"), move |_| {
            node.deliver(Event::ClockLeft)
        })
        .await?
    };
    // Only the callbacks hold the node now: when the session closes and drops
    // them, the end channel closes too.
    drop(node);
    let _token = session
        .liveliness()
        .declare_token(topics::alive(&run, &vehicle_node(id)))
        .await
        .map_err(zerr)?;
    let ended = match end.wait_for(Option::is_some).await {
        Ok(ended) => ended.clone().expect("waited for an end"),
        Err(_) => Ended::Aborted("the session closed".into()),
    };
    drop(subscriptions);
    drop(clock_watch);
    Ok(ended)
}

#[cfg(test)]
mod tests {
    use super::*;
    use platoon_model::scenario::Scenario;

    fn vehicle() -> Vehicle {
        let scenario = Scenario {
            vehicles: Some(10),
            duration: 1.0,
            warmup: 0.0,
            ..Scenario::default()
        };
        scenario.validate().unwrap();
        Vehicle::new(Arc::new(RunSpec::new("t", scenario, "")), 3).unwrap()
    }

    fn state_of(spec: &RunSpec, id: u32, step: u64) -> Event {
        let initial = spec.roster.ring().initial_states();
        Event::State(spec.state_message(id, step, initial[id as usize]))
    }

    #[test]
    fn steps_once_it_holds_the_tick_and_every_state_it_reads() {
        let mut v = vehicle();
        let spec = v.spec.clone();
        let reads = spec.roster.vehicles[3].reads.clone();
        assert!(!reads.is_empty());
        // Hello before the neighbours' states: the step-0 state, not ready.
        let hello = v.handle(Event::Control(Control::Hello));
        assert_eq!(hello.state.as_ref().map(|s| s.step), Some(0));
        assert!(!hello.ready);
        // The tick alone does not step: the neighbours' states are missing.
        let tick = Event::Tick(Tick { step: 0, t: 0.0 });
        assert_eq!(v.handle(tick), Answer::default());
        let (last, others) = reads.split_last().unwrap();
        for &j in others {
            assert_eq!(v.handle(state_of(&spec, j, 0)), Answer::default());
        }
        let stepped = v.handle(state_of(&spec, *last, 0));
        let state = stepped.state.expect("the step-1 state");
        assert_eq!((state.id, state.step), (3, 1));
        assert_eq!(state.t, spec.scenario.time(1));
        // A Hello after the start is ignored; Stop ends the run.
        assert_eq!(v.handle(Event::Control(Control::Hello)), Answer::default());
        let stop = v.handle(Event::Control(Control::Stop));
        assert_eq!(stop.ended, Some(Ended::Stopped));
    }

    #[test]
    fn the_clock_leaving_mid_run_aborts_and_malformed_messages_are_counted() {
        let mut v = vehicle();
        assert_eq!(
            v.handle(decode_event("platoon/t/clock", &[1, 2])),
            Answer::default()
        );
        assert_eq!(v.malformed.total(), 1);
        let left = v.handle(Event::ClockLeft);
        assert_eq!(
            left.ended,
            Some(Ended::Aborted("the clock left the run at step 0".into()))
        );
    }
}
