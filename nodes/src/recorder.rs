//! The recorder node: subscribes to the whole run and writes one MCAP file.
//!
//! The Zenoh callback only copies the payload into a channel; an async task
//! sorts out the handshake (it answers Hello once it has every vehicle's
//! step-0 state, records each state once, skips the handshake chatter) and
//! hands the messages to a writer thread, so file I/O never runs on the async
//! threads. On Stop, Error, or the clock leaving, the file is finished.

use std::path::{Path, PathBuf};
use std::sync::mpsc as std_mpsc;

use anyhow::Context;
use platoon_messages::{codec, topics, Control, Ready, Tick, VehicleState};
use platoon_model::run::RunSpec;
use platoon_recordings::RecordingWriter;
use tokio::sync::mpsc;
use zenoh::Session;

use crate::bus::{forward, lockstep_publisher, on_departure, zerr};
use crate::vehicle::Ended;
use crate::RECORDER_NODE;

/// What the recorder wrote.
#[derive(Debug, Clone)]
pub struct RecorderReport {
    pub path: PathBuf,
    pub messages: u64,
    pub malformed: u64,
    pub ended: Ended,
}

/// How long the recorder waits for states still in flight after Stop.
const GRACE: std::time::Duration = std::time::Duration::from_secs(2);

fn grace(period: std::time::Duration) -> tokio::time::Instant {
    tokio::time::Instant::now() + period
}

/// Messages for the writer thread: channel index (vehicles 0..N, then the
/// clock, then control), log time, payload. They travel in batches (all
/// that arrived while the recorder was busy), so the writer thread wakes
/// once per batch rather than once per message.
type Write = Vec<(usize, u64, Vec<u8>)>;

/// Which of the run's topics a sample came on, parsed once in the callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Topic {
    State(u32),
    Clock,
    Control,
    Other,
}

enum Event {
    Sample(Topic, Vec<u8>),
    ClockLeft,
}

/// Records run `spec` into `path` until the run ends.
pub async fn run(
    session: Session,
    spec: std::sync::Arc<RunSpec>,
    path: &Path,
) -> anyhow::Result<RecorderReport> {
    let run = spec.run.as_str();
    let n = spec.roster.ring.vehicles as usize;
    let mut writer = RecordingWriter::create(path, &spec)?;
    // Channels in a fixed order: vehicles, clock, control.
    let mut channels = Vec::with_capacity(n + 2);
    for id in 0..n as u32 {
        channels.push(writer.channel(&topics::vehicle_state(run, id))?);
    }
    channels.push(writer.channel(&topics::clock(run))?);
    channels.push(writer.channel(&topics::control(run))?);
    let (clock_channel, control_channel) = (n, n + 1);
    let (to_writer, writes) = std_mpsc::channel::<Write>();
    let writer_thread = std::thread::Builder::new()
        .name("recorder-writer".into())
        .spawn(move || -> anyhow::Result<u64> {
            let mut writer = writer;
            let mut written = 0u64;
            for batch in writes {
                for (channel, log_time, payload) in batch {
                    writer.write_to(channels[channel], log_time, &payload)?;
                    written += 1;
                }
            }
            writer.finish()?;
            Ok(written)
        })
        .context("starting the recorder's writer thread")?;

    let (events, mut inbox) = mpsc::unbounded_channel();
    let (run_id, clock_key, control_key) =
        (spec.run.clone(), topics::clock(run), topics::control(run));
    let _all = forward(
        &session,
        topics::run_all(run),
        events.clone(),
        move |key, payload| {
            let topic = if let Some(id) = topics::vehicle_of_state_key(&run_id, key) {
                Topic::State(id)
            } else if key == clock_key {
                Topic::Clock
            } else if key == control_key {
                Topic::Control
            } else {
                Topic::Other
            };
            (topic != Topic::Other).then(|| Event::Sample(topic, payload.to_vec()))
        },
    )
    .await?;
    let _clock_watch = on_departure(&session, topics::alive(run, "clock"), move |_| {
        let _ = events.send(Event::ClockLeft);
    })
    .await?;
    let ready = lockstep_publisher(&session, topics::ready(run)).await?;
    let _token = session
        .liveliness()
        .declare_token(topics::alive(run, RECORDER_NODE))
        .await
        .map_err(zerr)?;

    let mut last_step: Vec<Option<u64>> = vec![None; n];
    let mut step_zero = 0usize;
    let mut current_step = 0u64;
    let mut malformed = 0u64;
    let mut batch: Write = Vec::new();
    // Stop can overtake the last states (they reach the clock and the
    // recorder on different threads), so after Stop or Error the recorder
    // keeps listening until every vehicle's last state is in, or a grace
    // period ends.
    let steps = spec.scenario.steps();
    let mut ending: Option<(Ended, tokio::time::Instant)> = None;
    loop {
        if let Some((_, deadline)) = &ending {
            let all_in = last_step.iter().all(|s| *s == Some(steps));
            if all_in || tokio::time::Instant::now() >= *deadline {
                break;
            }
        }
        // Hand over what has gathered whenever the inbox runs dry.
        let event = match inbox.try_recv() {
            Ok(event) => Some(event),
            Err(_) => {
                if !batch.is_empty() {
                    // The writer thread ends only when the sender drops.
                    let _ = to_writer.send(std::mem::take(&mut batch));
                }
                None
            }
        };
        let event = match (event, &ending) {
            (Some(event), _) => Some(event),
            (None, None) => inbox.recv().await,
            (None, Some((_, deadline))) => {
                match tokio::time::timeout_at(*deadline, inbox.recv()).await {
                    Ok(event) => event,
                    Err(_) => break,
                }
            }
        };
        let Some(event) = event else {
            ending.get_or_insert((
                Ended::Aborted("the session closed".into()),
                tokio::time::Instant::now(),
            ));
            break;
        };
        let (topic, payload) = match event {
            Event::Sample(topic, payload) => (topic, payload),
            Event::ClockLeft => {
                ending.get_or_insert((
                    Ended::Aborted("the clock left the run".into()),
                    grace(GRACE),
                ));
                continue;
            }
        };
        match topic {
            Topic::Control => match codec::decode::<Control>(&payload) {
                Ok(Control::Hello) => {
                    if step_zero == n {
                        ready
                            .put(codec::encode(&Ready {
                                node: RECORDER_NODE.into(),
                            }))
                            .await
                            .map_err(zerr)?;
                    }
                }
                Ok(control) => {
                    batch.push((control_channel, spec.log_time(current_step), payload));
                    match control {
                        Control::Stop => ending = Some((Ended::Stopped, grace(GRACE))),
                        Control::Error { message } => {
                            ending = Some((Ended::Aborted(message), grace(GRACE / 10)))
                        }
                        _ => {}
                    }
                }
                Err(e) => {
                    malformed += 1;
                    tracing::warn!("recorder ignored a malformed control message: {e}");
                }
            },
            Topic::Clock => match codec::decode::<Tick>(&payload) {
                Ok(tick) => batch.push((clock_channel, spec.log_time(tick.step), payload)),
                Err(e) => {
                    malformed += 1;
                    tracing::warn!("recorder ignored a malformed tick: {e}");
                }
            },
            Topic::State(id) => match codec::decode::<VehicleState>(&payload) {
                Ok(state) if state.id == id && (id as usize) < n => {
                    let last = &mut last_step[state.id as usize];
                    if last.is_none_or(|l| state.step > l) {
                        if last.is_none() {
                            step_zero += 1;
                        }
                        *last = Some(state.step);
                        current_step = current_step.max(state.step);
                        batch.push((id as usize, spec.log_time(state.step), payload));
                    }
                }
                Ok(_) | Err(_) => {
                    malformed += 1;
                    tracing::warn!("recorder ignored a malformed state of vehicle {id}");
                }
            },
            Topic::Other => {}
        }
    }
    let ended = ending.map_or(Ended::Aborted("the session closed".into()), |(ended, _)| {
        ended
    });
    if !batch.is_empty() {
        let _ = to_writer.send(batch);
    }
    drop(to_writer);
    let messages = writer_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the recorder's writer thread panicked"))??;
    Ok(RecorderReport {
        path: path.to_path_buf(),
        messages,
        malformed,
        ended,
    })
}
