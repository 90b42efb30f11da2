//! Writing a recording: the one layout that `run --record` and the recorder
//! node both write.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::Metadata;
use mcap::{Compression, WriteOptions, Writer};
use platoon_messages::{codec, topics, Control, Tick};
use platoon_model::engine::{self, Summary};
use platoon_model::run::RunSpec;

use crate::mcap_file::McapFile;
use crate::{Kind, RecordingError, FORMAT_VERSION, MAX_RECORDED_VEHICLES};

/// Creates `path` for writing, with its folder; a path that cannot be
/// created is the user's [`RecordingError::Create`].
pub fn create_file(path: &Path) -> Result<BufWriter<File>, RecordingError> {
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

/// The `platoon` metadata of `spec`; `format_version` marks a recording
/// this crate reads.
pub fn platoon_metadata(spec: &RunSpec, format_version: Option<u32>) -> BTreeMap<String, String> {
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
    metadata
}

/// The file's profile and library, in its header.
const PROFILE: &str = "platoon";
const LIBRARY: &str = concat!("platoon/", env!("CARGO_PKG_VERSION"));

/// Starts an MCAP stream (zstd chunks, with the mcap crate's writer) whose
/// first record is the `platoon` metadata of `spec`, for an export.
pub fn create_mcap<W: Write + Seek>(
    out: W,
    spec: &RunSpec,
    format_version: Option<u32>,
) -> Result<Writer<W>, mcap::McapError> {
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .compression_level(1)
        // A message index per channel and chunk: with a channel per vehicle
        // that was one record per message. Readers read chunks in order.
        .emit_message_indexes(false)
        .profile(PROFILE)
        .library(LIBRARY)
        .create(out)?;
    writer.write_metadata(&Metadata {
        name: "platoon".into(),
        metadata: platoon_metadata(spec, format_version),
    })?;
    Ok(writer)
}

/// A failed write of `path` at `step`, with the operating system's cause
/// when the file system refused it.
fn write_error(path: &Path, reason: std::io::Error, step: u64) -> RecordingError {
    let path = path.display().to_string();
    RecordingError::WriteFailed { path, step, reason }
}

/// Whether `spec`'s run fits in a recording's channels.
fn check_size(path: &Path, spec: &RunSpec) -> Result<(), RecordingError> {
    let vehicles = spec.roster.ring.vehicles;
    match vehicles <= MAX_RECORDED_VEHICLES {
        true => Ok(()),
        false => Err(RecordingError::TooManyVehicles {
            path: path.display().to_string(),
            vehicles,
        }),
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
/// without [`finish`](Self::finish) still closes the stream properly
/// ([`McapFile`] finishes on drop).
pub struct RecordingWriter<W: Write = BufWriter<File>> {
    file: PathBuf,
    writer: McapFile<W>,
    /// Vehicles, whose states are channels 0..vehicles; the clock's and
    /// control's channels follow.
    vehicles: u16,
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
        check_size(path, spec)?;
        RecordingWriter::new(create_file(path)?, path, spec)
    }
}

impl<W: Write> RecordingWriter<W> {
    /// A recording of `spec` into `out`; `path` names it in errors.
    pub fn new(out: W, path: &Path, spec: &RunSpec) -> Result<RecordingWriter<W>, RecordingError> {
        check_size(path, spec)?;
        let failed = |reason| write_error(path, reason, 0);
        let mut writer = McapFile::new(out, PROFILE, LIBRARY).map_err(failed)?;
        writer
            .metadata("platoon", &platoon_metadata(spec, Some(FORMAT_VERSION)))
            .map_err(failed)?;
        writer
            .attachment(
                "launch.toml",
                "application/toml",
                spec.launch_file.as_bytes(),
            )
            .map_err(failed)?;
        let run = spec.run.as_str();
        let mut schemas: Vec<Kind> = Vec::new();
        let topics = (0..spec.roster.ring.vehicles)
            .map(|id| (Kind::State, topics::vehicle_state(run, id)))
            .chain([
                (Kind::Tick, topics::clock(run)),
                (Kind::Control, topics::control(run)),
            ]);
        for ((kind, topic), channel) in topics.zip(0..=u16::MAX) {
            let schema = match schemas.iter().position(|&k| k == kind) {
                Some(i) => i as u16 + 1,
                None => {
                    schemas.push(kind);
                    let id = schemas.len() as u16;
                    let layout = kind.layout().as_bytes();
                    writer
                        .schema(id, kind.schema_name(), "platoon-layout", layout)
                        .map_err(failed)?;
                    id
                }
            };
            writer
                .channel(channel, schema, &topic, "bincode")
                .map_err(failed)?;
        }
        Ok(RecordingWriter {
            file: path.to_path_buf(),
            writer,
            // Checked above: at most MAX_RECORDED_VEHICLES.
            vehicles: spec.roster.ring.vehicles as u16,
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
    fn error(&self, reason: std::io::Error, log_time: u64) -> RecordingError {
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
        let id = match channel {
            Channel::State(id) => {
                assert!(id < u32::from(self.vehicles), "vehicle {id} has no channel");
                id as u16
            }
            Channel::Clock => self.vehicles,
            Channel::Control => self.vehicles + 1,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.last_time = log_time;
        self.writer
            .message(id, self.sequence, log_time, payload)
            .map_err(|reason| self.error(reason, log_time))
    }

    /// Writes the summary and closes the stream.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer
            .finish()
            .map_err(|reason| self.error(reason, self.last_time))
    }
}

/// Runs `spec` with the inline engine into `writer`, message for message
/// what a launched run's recorder writes: Start, each step's states and
/// tick, Stop. `stop()` is asked before every step: once it gives a reason,
/// the recording ends there with an Error, is closed, and the reason is
/// the error.
pub fn record_inline<W: Write>(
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

#[cfg(test)]
mod tests {
    use super::*;
    use platoon_model::scenario::Scenario;

    fn spec(vehicles: u32) -> RunSpec {
        let scenario = Scenario {
            vehicles: Some(vehicles),
            ring_length: 10.0 * vehicles as f64,
            ..Scenario::default()
        };
        RunSpec::new("r", scenario, "")
    }

    #[test]
    fn a_run_with_more_vehicles_than_channels_is_refused_before_the_file_is_made() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.mcap");
        let refused = RecordingWriter::create(&path, &spec(MAX_RECORDED_VEHICLES + 1));
        match refused {
            Err(e @ RecordingError::TooManyVehicles { .. }) => {
                assert!(e.is_bad_input());
                assert!(e.to_string().contains("at most 65534 vehicles"), "{e}");
                assert!(e.to_string().contains("this run has 65535"), "{e}");
            }
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("65 535 vehicles were recorded"),
        }
        assert!(!path.exists());
        // The largest that fits has the last channel id.
        let largest = RecordingWriter::create(&path, &spec(MAX_RECORDED_VEHICLES)).unwrap();
        assert_eq!(largest.vehicles + 1, u16::MAX);
    }
}
