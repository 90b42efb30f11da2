//! An external controller in Rust: answers each observation of its
//! vehicles with a command, as `clients/python`'s `drive` does
//! (docs/protocol.md, "Command mode").
//!
//! The run hosts the vehicles' physics; the controller only decides their
//! accelerations. It announces itself with a liveliness token per vehicle
//! (`alive/controller/<id>`), so the clock names it if it dies mid-run.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::Context;
use platoon_messages::{codec, topics, Command, Control, Observation};
use platoon_model::run::RunSpec;
use tokio::sync::watch;
use zenoh::{Session, Wait};

use crate::bus::{lockstep_publisher, on_departure, on_sample, zerr};
use crate::lifecycle::{self, News, NodeName, RunEnd, Wants};
use crate::{ClockId, Ended, Follow};

/// Drives vehicles `ids` of `spec`'s run until the run ends: `control` gets
/// every observation (of any of them: its `id` says which) and returns the
/// acceleration to command (m/s², before clamping). It runs on Zenoh's
/// receiving thread: it must not block. The run is over by
/// [`lifecycle`]'s rule; its last step is in once a vehicle of the
/// controller's has been observed at it.
pub async fn drive(
    session: &Session,
    spec: &RunSpec,
    ids: &[u32],
    control: impl FnMut(&Observation) -> f64 + Send + 'static,
) -> anyhow::Result<Ended> {
    let run = spec.run.as_str();
    let last = spec.scenario.steps();
    // The highest step observed, to name where a clock that left did.
    let observed = Arc::new(AtomicU64::new(0));
    let (end, mut news) = watch::channel(RunEnd::new(Wants::Verdict));
    let end = Arc::new(end);
    let tell = move |news: News| lifecycle::tell(&end, news);
    let mut commands = std::collections::BTreeMap::new();
    for &id in ids {
        commands.insert(
            id,
            lockstep_publisher(session, topics::command(run, id)).await?,
        );
    }
    let control = std::sync::Mutex::new(control);
    let answer = {
        let tell = tell.clone();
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
            if observation.step >= last {
                tell(News::AllIn);
            }
            let acceleration = match control.lock() {
                Ok(mut control) => control(&observation),
                Err(_) => return,
            };
            let command = Command {
                step: observation.step,
                acceleration,
            };
            if let Err(e) = publisher.put(codec::encode(&command)).wait() {
                tell(News::Failed(format!("publishing a command failed: {e}")));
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
    let ends = run_control(tell.clone());
    subscriptions.push(on_sample(session, topics::control(run), ends).await?);
    let clock = on_departure(session, NodeName::Clock.key(run), move |_| {
        tell(News::ClockLeft)
    })
    .await?;
    let mut tokens = Vec::new();
    for &id in ids {
        let token = session
            .liveliness()
            .declare_token(NodeName::Controller(id).key(run))
            .await
            .map_err(zerr)
            .context("announcing the controller")?;
        tokens.push(token);
    }
    let verdict = lifecycle::settle(&mut news).await;
    let ended = verdict.ended(Some(observed.load(Ordering::Relaxed)));
    drop((subscriptions, clock, tokens));
    Ok(ended)
}

/// Hears the run's control messages from the clock it follows
/// ([`Follow`]: its first Hello binds) and tells Stop and Error.
fn run_control(
    tell: impl Fn(News) + Send + Sync + 'static,
) -> impl Fn(&str, &[u8], Option<ClockId>) + Send + Sync + 'static {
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
            Control::Stop => tell(News::Stop),
            Control::Error { message } => tell(News::Error(message)),
            _ => {}
        }
    }
}
