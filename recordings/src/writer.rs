//! Writing a recording: the one layout that `run --record` and the recorder
//! node both write.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use platoon_messages::{codec, topics, Control, Tick};
use platoon_model::engine::{self, Summary};
use platoon_model::run::RunSpec;

use crate::{Kind, RecordingError, FORMAT_VERSION};

/// Creates `path` for writing, with its folder; a path that cannot be
/// created is the user's [`RecordingError::Create`].
pub(crate) fn create_file(path: &Path) -> Result<BufWriter<File>, RecordingError> {
    let create = |reason| RecordingError::Create {
        path: path.display().to_string(),
        reason,
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(create)?;
    }
    let file = File::create(path).map_err(create)?;
    Ok(BufWriter::with_capacity(1 << 20, file))
}

/// Starts an MCAP stream (zstd chunks) whose first record is the `platoon`
/// metadata of `spec`; `format_version` marks a recording this crate reads.
pub(crate) fn create_mcap<W: Write + Seek>(
    out: W,
    spec: &RunSpec,
    format_version: Option<u32>,
) -> Result<Writer<W>, mcap::McapError> {
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .compression_level(1)
        // A message index per channel and chunk: with a channel per vehicle
        // that was one record per message, which tripled the writer's time
        // and made files 5 times larger. Readers read chunks in order.
        .emit_message_indexes(false)
        .profile("platoon")
        .library(concat!("platoon/", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let mut metadata = BTreeMap::new();
    if let Some(version) = format_version {
        metadata.insert("format_version".to_string(), version.to_string());
    }
    metadata.insert("run".to_string(), spec.run.clone());
    metadata.insert(
        "scenario".to_string(),
        serde_json::to_string(&spec.scenario).expect("serialisable"),
    );
    metadata.insert(
        "roster".to_string(),
        serde_json::to_string(&spec.roster).expect("serialisable"),
    );
    writer.write_metadata(&Metadata {
        name: "platoon".into(),
        metadata,
    })?;
    Ok(writer)
}

/// A failed write of `path` at `step`, with the operating system's cause
/// when the file system refused it.
fn write_error(path: &Path, reason: mcap::McapError, step: u64) -> RecordingError {
    let path = path.display().to_string();
    match reason {
        mcap::McapError::Io(reason) => RecordingError::WriteFailed { path, step, reason },
        reason => RecordingError::Mcap { path, reason },
    }
}

/// One of a run's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `platoon/<run>/vehicle/<id>/state`.
    State(u32),
    /// `platoon/<run>/clock`.
    Clock,
    /// `platoon/<run>/control`.
    Control,
}

/// An open recording of one run, its channels laid out at creation: every
/// vehicle's state in id order, then the clock, then control. Dropping it
/// without [`finish`](Self::finish) still closes the stream properly (the
/// mcap writer finishes on drop).
pub struct RecordingWriter<W: Write + Seek = BufWriter<File>> {
    file: PathBuf,
    writer: Writer<W>,
    /// Channel ids: the vehicles', then the clock's and control's.
    channels: Vec<u16>,
    sequence: u32,
    /// Step length (s), to name the step of a failed write.
    dt: f64,
    /// The log time of the last message written.
    last_time: u64,
}

impl RecordingWriter {
    /// Creates the file (and its folder) and writes the run's metadata,
    /// launch file and channels.
    pub fn create(path: &Path, spec: &RunSpec) -> Result<RecordingWriter, RecordingError> {
        RecordingWriter::new(create_file(path)?, path, spec)
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// A recording of `spec` into `out`; `path` names it in errors.
    pub fn new(out: W, path: &Path, spec: &RunSpec) -> Result<RecordingWriter<W>, RecordingError> {
        let mcap = |reason| write_error(path, reason, 0);
        let mut writer = create_mcap(out, spec, Some(FORMAT_VERSION)).map_err(mcap)?;
        writer
            .attach(&Attachment {
                log_time: 0,
                create_time: 0,
                name: "launch.toml".into(),
                media_type: "application/toml".into(),
                data: spec.launch_file.as_bytes().into(),
            })
            .map_err(mcap)?;
        let run = spec.run.as_str();
        let mut schemas = BTreeMap::new();
        let mut channels = Vec::with_capacity(spec.roster.ring.vehicles as usize + 2);
        let topics = (0..spec.roster.ring.vehicles)
            .map(|id| (Kind::State, topics::vehicle_state(run, id)))
            .chain([
                (Kind::Tick, topics::clock(run)),
                (Kind::Control, topics::control(run)),
            ]);
        for (kind, topic) in topics {
            let schema = match schemas.get(&kind.schema_name()) {
                Some(&id) => id,
                None => {
                    let layout = kind.layout().as_bytes();
                    let id = writer
                        .add_schema(kind.schema_name(), "platoon-layout", layout)
                        .map_err(mcap)?;
                    schemas.insert(kind.schema_name(), id);
                    id
                }
            };
            channels.push(
                writer
                    .add_channel(schema, &topic, "bincode", &BTreeMap::new())
                    .map_err(mcap)?,
            );
        }
        Ok(RecordingWriter {
            file: path.to_path_buf(),
            writer,
            channels,
            sequence: 0,
            dt: spec.scenario.dt,
            last_time: 0,
        })
    }

    /// Where the recording goes.
    pub fn path(&self) -> &Path {
        &self.file
    }

    /// A failed write at `log_time`: the operating system's cause and the
    /// step, when the file system refused it (a full disk, a quota).
    fn error(&self, reason: mcap::McapError, log_time: u64) -> RecordingError {
        let step = (log_time as f64 / 1e9 / self.dt).round() as u64;
        write_error(&self.file, reason, step)
    }

    /// Writes one message at `log_time` (ns of simulated time).
    pub fn write(
        &mut self,
        channel: Channel,
        log_time: u64,
        payload: &[u8],
    ) -> Result<(), RecordingError> {
        let vehicles = self.channels.len() - 2;
        let index = match channel {
            Channel::State(id) => id as usize,
            Channel::Clock => vehicles,
            Channel::Control => vehicles + 1,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: self.channels[index],
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.last_time = log_time;
        self.writer
            .write_to_known_channel(&header, payload)
            .map_err(|reason| self.error(reason, log_time))
    }

    /// Writes the summary and closes the stream.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        match self.writer.finish() {
            Ok(_) => Ok(()),
            Err(reason) => Err(self.error(reason, self.last_time)),
        }
    }
}

/// Runs `spec` with the inline engine into `writer`, message for message
/// what a launched run's recorder writes: Start, each step's states and
/// tick, Stop. `stop()` is asked before every step: once it gives a reason,
/// the recording ends there with an Error, is closed, and the reason is
/// the error.
pub fn record_inline<W: Write + Seek>(
    spec: &RunSpec,
    mut writer: RecordingWriter<W>,
    stop: impl Fn() -> Option<String>,
) -> Result<Summary, RecordingError> {
    let steps = spec.scenario.steps();
    let start = codec::encode(&Control::Start { steps });
    writer.write(Channel::Control, 0, &start)?;
    let summary = engine::run_observed(&spec.scenario, &spec.roster, |k, states| {
        let time = spec.log_time(k);
        if let Some(reason) = stop() {
            let message = format!("{reason} at step {k}");
            let error = codec::encode(&Control::Error {
                message: message.clone(),
            });
            writer.write(Channel::Control, time, &error)?;
            return Err(RecordingError::Stopped {
                path: writer.path().display().to_string(),
                reason: message,
            });
        }
        for (id, state) in (0..).zip(states) {
            let message = spec.state_message(id, k, *state);
            writer.write(Channel::State(id), time, &codec::encode(&message))?;
        }
        if k < steps {
            let tick = Tick {
                step: k,
                t: spec.scenario.time(k),
            };
            writer.write(Channel::Clock, time, &codec::encode(&tick))?;
        }
        Ok::<(), RecordingError>(())
    });
    match summary {
        Ok(summary) => {
            let stop = codec::encode(&Control::Stop);
            writer.write(Channel::Control, spec.log_time(steps), &stop)?;
            writer.finish()?;
            Ok(summary)
        }
        Err(stopped @ RecordingError::Stopped { .. }) => {
            writer.finish()?;
            Err(stopped)
        }
        // Dropping the writer still closes the file.
        Err(e) => Err(e),
    }
}
