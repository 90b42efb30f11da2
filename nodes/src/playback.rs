//! The playback node: stands in for the recorded vehicles of a selective
//! replay. It answers the clock exactly as vehicle nodes do (step-0 states
//! and `Ready` on Hello, the step-(k+1) states on tick k), but its states come
//! from the recording, so the recorded traffic does not react to the live
//! vehicles. It runs on the launcher's session, beside the clock, so of
//! [`crate::lifecycle`]'s news it hears only Stop and Error.

use std::sync::Arc;

use anyhow::Context;
use platoon_messages::{codec, topics, Control, Ready, Tick};
use platoon_model::run::RunSpec;
use platoon_model::Kinematics;
use tokio::sync::mpsc;
use zenoh::Session;

use crate::bus::{forward, lockstep_publisher, zerr};
use crate::lifecycle::{News, NodeName, RunEnd, Wants};
use crate::{declare_presence, ClockId, Ended, Follow};

enum Event {
    Tick(Tick, Option<ClockId>),
    Control(Control, Option<ClockId>),
    Malformed,
}

/// Plays vehicles `ids` of `spec` from `steps` (every vehicle's recorded
/// states, step 0 first) in lockstep with the clock.
pub async fn run(
    session: Session,
    spec: Arc<RunSpec>,
    ids: Vec<u32>,
    mut steps: mpsc::Receiver<(u64, Vec<Kinematics>)>,
) -> anyhow::Result<Ended> {
    let run = spec.run.as_str();
    let (events, mut inbox) = mpsc::unbounded_channel();
    let run_id = spec.run.clone();
    let decode =
        move |key: &str, payload: &[u8], from| Some(decode_event(&run_id, key, payload, from));
    let mut follow = Follow::default();
    let _clock = forward(
        &session,
        topics::clock(run),
        None,
        events.clone(),
        decode.clone(),
    )
    .await?;
    let _control = forward(&session, topics::control(run), None, events, decode).await?;
    let mut publishers = Vec::new();
    for &id in &ids {
        publishers.push(lockstep_publisher(&session, topics::vehicle_state(run, id)).await?);
    }
    let _presence = declare_presence(&session, run, &ids).await?;
    let ready = lockstep_publisher(&session, topics::ready(run)).await?;
    let (mut step, mut states) = steps.recv().await.context("the recording has no step 0")?;
    let publish =
        |step: u64, states: Vec<Kinematics>| publish_states(&publishers, &spec, &ids, step, states);
    let mut end = RunEnd::new(Wants::Verdict);
    loop {
        let Some(event) = inbox.recv().await else {
            return Ok(end.closed().ended(Some(step)));
        };
        if let Event::Tick(_, from) | Event::Control(_, from) = &event {
            // Hello comes before any tick of its run: only Hello binds.
            let binds = matches!(event, Event::Control(Control::Hello, _));
            if !follow.admits(binds, *from) {
                tracing::warn!("playback ignored a message from another clock than the run's");
                continue;
            }
        }
        match event {
            Event::Control(Control::Hello, _) if step == 0 => {
                publish(0, states.clone()).await?;
                for &id in &ids {
                    ready
                        .put(codec::encode(&Ready {
                            node: NodeName::Vehicle(id).to_string(),
                        }))
                        .await
                        .map_err(zerr)?;
                }
            }
            Event::Tick(tick, _) if tick.step == step => {
                let Some((next, next_states)) = steps.recv().await else {
                    return Ok(Ended::Aborted(format!("the recording ends at step {step}")));
                };
                (step, states) = (next, next_states);
                publish(step, states.clone()).await?;
            }
            Event::Control(Control::Stop, _) => {
                end.note(News::Stop, tokio::time::Instant::now());
            }
            Event::Control(Control::Error { message }, _) => {
                end.note(News::Error(message), tokio::time::Instant::now());
            }
            Event::Malformed => tracing::warn!("playback ignored a malformed message"),
            _ => {}
        }
        if let Some(verdict) = end.settled(tokio::time::Instant::now()) {
            return Ok(verdict.ended(Some(step)));
        }
    }
}

/// A tick or control message of the run `run`, from the clock `from`.
fn decode_event(run: &str, key: &str, payload: &[u8], from: Option<ClockId>) -> Event {
    if topics::parse(run, key) == Some(topics::Topic::Clock) {
        codec::decode(payload)
            .map(|tick| Event::Tick(tick, from))
            .unwrap_or(Event::Malformed)
    } else {
        codec::decode(payload)
            .map(|control| Event::Control(control, from))
            .unwrap_or(Event::Malformed)
    }
}

/// Publishes the recorded `states` of step `step` of the played vehicles
/// `ids`, each on its publisher.
async fn publish_states(
    publishers: &[zenoh::pubsub::Publisher<'static>],
    spec: &RunSpec,
    ids: &[u32],
    step: u64,
    states: Vec<Kinematics>,
) -> anyhow::Result<()> {
    for (publisher, &id) in publishers.iter().zip(ids) {
        let message = codec::encode(&spec.state_message(id, step, states[id as usize]));
        publisher.put(message).await.map_err(zerr)?;
    }
    Ok(())
}
