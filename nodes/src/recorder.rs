//! The recorder node: subscribes to the whole run and writes one MCAP file.
//!
//! Like the vehicles, the recorder works inside Zenoh's callback: a
//! [`Recorder`] behind a mutex sorts out the handshake (it answers Hello once
//! it has every vehicle's step-0 state), records each state once, skips the
//! handshake chatter, and gathers the messages of many steps in one buffer.
//! At the tick that ends a step, once the buffer holds [`BATCH_BYTES`], it
//! goes to a writer thread, so file I/O and compression never run on the
//! async threads, and the writer wakes about every 100 steps of the README's
//! run rather than at every step. (Handing every
//! message to a task instead woke a thread per message: in `tasks` that
//! halved the lockstep's rate.) On Stop, Error, or the clock leaving,
//! the file is finished once every vehicle's last state is in, or after a
//! grace period; a stopped run whose last states never came is then
//! reported as aborted, naming them, never as complete.

use std::ops::Range;
use std::path::PathBuf;
use std::sync::mpsc as std_mpsc;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use platoon_messages::topics::{self, Topic};
use platoon_messages::{codec, Control, Ready, Tick, VehicleState};
use platoon_model::run::RunSpec;
use platoon_recordings::writer::Channel;
use platoon_recordings::{RecordingError, RecordingWriter};
use tokio::sync::{oneshot, watch};
use zenoh::pubsub::Publisher;
use zenoh::{Session, Wait};

use crate::bus::{lockstep_publisher, on_departure, on_sample_and_local, zerr, LocalStates};
use crate::lifecycle::{self, News, NodeName, RunEnd, Wants};
use crate::{ClockId, Ended, Follow, Malformed};

/// What the recorder wrote.
#[derive(Debug, Clone)]
pub struct RecorderReport {
    /// The recording.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Malformed payloads ignored.
    pub malformed: u64,
    /// How the run ended.
    pub ended: Ended,
}

/// How many payload bytes the recorder gathers before it hands them to
/// the writer thread, at the tick that ends a step: a wake-up of the writer
/// at every step (20 000 a second in the README's run) cost the lockstep's
/// thread more than the writing, which goes a chunk at a time anyway. The
/// rest is handed over at Stop, Error or the end.
const BATCH_BYTES: usize = 256 << 10;

/// How many batches may wait for the writer thread: a writer that falls
/// this far behind (it yields to the lockstep, see
/// [`lower_this_threads_priority`]) holds the recorder back rather than
/// letting the run's states pile up in memory (about 28 MiB in the README's
/// run, where a batch is 256 KiB of payload and its records; 50 MiB at
/// 10 000 vehicles, where a batch is one step).
const WRITER_QUEUE: usize = 64;

/// Messages for the writer thread, their payloads in one buffer.
#[derive(Debug, Default)]
struct Batch {
    /// Channel, log time, and the payload's bytes in `bytes`.
    records: Vec<(Channel, u64, Range<usize>)>,
    bytes: Vec<u8>,
}

impl Batch {
    fn push(&mut self, channel: Channel, log_time: u64, payload: &[u8]) {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(payload);
        self.records
            .push((channel, log_time, start..self.bytes.len()));
    }

    fn clear(&mut self) {
        self.records.clear();
        self.bytes.clear();
    }
}

/// The recorder's bookkeeping, free of I/O: messages in, batches out.
struct Recorder {
    spec: Arc<RunSpec>,
    run: String,
    /// The last recorded step of each vehicle.
    last_step: Vec<Option<u64>>,
    /// Vehicles with a step-0 state, and with the last step's.
    started: usize,
    finished: usize,
    current_step: u64,
    /// The last tick recorded.
    last_tick: Option<u64>,
    malformed: Malformed,
    /// The run's clock ([`Follow`]).
    follow: Follow,
    batch: Batch,
    /// Where batches go; taken when the recording is finished.
    to_writer: Option<std_mpsc::SyncSender<Batch>>,
    /// Written batches coming back for reuse: the writer thread would
    /// otherwise free, on its thread, what this one allocates.
    spare: std_mpsc::Receiver<Batch>,
}

/// What the recorder answers to one message.
#[derive(Debug, Default, PartialEq)]
struct Answer {
    /// Tell the clock the recorder is ready.
    ready: bool,
    /// News of the end: Stop, Error, or every last state in.
    news: Option<News>,
}

impl Recorder {
    fn new(
        spec: Arc<RunSpec>,
        to_writer: std_mpsc::SyncSender<Batch>,
        spare: std_mpsc::Receiver<Batch>,
    ) -> Recorder {
        let n = spec.roster.ring.vehicles as usize;
        Recorder {
            run: spec.run.clone(),
            last_step: vec![None; n],
            started: 0,
            finished: 0,
            current_step: 0,
            last_tick: None,
            malformed: Malformed::default(),
            follow: Follow::default(),
            batch: Batch::default(),
            to_writer: Some(to_writer),
            spare,
            spec,
        }
    }

    fn vehicles(&self) -> usize {
        self.last_step.len()
    }

    /// Which of the run's channels a sample's key is, if any.
    fn channel(&self, key: &str) -> Option<Channel> {
        match topics::parse(&self.run, key)? {
            Topic::State(id) => Some(Channel::State(id)),
            Topic::Clock => Some(Channel::Clock),
            Topic::Control => Some(Channel::Control),
            _ => None,
        }
    }

    fn handle(&mut self, key: &str, payload: &[u8], from: Option<ClockId>) -> Answer {
        match self.channel(key) {
            Some(Channel::Control) => match codec::decode::<Control>(payload) {
                Ok(control) if self.follow.admits(control == Control::Hello, from) => {
                    return self.control(control, payload)
                }
                Ok(_) => self.foreign(key),
                Err(e) => self.malformed.note("the recorder", key, &e),
            },
            Some(Channel::Clock) => match codec::decode::<Tick>(payload) {
                Ok(_) if !self.follow.admits(true, from) => self.foreign(key),
                Ok(tick) if self.tick_due(tick.step) => {
                    self.last_tick = Some(tick.step);
                    let log_time = self.spec.log_time(tick.step);
                    self.batch.push(Channel::Clock, log_time, payload);
                    if self.batch.bytes.len() >= BATCH_BYTES {
                        self.hand_over();
                    }
                }
                Ok(tick) => {
                    let what = format!(
                        "a tick for step {}, outside the lockstep's window",
                        tick.step
                    );
                    self.malformed.note("the recorder", key, &what)
                }
                Err(e) => self.malformed.note("the recorder", key, &e),
            },
            Some(Channel::State(id)) => match codec::decode::<VehicleState>(payload) {
                Ok(state) if state.id == id && (id as usize) < self.vehicles() => {
                    return self.state(state, payload)
                }
                Ok(_) | Err(_) => {
                    let what = format!("not a state of vehicle {id}");
                    self.malformed.note("the recorder", key, &what)
                }
            },
            None => {}
        }
        Answer::default()
    }

    /// Notes a tick or control message from another clock than the run's.
    fn foreign(&mut self, key: &str) {
        let what = "a message from another clock than the run's";
        self.malformed.note("the recorder", key, &what)
    }

    /// Hello is answered (once every step-0 state is in), not recorded; the
    /// rest is recorded, and Stop or Error starts the ending.
    fn control(&mut self, control: Control, payload: &[u8]) -> Answer {
        let n = self.vehicles();
        let news = match control {
            Control::Hello => {
                return Answer {
                    ready: self.started == n,
                    news: None,
                }
            }
            Control::Stop => Some(News::Stop),
            Control::Error { message } => Some(News::Error(message)),
            Control::Start { .. } => None,
        };
        let log_time = self.spec.log_time(self.current_step);
        self.batch.push(Channel::Control, log_time, payload);
        self.hand_over();
        Answer { ready: false, news }
    }

    /// Records each vehicle's state of a step once (vehicles repeat their
    /// step-0 state at every Hello); the last step's of every vehicle means
    /// all are in.
    fn state(&mut self, state: VehicleState, payload: &[u8]) -> Answer {
        let last = self.last_step[state.id as usize];
        if last.is_some_and(|l| state.step <= l) {
            return Answer::default();
        }
        // Each vehicle's next step, or a first state no later than the
        // clock allows: anything else no node of the run sent.
        let due = match (last, self.last_tick) {
            (Some(l), _) => state.step == l + 1,
            (None, tick) => state.step <= tick.map_or(0, |t| t + 1),
        };
        if !due || state.step > self.spec.scenario.steps() {
            let what = format!(
                "a state of vehicle {} for step {}, outside the lockstep's window",
                state.id, state.step
            );
            self.malformed.note("the recorder", "state", &what);
            return Answer::default();
        }
        let last = &mut self.last_step[state.id as usize];
        self.started += usize::from(last.is_none());
        *last = Some(state.step);
        self.current_step = self.current_step.max(state.step);
        let log_time = self.spec.log_time(state.step);
        self.batch.push(Channel::State(state.id), log_time, payload);
        if state.step == self.spec.scenario.steps() {
            self.finished += 1;
        }
        let all_in = state.step == self.spec.scenario.steps() && self.finished == self.vehicles();
        Answer {
            ready: false,
            news: all_in.then_some(News::AllIn),
        }
    }

    /// The tick the lockstep sends next: the one after the last recorded
    /// (any before the last step, for a recorder that came late).
    fn tick_due(&self, step: u64) -> bool {
        step < self.spec.scenario.steps() && self.last_tick.is_none_or(|t| step == t + 1)
    }

    /// Vehicles whose last state is not in (at most ten named), if any.
    fn missing_last_states(&self) -> Option<String> {
        let last = self.spec.scenario.steps();
        let missing: Vec<usize> = (0..self.vehicles())
            .filter(|&id| self.last_step[id] != Some(last))
            .collect();
        if missing.is_empty() {
            return None;
        }
        let named: Vec<String> = missing.iter().take(10).map(usize::to_string).collect();
        let more = missing.len().saturating_sub(10);
        let more = if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        };
        Some(format!(
            "the last state (step {last}) of vehicle(s) {}{more} never came",
            named.join(", ")
        ))
    }

    /// Sends what has gathered to the writer thread.
    fn hand_over(&mut self) {
        if self.batch.records.is_empty() {
            return;
        }
        let fresh = self.spare.try_recv().unwrap_or_default();
        let batch = std::mem::replace(&mut self.batch, fresh);
        if let Some(to_writer) = &self.to_writer {
            // Waits only while WRITER_QUEUE batches are ahead. The writer
            // thread ends only when the sender drops (or a write failed).
            let _ = to_writer.send(batch);
        }
    }

    /// Hands over the last batch and lets the writer thread finish.
    fn finish(&mut self) {
        self.hand_over();
        self.to_writer = None;
    }
}

/// The recorder on the bus.
struct Node {
    recorder: Arc<Mutex<Recorder>>,
    ready: Publisher<'static>,
    ready_message: Vec<u8>,
    end: watch::Sender<RunEnd>,
}

impl Node {
    fn deliver(&self, key: &str, payload: &[u8], from: Option<ClockId>) {
        // Poisoned: a step panicked (reported once, in `bus`); stay silent.
        let Ok(mut recorder) = self.recorder.lock() else {
            return;
        };
        let answer = recorder.handle(key, payload, from);
        drop(recorder);
        if answer.ready {
            if let Err(e) = self.ready.put(self.ready_message.clone()).wait() {
                tracing::warn!("the recorder could not answer Hello: {e}");
            }
        }
        if let Some(news) = answer.news {
            lifecycle::tell(&self.end, news);
        }
    }
}

/// The writer thread and the ends the recorder holds.
struct WriterThread {
    batches: std_mpsc::SyncSender<Batch>,
    spare: std_mpsc::Receiver<Batch>,
    /// Resolves when the thread ends before it is told to: a failed write.
    failed: oneshot::Receiver<()>,
    thread: std::thread::JoinHandle<Result<u64, RecordingError>>,
}

/// The writer thread: it writes the batches it is sent, sends them back
/// for reuse, and finishes the file once the sender is gone. At the first
/// failed write (a full disk) it stops, says so on `failed`, and returns
/// the error; the file then holds what was written before.
fn spawn_writer(mut writer: RecordingWriter) -> anyhow::Result<WriterThread> {
    let (to_writer, batches) = std_mpsc::sync_channel::<Batch>(WRITER_QUEUE);
    let (to_reuse, spare) = std_mpsc::channel::<Batch>();
    let (failure, failed) = oneshot::channel();
    let thread = std::thread::Builder::new()
        .name("recorder-writer".into())
        .spawn(move || {
            lower_this_threads_priority();
            let mut written = 0u64;
            let mut write = |batch: &Batch| -> Result<(), RecordingError> {
                for (channel, log_time, bytes) in batch.records.iter() {
                    writer.write(*channel, *log_time, &batch.bytes[bytes.clone()])?;
                    written += 1;
                }
                Ok(())
            };
            for mut batch in batches {
                if let Err(e) = write(&batch) {
                    let _ = failure.send(());
                    return Err(e);
                }
                batch.clear();
                // Gone only once the recording is finished.
                let _ = to_reuse.send(batch);
            }
            writer.finish()?;
            Ok(written)
        })
        .context("starting the recorder's writer thread")?;
    Ok(WriterThread {
        batches: to_writer,
        spare,
        failed,
        thread,
    })
}

/// Makes the calling thread (the writer) background work: the lockstep
/// sets the run's pace, and when something else on the machine wants a
/// core too (a browser drawing the view, say), the writer is the one to
/// wait, not the lockstep's thread. It still gets every core's idle time,
/// which is all it needs (about 0.6 of a core in the README's run);
/// [`WRITER_QUEUE`] bounds how far it may fall behind.
fn lower_this_threads_priority() {
    // Linux's nice value is per thread, and nice(3) changes the calling
    // thread's: 10 above the process's (at most 19).
    #[cfg(target_os = "linux")]
    // SAFETY: nice(3) takes an increment and touches no memory.
    unsafe {
        libc::nice(10);
    }
}

/// Waits for the run's end (or `cancel`), then by [`lifecycle`]'s rule
/// until every vehicle's last state is in; how the run ended.
async fn wait_for_end(
    news: &mut watch::Receiver<RunEnd>,
    cancel: impl std::future::Future<Output = String>,
    writer_failed: &mut oneshot::Receiver<()>,
) -> Ended {
    tokio::select! {
        begun = news.wait_for(RunEnd::begun) => if begun.is_err() {
            return Ended::Aborted(lifecycle::SESSION_CLOSED.into());
        },
        why = cancel => return Ended::Aborted(format!("interrupted by {why}")),
        // The writer thread's error says what failed.
        _ = writer_failed => return Ended::Aborted("the recording could not be written".into()),
    };
    lifecycle::settle(news).await.ended(None)
}

/// Records run `spec` into `writer` (created first, so that a path that
/// cannot be written fails before the run starts) until the run ends,
/// hearing the states of the hosts on `session` through `local` if they
/// deliver there; `cancel` (a signal to a recorder started by hand, whose
/// name it gives) finishes the file at once.
pub async fn run(
    session: Session,
    local: Option<LocalStates>,
    spec: Arc<RunSpec>,
    writer: RecordingWriter,
    cancel: impl std::future::Future<Output = String>,
) -> anyhow::Result<RecorderReport> {
    let run = spec.run.clone();
    let path = writer.path().to_path_buf();
    let WriterThread {
        batches,
        spare,
        mut failed,
        thread: writer_thread,
    } = spawn_writer(writer)?;
    let recorder = Arc::new(Mutex::new(Recorder::new(spec.clone(), batches, spare)));
    let (end, mut news) = watch::channel(RunEnd::new(Wants::LastStep));
    let node = Arc::new(Node {
        recorder: recorder.clone(),
        ready: lockstep_publisher(&session, topics::ready(&run)).await?,
        ready_message: codec::encode(&Ready {
            node: NodeName::Recorder.to_string(),
        }),
        end,
    });
    let all = {
        let node = node.clone();
        on_sample_and_local(
            &session,
            topics::run_all(&run),
            local.as_ref(),
            move |key, payload, from| node.deliver(key, payload, from),
        )
        .await?
    };
    let clock_watch = {
        let node = node.clone();
        on_departure(&session, NodeName::Clock.key(&run), move |_| {
            lifecycle::tell(&node.end, News::ClockLeft)
        })
        .await?
    };
    // Only the callbacks hold the node now: when the session closes and drops
    // them, the news channel closes too.
    drop(node);
    let token = session
        .liveliness()
        .declare_token(NodeName::Recorder.key(&run))
        .await
        .map_err(zerr)?;

    let ended = wait_for_end(&mut news, cancel, &mut failed).await;
    drop(all);
    drop(clock_watch);
    // The clock waits for this before it closes: it may be what routes
    // the last states here.
    drop(token);
    let (ended, malformed) = {
        // Even after a panicked step, finish what was gathered.
        let mut recorder = recorder
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        recorder.finish();
        // A stopped run whose last states never came is not complete.
        let ended = match (ended, recorder.missing_last_states()) {
            (Ended::Stopped, Some(missing)) => Ended::Aborted(missing),
            (ended, _) => ended,
        };
        (ended, recorder.malformed.total())
    };
    let messages = tokio::task::spawn_blocking(move || writer_thread.join())
        .await
        .context("waiting for the recorder's writer thread")?
        .map_err(|_| anyhow::anyhow!("the recorder's writer thread panicked"))?
        .map_err(|e| anyhow::Error::new(e).context("the recording stopped"))?;
    Ok(RecorderReport {
        path,
        messages,
        malformed,
        ended,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lifecycle::Verdict;

    /// The run's clock in these tests.
    const CLOCK: Option<ClockId> = Some([7; 16]);
    use platoon_model::scenario::Scenario;
    use platoon_model::Kinematics;

    #[cfg(target_os = "linux")]
    #[test]
    fn the_writer_lowers_its_own_threads_priority_only() {
        fn nice() -> i64 {
            let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
            // Field 19, the nice value; fields 3 on follow the command's ")".
            let fields = &stat[stat.rfind(')').unwrap() + 2..];
            fields.split(' ').nth(16).unwrap().parse().unwrap()
        }
        let before = nice();
        let writer = std::thread::spawn(|| {
            lower_this_threads_priority();
            nice()
        });
        assert_eq!(writer.join().unwrap(), (before + 10).min(19));
        assert_eq!(nice(), before, "the other threads keep theirs");
    }

    /// Three vehicles, two steps.
    fn recorder() -> (Recorder, std_mpsc::Receiver<Batch>) {
        let scenario = Scenario {
            vehicles: Some(3),
            duration: 0.2,
            warmup: 0.0,
            ..Scenario::default()
        };
        scenario.validate().unwrap();
        assert_eq!(scenario.steps(), 2);
        let spec = Arc::new(RunSpec::new("r", scenario, ""));
        let (to_writer, batches) = std_mpsc::sync_channel(WRITER_QUEUE);
        let (_, spare) = std_mpsc::channel();
        (Recorder::new(spec, to_writer, spare), batches)
    }

    fn state(recorder: &Recorder, id: u32, step: u64) -> (String, Vec<u8>) {
        let at = Kinematics {
            x: id as f64,
            v: 1.0,
            a: 0.0,
        };
        let message = recorder.spec.state_message(id, step, at);
        (topics::vehicle_state("r", id), codec::encode(&message))
    }

    fn control(message: Control) -> (String, Vec<u8>) {
        (topics::control("r"), codec::encode(&message))
    }

    #[test]
    fn answers_hello_once_it_holds_every_step_zero_state_and_records_each_state_once() {
        let (mut r, batches) = recorder();
        let (hello_key, hello) = control(Control::Hello);
        assert!(!r.handle(&hello_key, &hello, CLOCK).ready);
        let zero: Vec<_> = (0..3).map(|id| state(&r, id, 0)).collect();
        for (key, payload) in &zero {
            assert_eq!(r.handle(key, payload, CLOCK), Answer::default());
        }
        // A repeated step-0 state (vehicles answer every Hello) is not recorded again.
        r.handle(&zero[1].0, &zero[1].1, CLOCK);
        assert!(r.handle(&hello_key, &hello, CLOCK).ready);
        // The messages wait in the buffer (far from full) until the end.
        let tick = codec::encode(&Tick { step: 0, t: 0.0 });
        r.handle(&topics::clock("r"), &tick, CLOCK);
        assert!(batches.try_recv().is_err());
        // Garbage and a state on the wrong vehicle's key are counted, not recorded.
        r.handle(&topics::clock("r"), &[1, 2, 3], CLOCK);
        r.handle(&zero[0].0, &zero[1].1, CLOCK);
        assert_eq!(r.malformed.total(), 2);
        // The end hands them over, payloads byte for byte.
        r.finish();
        let batch = batches.try_recv().expect("a batch at the end");
        let written: Vec<(Channel, &[u8])> = batch
            .records
            .iter()
            .map(|(channel, _, bytes)| (*channel, &batch.bytes[bytes.clone()]))
            .collect();
        let expected: Vec<(Channel, &[u8])> = vec![
            (Channel::State(0), &zero[0].1),
            (Channel::State(1), &zero[1].1),
            (Channel::State(2), &zero[2].1),
            (Channel::Clock, &tick),
        ];
        assert_eq!(written, expected);
        assert!(batches.try_recv().is_err());
    }

    #[test]
    fn a_full_buffer_goes_to_the_writer_at_the_tick_that_ends_its_step() {
        let (mut r, batches) = recorder();
        // The tick of step 0 checks the buffer; fill it past the mark first
        // (the recorder keeps what any step brings: here one state).
        let (key, payload) = state(&r, 0, 0);
        r.handle(&key, &payload, CLOCK);
        r.batch.bytes.resize(BATCH_BYTES, 0);
        assert!(batches.try_recv().is_err());
        let tick = codec::encode(&Tick { step: 0, t: 0.0 });
        r.handle(&topics::clock("r"), &tick, CLOCK);
        let batch = batches.try_recv().expect("a batch at the tick");
        let channels: Vec<Channel> = batch.records.iter().map(|r| r.0).collect();
        assert_eq!(channels, [Channel::State(0), Channel::Clock]);
        assert!(r.batch.records.is_empty());
    }

    #[test]
    fn states_and_ticks_outside_the_lockstep_are_counted_not_recorded() {
        let (mut r, batches) = recorder();
        let clock = topics::clock("r");
        let tick = |step| codec::encode(&Tick { step, t: 0.0 });
        for id in 0..3 {
            let (key, payload) = state(&r, id, 0);
            r.handle(&key, &payload, CLOCK);
        }
        // A forged far-future state and far-future or repeated ticks.
        let (key, payload) = state(&r, 1, u64::MAX);
        r.handle(&key, &payload, CLOCK);
        r.handle(&clock, &tick(0), CLOCK);
        r.handle(&clock, &tick(0), CLOCK);
        r.handle(&clock, &tick(7), CLOCK);
        let (key, payload) = state(&r, 2, 2);
        r.handle(&key, &payload, CLOCK);
        assert_eq!(r.malformed.total(), 4);
        // The next step of each vehicle and the next tick are recorded.
        let (key, payload) = state(&r, 2, 1);
        r.handle(&key, &payload, CLOCK);
        r.handle(&clock, &tick(1), CLOCK);
        r.finish();
        let records: usize = batches.iter().map(|b| b.records.len()).sum();
        assert_eq!(records, 3 + 1 + 1 + 1);
    }

    /// The news of the end `answers` bring, noted at one moment.
    fn noted(end: &mut RunEnd, now: tokio::time::Instant, answer: Answer) {
        if let Some(news) = answer.news {
            end.note(news, now);
        }
    }

    #[test]
    fn stop_waits_for_the_last_states() {
        let (mut r, batches) = recorder();
        let now = tokio::time::Instant::now();
        let mut end = RunEnd::new(Wants::LastStep);
        // A recorder that came late: the last tick, then the last states.
        r.handle(
            &topics::clock("r"),
            &codec::encode(&Tick { step: 1, t: 0.1 }),
            CLOCK,
        );
        for id in 0..2 {
            let (key, payload) = state(&r, id, 2);
            assert_eq!(r.handle(&key, &payload, CLOCK).news, None);
        }
        let (key, stop) = control(Control::Stop);
        let stopping = r.handle(&key, &stop, CLOCK);
        assert_eq!(stopping.news, Some(News::Stop));
        noted(&mut end, now, stopping);
        assert!(end.begun());
        assert_eq!(end.settled(now), None, "the last state is awaited");
        // Were the grace period over now, the run would not be complete.
        assert_eq!(
            r.missing_last_states().as_deref(),
            Some("the last state (step 2) of vehicle(s) 2 never came")
        );
        let (key, last) = state(&r, 2, 2);
        let all_in = r.handle(&key, &last, CLOCK);
        assert_eq!(all_in.news, Some(News::AllIn), "the last state is news");
        noted(&mut end, now, all_in);
        assert_eq!(r.missing_last_states(), None);
        assert_eq!(end.settled(now), Some(Verdict::Complete { all_in: true }));
        r.finish();
        let count: usize = batches.iter().map(|b| b.records.len()).sum();
        assert_eq!(count, 5);
    }

    #[test]
    fn the_clock_leaving_before_the_last_states_is_no_abort_once_they_come() {
        // The token vanishing overtook Stop and the last states (seen with
        // recorders started by hand): the run is complete all the same.
        let (mut r, _batches) = recorder();
        let now = tokio::time::Instant::now();
        let mut end = RunEnd::new(Wants::LastStep);
        end.note(News::ClockLeft, now);
        assert_eq!(end.deadline(), Some(now + lifecycle::GRACE));
        let aborted = Ended::Aborted("the clock left the run".into());
        let at_the_deadline = |end: &RunEnd| end.settled(now + lifecycle::GRACE).unwrap();
        assert_eq!(at_the_deadline(&end).ended(None), aborted);
        r.handle(
            &topics::clock("r"),
            &codec::encode(&Tick { step: 1, t: 0.1 }),
            CLOCK,
        );
        for id in 0..3 {
            let (key, payload) = state(&r, id, 2);
            noted(&mut end, now, r.handle(&key, &payload, CLOCK));
        }
        assert_eq!(end.settled(now).unwrap().ended(None), Ended::Stopped);
        // A late Stop changes nothing; an Error would have said so.
        let (key, stop) = control(Control::Stop);
        noted(&mut end, now, r.handle(&key, &stop, CLOCK));
        assert_eq!(end.settled(now).unwrap().ended(None), Ended::Stopped);
        let mut failed = RunEnd::new(Wants::LastStep);
        failed.note(News::ClockLeft, now);
        let (key, error) = control(Control::Error {
            message: "step 7: no state".into(),
        });
        noted(&mut failed, now, r.handle(&key, &error, CLOCK));
        assert_eq!(
            at_the_deadline(&failed).ended(None),
            Ended::Aborted("step 7: no state".into())
        );
    }
}
