//! The vehicle node: one vehicle of the roster on the bus.
//!
//! It subscribes to exactly the states its roster entry reads, to the clock
//! and to run control. On tick k, once it holds every step-k state it reads,
//! it steps its law with [`StepRule::next_state`] (the inline engine's) and
//! publishes its step-(k+1) state. It never sees another vehicle's state
//! except through the bus.

use std::sync::Arc;

use anyhow::Context;
use platoon_messages::{codec, topics, Control, Ready, Tick, VehicleState};
use platoon_model::engine::{Driver, StepRule};
use platoon_model::run::RunSpec;
use platoon_model::v2v::Received;
use platoon_model::Kinematics;
use tokio::sync::mpsc;
use zenoh::Session;

use crate::bus::{forward, lockstep_publisher, on_departure, zerr};
use crate::neighbours::Neighbours;
use crate::vehicle_node;

/// How a node's run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ended {
    /// The clock stopped the run after the last step.
    Stopped,
    /// The run was aborted; the text says why.
    Aborted(String),
}

enum Event {
    State(VehicleState),
    Tick(Tick),
    Control(Control),
    ClockLeft,
    Malformed(String),
}

fn decode_event(key: &str, payload: &[u8]) -> Option<Event> {
    let decoded = if key.ends_with("/state") {
        codec::decode(payload).map(Event::State)
    } else if key.ends_with("/clock") {
        codec::decode(payload).map(Event::Tick)
    } else {
        codec::decode(payload).map(Event::Control)
    };
    Some(decoded.unwrap_or_else(|e| Event::Malformed(format!("{key}: {e}"))))
}

/// Runs vehicle `id` of `spec` on `session` until the run stops.
pub async fn run(session: Session, spec: Arc<RunSpec>, id: u32) -> anyhow::Result<Ended> {
    let run = spec.run.as_str();
    let entry = spec
        .roster
        .vehicles
        .get(id as usize)
        .with_context(|| format!("vehicle {id} is not in the roster of run {run}"))?
        .clone();
    let driver = Driver::new(&entry);
    let rule = StepRule::new(&spec.scenario);
    let ring = spec.roster.ring();

    let (events, mut inbox) = mpsc::unbounded_channel();
    let mut subscriptions = Vec::new();
    for &j in &entry.reads {
        subscriptions.push(
            forward(
                &session,
                topics::vehicle_state(run, j),
                events.clone(),
                decode_event,
            )
            .await?,
        );
    }
    subscriptions.push(forward(&session, topics::clock(run), events.clone(), decode_event).await?);
    subscriptions
        .push(forward(&session, topics::control(run), events.clone(), decode_event).await?);
    let clock_watch = on_departure(
        &session,
        topics::alive(run, "clock"),
        events.clone(),
        |_| Event::ClockLeft,
    )
    .await?;
    drop(events);
    let publisher = lockstep_publisher(&session, topics::vehicle_state(run, id)).await?;
    let ready = lockstep_publisher(&session, topics::ready(run)).await?;
    let ready_message = codec::encode(&Ready {
        node: vehicle_node(id),
    });
    let _token = session
        .liveliness()
        .declare_token(topics::alive(run, &vehicle_node(id)))
        .await
        .map_err(zerr)?;

    let initial = ring.initial_states();
    let mut own = initial[id as usize];
    let mut step = 0u64;
    // Two steps in flight, plus the delay's worth of history for V2V values.
    let link = rule.link;
    let mut neighbours = Neighbours::new(entry.reads.clone(), link.delay as usize + 2);
    let mut received = Received::new(entry.inputs.v2v_sources(id), |j| initial[j as usize]);
    let mut tick: Option<u64> = None;
    let mut malformed = 0u64;
    let ended = loop {
        let Some(event) = inbox.recv().await else {
            break Ended::Aborted("the session closed".into());
        };
        match event {
            Event::State(s) => {
                neighbours.insert(
                    s.id,
                    s.step,
                    Kinematics {
                        x: s.x,
                        v: s.v,
                        a: s.a,
                    },
                );
            }
            Event::Tick(t) => tick = Some(t.step),
            Event::Control(Control::Hello) if step == 0 => {
                publisher
                    .put(codec::encode(&spec.state_message(id, 0, own)))
                    .await
                    .map_err(zerr)?;
                if neighbours.complete(0) {
                    ready.put(ready_message.clone()).await.map_err(zerr)?;
                }
            }
            Event::Control(Control::Hello | Control::Start { .. }) => {}
            Event::Control(Control::Stop) => break Ended::Stopped,
            Event::Control(Control::Error { message }) => break Ended::Aborted(message),
            // The clock's token may vanish before its Stop arrives.
            Event::ClockLeft if step == spec.scenario.steps() => break Ended::Stopped,
            Event::ClockLeft => {
                break Ended::Aborted(format!("the clock left the run at step {step}"))
            }
            Event::Malformed(what) => {
                malformed += 1;
                tracing::warn!(
                    vehicle = id,
                    malformed,
                    "ignored a malformed message: {what}"
                );
            }
        }
        if tick == Some(step) && neighbours.complete(step) {
            let sensed = |j: u32| {
                if j == id {
                    own
                } else {
                    neighbours.get(j, step).expect("complete")
                }
            };
            own = if link.is_ideal() {
                rule.next_state(&driver, &ring, step, sensed, sensed)
            } else {
                received.update(&link, id, step, |j, m| {
                    neighbours.get(j, m).expect("held for the delay")
                });
                rule.next_state(&driver, &ring, step, sensed, |j| received.get(j))
            };
            step += 1;
            tick = None;
            publisher
                .put(codec::encode(&spec.state_message(id, step, own)))
                .await
                .map_err(zerr)?;
        }
    };
    drop(subscriptions);
    drop(clock_watch);
    Ok(ended)
}
