//! Writing a recording.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use platoon_model::run::RunSpec;

use crate::{Kind, RecordingError, FORMAT_VERSION};

/// Creates an MCAP file (zstd chunks) whose first record is the `platoon`
/// metadata of `spec`; `format_version` marks a recording this crate reads.
pub(crate) fn create_mcap(
    path: &Path,
    spec: &RunSpec,
    format_version: Option<u32>,
) -> Result<Writer<BufWriter<File>>, RecordingError> {
    let name = path.display().to_string();
    let file = File::create(path).map_err(|source| RecordingError::Create {
        path: name.clone(),
        reason: source,
    })?;
    let mcap = |source| RecordingError::Mcap {
        path: name.clone(),
        reason: source,
    };
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .compression_threads(0)
        .compression_level(1)
        .profile("platoon")
        .library(concat!("platoon/", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::with_capacity(1 << 20, file))
        .map_err(mcap)?;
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
    writer
        .write_metadata(&Metadata {
            name: "platoon".into(),
            metadata,
        })
        .map_err(mcap)?;
    Ok(writer)
}

/// An open recording. Dropping it without [`finish`](Self::finish) still
/// closes the file properly (the mcap writer finishes on drop).
pub struct RecordingWriter {
    file: PathBuf,
    path: String,
    writer: Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

impl RecordingWriter {
    /// Creates the file and writes the run's metadata and launch file.
    pub fn create(path: &Path, spec: &RunSpec) -> Result<RecordingWriter, RecordingError> {
        let name = path.display().to_string();
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| RecordingError::Create {
                path: name.clone(),
                reason: source,
            })?;
        }
        let mut writer = create_mcap(path, spec, Some(FORMAT_VERSION))?;
        let mcap = |source| RecordingError::Mcap {
            path: name.clone(),
            reason: source,
        };
        writer
            .attach(&Attachment {
                log_time: 0,
                create_time: 0,
                name: "launch.toml".into(),
                media_type: "application/toml".into(),
                data: spec.launch_file.as_bytes().into(),
            })
            .map_err(mcap)?;
        Ok(RecordingWriter {
            file: path.to_path_buf(),
            path: name,
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
        })
    }

    /// Writes one message of `topic` at `log_time` (ns of simulated time).
    pub fn write(
        &mut self,
        topic: &str,
        log_time: u64,
        payload: &[u8],
    ) -> Result<(), RecordingError> {
        let channel = self.channel(topic)?;
        self.write_to(channel, log_time, payload)
    }

    /// The channel id of `topic`, added on first use.
    /// Where the recording goes.
    pub fn path(&self) -> &Path {
        &self.file
    }

    pub fn channel(&mut self, topic: &str) -> Result<u16, RecordingError> {
        match self.channels.get(topic) {
            Some(&id) => Ok(id),
            None => self.add_channel(topic),
        }
    }

    /// Writes one message to a channel from [`channel`](Self::channel).
    pub fn write_to(
        &mut self,
        channel: u16,
        log_time: u64,
        payload: &[u8],
    ) -> Result<(), RecordingError> {
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel,
                    sequence: self.sequence,
                    log_time,
                    publish_time: log_time,
                },
                payload,
            )
            .map_err(|source| RecordingError::Mcap {
                path: self.path.clone(),
                reason: source,
            })
    }

    fn add_channel(&mut self, topic: &str) -> Result<u16, RecordingError> {
        let mcap = |source| RecordingError::Mcap {
            path: self.path.clone(),
            reason: source,
        };
        let schema = match Kind::of_topic(topic) {
            Some(kind) => match self.schemas.get(kind.schema_name()) {
                Some(&id) => id,
                None => {
                    let id = self
                        .writer
                        .add_schema(
                            kind.schema_name(),
                            "platoon-layout",
                            kind.layout().as_bytes(),
                        )
                        .map_err(mcap)?;
                    self.schemas.insert(kind.schema_name(), id);
                    id
                }
            },
            None => 0,
        };
        let id = self
            .writer
            .add_channel(schema, topic, "bincode", &BTreeMap::new())
            .map_err(mcap)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Makes everything written so far durable (closes the current chunk).
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|source| RecordingError::Mcap {
            path: self.path.clone(),
            reason: source,
        })
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer
            .finish()
            .map(|_| ())
            .map_err(|source| RecordingError::Mcap {
                path: self.path.clone(),
                reason: source,
            })
    }
}
