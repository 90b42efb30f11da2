//! An external controller in Rust: answers each observation of its
//! vehicles with a command, as `clients/python`'s `drive` does
//! (docs/protocol.md, "Command mode").
//!
//! The run hosts the vehicles' physics; the controller only decides their
//! accelerations. It announces itself with a liveliness token per vehicle
//! (`alive/controller/<id>`), so the clock names it if it dies mid-run.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use platoon_messages::{codec, topics, Command, Control, Observation};
use platoon_model::run::RunSpec;
use tokio::sync::watch;
use zenoh::{Session, Wait};

use crate::bus::{lockstep_publisher, on_departure, on_sample, zerr};
use crate::clock::CONTROLLER;
use crate::{end_once, ClockId, Ended, Follow};

/// How long the controller waits, once the clock's token is gone, for what
/// the clock sent before it left: the token's end can reach the controller
/// ahead of Stop and the last observation (docs/protocol.md, the tokens).
const CLOCK_LEFT_GRACE: Duration = Duration::from_secs(1);

/// Drives vehicles `ids` of `spec`'s run until the run ends: `control` gets
/// every observation (of any of them: its `id` says which) and returns the
/// acceleration to command (m/s², before clamping). It runs on Zenoh's
/// receiving thread: it must not block.
pub async fn drive(
    session: &Session,
    spec: &RunSpec,
    ids: &[u32],
    control: impl FnMut(&Observation) -> f64 + Send + 'static,
) -> anyhow::Result<Ended> {
    let run = spec.run.as_str();
    let last = spec.scenario.steps();
    // The highest step observed: the clock's token may vanish before its
    // Stop arrives, which after the last step is no abort.
    let observed = Arc::new(AtomicU64::new(0));
    let (ended, mut end) = watch::channel(None::<Ended>);
    let finish = move |why: Ended| end_once(&ended, why);
    let mut commands = std::collections::BTreeMap::new();
    for &id in ids {
        commands.insert(
            id,
            lockstep_publisher(session, topics::command(run, id)).await?,
        );
    }
    let control = std::sync::Mutex::new(control);
    let answer = {
        let finish = finish.clone();
        let observed = observed.clone();
        move |key: &str, payload: &[u8]| {
            let observation = match codec::decode::<Observation>(payload) {
                Ok(o) => o,
                Err(e) => return tracing::warn!("ignored a malformed observation on {key}: {e}"),
            };
            let Some(publisher) = commands.get(&observation.id) else {
                return tracing::warn!("ignored an observation of vehicle {}", observation.id);
            };
            observed.fetch_max(observation.step, Ordering::Relaxed);
            let acceleration = match control.lock() {
                Ok(mut control) => control(&observation),
                Err(_) => return,
            };
            let command = Command {
                step: observation.step,
                acceleration,
            };
            if let Err(e) = publisher.put(codec::encode(&command)).wait() {
                finish(Ended::Aborted(format!("publishing a command failed: {e}")));
            }
        }
    };
    let answer = Arc::new(answer);
    let mut subscriptions = Vec::new();
    for &id in ids {
        let answer = answer.clone();
        let key = topics::observation(run, id);
        subscriptions.push(on_sample(session, key, move |k, p, _| answer(k, p)).await?);
    }
    let ends = {
        let finish = finish.clone();
        let follow = Mutex::new(Follow::default());
        move |_: &str, payload: &[u8], from: Option<ClockId>| {
            let Ok(control) = codec::decode::<Control>(payload) else {
                return;
            };
            let binds = control == Control::Hello;
            if !follow.lock().is_ok_and(|mut f| f.admits(binds, from)) {
                return;
            }
            match control {
                Control::Stop => finish(Ended::Stopped),
                Control::Error { message } => finish(Ended::Aborted(message)),
                _ => {}
            }
        }
    };
    subscriptions.push(on_sample(session, topics::control(run), ends).await?);
    let (left, mut clock_left) = watch::channel(false);
    let clock = on_departure(session, topics::alive(run, "clock"), move |_| {
        let _ = left.send(true);
    })
    .await?;
    let mut tokens = Vec::new();
    for &id in ids {
        let token = session
            .liveliness()
            .declare_token(topics::alive(run, &format!("{CONTROLLER}{id}")))
            .await
            .map_err(zerr)
            .context("announcing the controller")?;
        tokens.push(token);
    }
    let mut end_after_clock = end.clone();
    let ended = tokio::select! {
        ended = end.wait_for(Option::is_some) => match ended {
            Ok(ended) => ended.clone().expect("waited for an end"),
            Err(_) => Ended::Aborted("the session closed".into()),
        },
        Ok(_) = clock_left.wait_for(|&left| left) => {
            let waited = end_after_clock.wait_for(Option::is_some);
            match tokio::time::timeout(CLOCK_LEFT_GRACE, waited).await {
                Ok(Ok(ended)) => ended.clone().expect("waited for an end"),
                _ => match observed.load(Ordering::Relaxed) {
                    step if step >= last => Ended::Stopped,
                    step => Ended::Aborted(format!("the clock left the run at step {step}")),
                },
            }
        }
    };
    drop((subscriptions, clock, tokens));
    Ok(ended)
}
