//! An MCAP writer made for recordings: many small messages on channels
//! declared up front.
//!
//! The mcap crate's writer sends each message through its zstd stream in
//! seven small writes (opcode, length, four header fields, payload), 540-700
//! ns a message on the project's machine: most of a core for the README's
//! 55 vehicles at 20 000 steps/s, a core that the run (and a browser on the
//! view) then lack. This writer appends each message to the open chunk's
//! buffer and compresses a chunk in one call once it holds [`CHUNK_BYTES`]:
//! 0.4 of the time for files of the same size (`cargo bench --bench
//! record`).
//!
//! The files are standard MCAP (<https://mcap.dev/spec>), read by the mcap
//! crate and by Python's `mcap` in the tests: the header, then metadata,
//! attachments, schemas and channels in the data section, zstd chunks
//! without message indexes, the data end, and a summary with the schemas,
//! channels, statistics, the chunk, attachment and metadata indexes and
//! their offsets. Every CRC is computed.

use std::collections::BTreeMap;
use std::io::{self, Write};

/// How much a chunk holds before it is compressed and written: the mcap
/// crate's default.
pub const CHUNK_BYTES: usize = 1 << 20;

/// The opcodes of the records written here.
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// A record's content, encoded little-endian as MCAP has it.
#[derive(Default)]
struct Content(Vec<u8>);

impl Content {
    fn u8(mut self, value: u8) -> Self {
        self.0.push(value);
        self
    }
    fn u16(mut self, value: u16) -> Self {
        self.0.extend_from_slice(&value.to_le_bytes());
        self
    }
    fn u32(mut self, value: u32) -> Self {
        self.0.extend_from_slice(&value.to_le_bytes());
        self
    }
    fn u64(mut self, value: u64) -> Self {
        self.0.extend_from_slice(&value.to_le_bytes());
        self
    }
    /// A string or byte array with a u32 length (this writer's callers
    /// give names, layouts and maps of a few KiB).
    fn bytes32(self, value: &[u8]) -> Self {
        let length = u32::try_from(value.len()).expect("under 4 GiB");
        let mut content = self.u32(length);
        content.0.extend_from_slice(value);
        content
    }
    fn string(self, value: &str) -> Self {
        self.bytes32(value.as_bytes())
    }
    /// A byte array with a u64 length.
    fn bytes64(self, value: &[u8]) -> Self {
        let mut content = self.u64(value.len() as u64);
        content.0.extend_from_slice(value);
        content
    }
    /// A map, prefixed by its length in bytes.
    fn map(self, entries: Content) -> Self {
        self.bytes32(&entries.0)
    }
    /// The record: opcode, length, content.
    fn record(self, opcode: u8) -> Vec<u8> {
        let mut record = Vec::with_capacity(9 + self.0.len());
        record.push(opcode);
        record.extend_from_slice(&(self.0.len() as u64).to_le_bytes());
        record.extend_from_slice(&self.0);
        record
    }
}

/// The summary's copies and indexes, by group, in the order written.
#[derive(Default)]
struct Summary {
    schemas: Vec<u8>,
    channels: Vec<u8>,
    chunk_indexes: Vec<u8>,
    attachment_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    schema_count: u16,
    channel_count: u32,
    attachment_count: u32,
    metadata_count: u32,
    chunk_count: u32,
    message_count: u64,
    /// Messages per channel.
    channel_messages: BTreeMap<u16, u64>,
    /// The first and last log time of all messages.
    bounds: Option<(u64, u64)>,
}

/// An MCAP file being written. Dropping it without [`finish`](Self::finish)
/// still finishes it, unless a write failed: the file then ends where the
/// failure left it, perhaps inside a record, and reads as truncated (every
/// call after a failure is refused).
pub struct McapFile<W: Write> {
    /// `None` once finished.
    out: Option<W>,
    /// Where the next record starts.
    position: u64,
    /// The CRC of the data section so far (from the magic on).
    data_crc: crc32fast::Hasher,
    /// The open chunk's records, and their first and last log time.
    chunk: Vec<u8>,
    chunk_bounds: Option<(u64, u64)>,
    compressor: zstd::bulk::Compressor<'static>,
    compressed: Vec<u8>,
    summary: Summary,
    /// A write failed: the file is left as it is.
    failed: bool,
}

impl<W: Write> McapFile<W> {
    /// Starts a file: the magic and the header (`profile`, `library`).
    pub fn new(out: W, profile: &str, library: &str) -> io::Result<McapFile<W>> {
        let mut file = McapFile {
            out: Some(out),
            position: 0,
            data_crc: crc32fast::Hasher::new(),
            chunk: Vec::with_capacity(CHUNK_BYTES + 4096),
            chunk_bounds: None,
            compressor: zstd::bulk::Compressor::new(1)?,
            compressed: Vec::new(),
            summary: Summary::default(),
            failed: false,
        };
        file.emit(&[mcap::MAGIC])?;
        let header = Content::default().string(profile).string(library);
        file.emit(&[&header.record(op::HEADER)])?;
        Ok(file)
    }

    /// Writes `parts` to the file, in the data section's CRC.
    fn emit(&mut self, parts: &[&[u8]]) -> io::Result<()> {
        self.usable()?;
        let out = self.out.as_mut().expect("checked by usable");
        for part in parts {
            if let Err(e) = out.write_all(part) {
                self.failed = true;
                return Err(e);
            }
            self.data_crc.update(part);
            self.position += part.len() as u64;
        }
        Ok(())
    }

    /// Refuses to go on after a failed write (a partial record may be in
    /// the file: every offset after it would be wrong) or after the end.
    fn usable(&self) -> io::Result<()> {
        match (self.failed, &self.out) {
            (true, _) => Err(io::Error::other("an earlier write to this file failed")),
            (false, None) => Err(io::Error::other("the file is finished")),
            (false, Some(_)) => Ok(()),
        }
    }

    /// A metadata record, and its index.
    pub fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> io::Result<()> {
        let map = entries
            .iter()
            .fold(Content::default(), |map, (key, value)| {
                map.string(key).string(value)
            });
        let record = Content::default()
            .string(name)
            .map(map)
            .record(op::METADATA);
        let offset = self.position;
        self.emit(&[&record])?;
        let index = Content::default()
            .u64(offset)
            .u64(record.len() as u64)
            .string(name);
        self.summary
            .metadata_indexes
            .extend(index.record(op::METADATA_INDEX));
        self.summary.metadata_count += 1;
        Ok(())
    }

    /// An attachment record (times 0), and its index.
    pub fn attachment(&mut self, name: &str, media_type: &str, data: &[u8]) -> io::Result<()> {
        let fields = Content::default()
            .u64(0)
            .u64(0)
            .string(name)
            .string(media_type)
            .bytes64(data);
        let crc = crc32fast::hash(&fields.0);
        let record = fields.u32(crc).record(op::ATTACHMENT);
        let offset = self.position;
        self.emit(&[&record])?;
        let index = Content::default()
            .u64(offset)
            .u64(record.len() as u64)
            .u64(0)
            .u64(0)
            .u64(data.len() as u64)
            .string(name)
            .string(media_type);
        self.summary
            .attachment_indexes
            .extend(index.record(op::ATTACHMENT_INDEX));
        self.summary.attachment_count += 1;
        Ok(())
    }

    /// Schema `id` (from 1), in the data section and the summary.
    pub fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) -> io::Result<()> {
        let content = Content::default()
            .u16(id)
            .string(name)
            .string(encoding)
            .bytes32(data);
        let record = content.record(op::SCHEMA);
        self.emit(&[&record])?;
        self.summary.schemas.extend(record);
        self.summary.schema_count += 1;
        Ok(())
    }

    /// Channel `id` of schema `schema`, without metadata, in the data
    /// section and the summary.
    pub fn channel(&mut self, id: u16, schema: u16, topic: &str, encoding: &str) -> io::Result<()> {
        let content = Content::default()
            .u16(id)
            .u16(schema)
            .string(topic)
            .string(encoding)
            .map(Content::default());
        let record = content.record(op::CHANNEL);
        self.emit(&[&record])?;
        self.summary.channels.extend(record);
        self.summary.channel_count += 1;
        Ok(())
    }

    /// A message on `channel` at `log_time` (also its publish time), into
    /// the open chunk; a full chunk is written.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        data: &[u8],
    ) -> io::Result<()> {
        self.usable()?;
        let chunk = &mut self.chunk;
        chunk.push(op::MESSAGE);
        chunk.extend_from_slice(&(22 + data.len() as u64).to_le_bytes());
        chunk.extend_from_slice(&channel.to_le_bytes());
        chunk.extend_from_slice(&sequence.to_le_bytes());
        chunk.extend_from_slice(&log_time.to_le_bytes());
        chunk.extend_from_slice(&log_time.to_le_bytes());
        chunk.extend_from_slice(data);
        self.chunk_bounds = Some(widen(self.chunk_bounds, log_time));
        self.summary.bounds = Some(widen(self.summary.bounds, log_time));
        self.summary.message_count += 1;
        *self.summary.channel_messages.entry(channel).or_default() += 1;
        if self.chunk.len() >= CHUNK_BYTES {
            self.write_chunk()?;
        }
        Ok(())
    }

    /// Compresses the open chunk and writes it, with its index for the
    /// summary.
    fn write_chunk(&mut self) -> io::Result<()> {
        let Some((start, end)) = self.chunk_bounds else {
            return Ok(());
        };
        let uncompressed_crc = crc32fast::hash(&self.chunk);
        self.compressed.clear();
        self.compressed
            .reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
        if let Err(e) = self
            .compressor
            .compress_to_buffer(&self.chunk, &mut self.compressed)
        {
            self.failed = true;
            return Err(e);
        }
        let fields = Content::default()
            .u64(start)
            .u64(end)
            .u64(self.chunk.len() as u64)
            .u32(uncompressed_crc)
            .string("zstd")
            .u64(self.compressed.len() as u64);
        let length = fields.0.len() as u64 + self.compressed.len() as u64;
        let offset = self.position;
        let head = [&[op::CHUNK][..], &length.to_le_bytes()].concat();
        let compressed = std::mem::take(&mut self.compressed);
        let written = self.emit(&[&head, &fields.0, &compressed]);
        self.compressed = compressed;
        written?;
        let index = Content::default()
            .u64(start)
            .u64(end)
            .u64(offset)
            .u64(9 + length)
            .map(Content::default())
            .u64(0)
            .string("zstd")
            .u64(self.compressed.len() as u64)
            .u64(self.chunk.len() as u64);
        self.summary
            .chunk_indexes
            .extend(index.record(op::CHUNK_INDEX));
        self.summary.chunk_count += 1;
        self.chunk.clear();
        self.chunk_bounds = None;
        Ok(())
    }

    /// Writes the last chunk, the data end, the summary and the footer,
    /// and flushes the file.
    pub fn finish(&mut self) -> io::Result<()> {
        if self.out.is_none() && !self.failed {
            return Ok(());
        }
        self.usable()?;
        self.write_chunk()?;
        // The summary is not in the data section's CRC.
        let data_crc = std::mem::take(&mut self.data_crc).finalize();
        let data_end = Content::default().u32(data_crc).record(op::DATA_END);
        self.emit(&[&data_end])?;

        let summary = std::mem::take(&mut self.summary);
        let (first, last) = summary.bounds.unwrap_or((0, 0));
        let counts = summary
            .channel_messages
            .iter()
            .fold(Content::default(), |map, (&channel, &count)| {
                map.u16(channel).u64(count)
            });
        let statistics = Content::default()
            .u64(summary.message_count)
            .u16(summary.schema_count)
            .u32(summary.channel_count)
            .u32(summary.attachment_count)
            .u32(summary.metadata_count)
            .u32(summary.chunk_count)
            .u64(first)
            .u64(last)
            .map(counts)
            .record(op::STATISTICS);
        let groups = [
            (op::SCHEMA, &summary.schemas),
            (op::CHANNEL, &summary.channels),
            (op::STATISTICS, &statistics),
            (op::CHUNK_INDEX, &summary.chunk_indexes),
            (op::ATTACHMENT_INDEX, &summary.attachment_indexes),
            (op::METADATA_INDEX, &summary.metadata_indexes),
        ];
        // The summary's CRC runs from its start through the footer's
        // second field.
        let mut summary_crc = crc32fast::Hasher::new();
        let summary_start = self.position;
        let mut offsets = Vec::new();
        for (opcode, group) in groups.into_iter().filter(|(_, group)| !group.is_empty()) {
            let entry = Content::default()
                .u8(opcode)
                .u64(self.position)
                .u64(group.len() as u64);
            offsets.extend(entry.record(op::SUMMARY_OFFSET));
            self.emit(&[group])?;
            summary_crc.update(group);
        }
        let summary_offset_start = self.position;
        self.emit(&[&offsets])?;
        summary_crc.update(&offsets);
        let footer_fields = Content::default()
            .u64(summary_start)
            .u64(summary_offset_start);
        let footer_head = [&[op::FOOTER][..], &20u64.to_le_bytes()].concat();
        summary_crc.update(&footer_head);
        summary_crc.update(&footer_fields.0);
        let footer = footer_fields.u32(summary_crc.finalize());
        self.emit(&[&footer_head, &footer.0, mcap::MAGIC])?;
        let mut out = self.out.take().expect("checked above");
        out.flush()
    }
}

impl<W: Write> Drop for McapFile<W> {
    fn drop(&mut self) {
        if !self.failed {
            let _ = self.finish();
        }
    }
}

/// `bounds` widened to include `time`.
fn widen(bounds: Option<(u64, u64)>, time: u64) -> (u64, u64) {
    match bounds {
        None => (time, time),
        Some((first, last)) => (first.min(time), last.max(time)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of two channels and `messages` messages, in memory.
    fn file(messages: u32) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut file = McapFile::new(&mut out, "platoon", "test").unwrap();
            let mut metadata = BTreeMap::new();
            metadata.insert("run".to_string(), "r".to_string());
            file.metadata("platoon", &metadata).unwrap();
            file.attachment("launch.toml", "application/toml", b"x = 1")
                .unwrap();
            file.schema(1, "state", "platoon-layout", b"layout")
                .unwrap();
            file.channel(1, 1, "a", "bincode").unwrap();
            file.channel(2, 1, "b", "bincode").unwrap();
            for i in 0..messages {
                let data = [i as u8; 44];
                file.message(1 + (i % 2) as u16, i, 10 * i as u64, &data)
                    .unwrap();
            }
            file.finish().unwrap();
        }
        out
    }

    #[test]
    fn the_mcap_crate_reads_every_message_and_the_summary() {
        // Three full chunks of 75-byte records and one more message.
        let n = 3 * CHUNK_BYTES.div_ceil(75) as u32 + 1;
        let bytes = file(n);
        let messages: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_eq!(messages.len(), n as usize);
        for (i, message) in messages.iter().enumerate() {
            assert_eq!(message.sequence, i as u32);
            assert_eq!(message.log_time, 10 * i as u64);
            assert_eq!(message.publish_time, 10 * i as u64);
            assert_eq!(message.channel.topic, ["a", "b"][i % 2]);
            assert_eq!(message.channel.schema.as_ref().unwrap().name, "state");
            assert_eq!(&message.data[..], &[i as u8; 44]);
        }
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.expect("statistics");
        assert_eq!(stats.message_count, n as u64);
        assert_eq!(stats.channel_count, 2);
        assert_eq!(stats.schema_count, 1);
        assert_eq!(stats.attachment_count, 1);
        assert_eq!(stats.metadata_count, 1);
        assert_eq!(stats.chunk_count, 4);
        assert_eq!(stats.message_end_time, 10 * (n as u64 - 1));
        assert_eq!(stats.channel_message_counts[&1], n.div_ceil(2) as u64);
        assert_eq!(summary.chunk_indexes.len(), 4);
        assert_eq!(summary.channels.len(), 2);
        let attachment = &summary.attachment_indexes[0];
        let read = mcap::read::attachment(&bytes, attachment).unwrap();
        assert_eq!(&read.data[..], b"x = 1");
        let metadata = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(metadata.metadata["run"], "r");
    }

    #[test]
    fn every_crc_checks_out() {
        let bytes = file(1000);
        // The linear reader checks each chunk's CRC, the data section's
        // and the summary's.
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(options);
        let mut at = 0;
        let mut records = 0;
        while let Some(event) = reader.next_event() {
            match event.unwrap() {
                mcap::sans_io::LinearReadEvent::ReadRequest(n) => {
                    let n = n.min(bytes.len() - at);
                    reader.insert(n).copy_from_slice(&bytes[at..at + n]);
                    reader.notify_read(n);
                    at += n;
                }
                mcap::sans_io::LinearReadEvent::Record { .. } => records += 1,
            }
        }
        assert!(records > 1000);
    }

    /// A sink that takes `room` bytes, then fails as a full disk does.
    struct Full<'a> {
        written: &'a mut Vec<u8>,
        room: usize,
    }

    impl Write for Full<'_> {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.written.len() + buf.len() > self.room {
                return Err(io::Error::from(io::ErrorKind::StorageFull));
            }
            self.written.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn after_a_failed_write_nothing_more_is_written() {
        let mut written = Vec::new();
        let sink = Full {
            written: &mut written,
            room: 120, // the header, the schema and the channel
        };
        let mut file = McapFile::new(sink, "platoon", "test").unwrap();
        file.schema(1, "state", "platoon-layout", b"").unwrap();
        file.channel(0, 1, "a", "bincode").unwrap();
        // The first chunk does not fit.
        let failed = (0..CHUNK_BYTES as u32 / 75 + 1)
            .map(|i| file.message(0, i, i as u64, &[0; 44]))
            .find_map(Result::err)
            .expect("the first chunk fails");
        assert_eq!(failed.kind(), io::ErrorKind::StorageFull);
        assert!(file.message(0, 0, 0, &[0; 44]).is_err());
        assert!(file.finish().is_err());
        drop(file);
        // What is there is the start, no summary after the failure.
        assert!(written.len() < 200, "{}", written.len());
        assert_eq!(&written[..8], mcap::MAGIC);
    }
}
