//! Writing a recording: the recordings' own MCAP writer (`McapFile`, a
//! chunk compressed in one call) against the mcap crate's writer as the
//! recordings used it before (zstd level 1, chunks of 1 MiB, no message
//! indexes, each message through the zstd stream), on the same messages:
//! one simulated hour of the README's ring (55 vehicles, 36 000 steps, 2
//! million states), encoded in advance so that only the writing is timed.
//! Both write to a file; three rounds, alternating, best of each.
//!
//! `cargo bench --bench record`

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::Instant;

use mcap::records::MessageHeader;
use platoon_messages::codec;
use platoon_model::engine;
use platoon_model::run::RunSpec;
use platoon_model::scenario::Scenario;
use platoon_recordings::mcap_file::McapFile;

/// Every message of the run: its channel, log time and payload.
struct Messages {
    records: Vec<(u16, u64, std::ops::Range<usize>)>,
    bytes: Vec<u8>,
}

fn messages() -> Messages {
    let scenario = Scenario {
        vehicles: Some(55),
        ..Scenario::default()
    };
    let spec = RunSpec::new("bench", scenario, "");
    let mut messages = Messages {
        records: Vec::new(),
        bytes: Vec::new(),
    };
    engine::run_observed(&spec.scenario, &spec.roster, |k, states| {
        for (id, state) in (0..).zip(states) {
            let payload = codec::encode(&spec.state_message(id, k, *state));
            let start = messages.bytes.len();
            messages.bytes.extend_from_slice(&payload);
            let range = start..messages.bytes.len();
            messages.records.push((id as u16, spec.log_time(k), range));
        }
        Ok::<(), std::convert::Infallible>(())
    })
    .unwrap();
    messages
}

fn file(path: &Path) -> BufWriter<File> {
    BufWriter::with_capacity(1 << 20, File::create(path).unwrap())
}

/// Seconds to write `messages` with the mcap crate's writer.
fn mcap_crate(messages: &Messages, path: &Path, channels: u16) -> f64 {
    let started = Instant::now();
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .compression_level(1)
        .emit_message_indexes(false)
        .create(file(path))
        .unwrap();
    let schema = writer.add_schema("state", "platoon-layout", b"").unwrap();
    let ids: Vec<u16> = (0..channels)
        .map(|i| {
            let topic = format!("vehicle/{i}/state");
            writer
                .add_channel(schema, &topic, "bincode", &BTreeMap::new())
                .unwrap()
        })
        .collect();
    for (sequence, (channel, log_time, range)) in (1..).zip(&messages.records) {
        let header = MessageHeader {
            channel_id: ids[*channel as usize],
            sequence,
            log_time: *log_time,
            publish_time: *log_time,
        };
        writer
            .write_to_known_channel(&header, &messages.bytes[range.clone()])
            .unwrap();
    }
    writer.finish().unwrap();
    started.elapsed().as_secs_f64()
}

/// Seconds to write `messages` with `McapFile`.
fn mcap_file(messages: &Messages, path: &Path, channels: u16) -> f64 {
    let started = Instant::now();
    let mut writer = McapFile::new(file(path), "bench", "bench").unwrap();
    writer.schema(1, "state", "platoon-layout", b"").unwrap();
    for i in 0..channels {
        let topic = format!("vehicle/{i}/state");
        writer.channel(i, 1, &topic, "bincode").unwrap();
    }
    for (sequence, (channel, log_time, range)) in (1..).zip(&messages.records) {
        writer
            .message(
                *channel,
                sequence,
                *log_time,
                &messages.bytes[range.clone()],
            )
            .unwrap();
    }
    writer.finish().unwrap();
    started.elapsed().as_secs_f64()
}

fn main() {
    let messages = messages();
    let n = messages.records.len();
    let channels = 55;
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (dir.path().join("crate.mcap"), dir.path().join("own.mcap"));
    let mut best = [f64::INFINITY; 2];
    for round in 0..3 {
        let times = [
            mcap_crate(&messages, &old, channels),
            mcap_file(&messages, &new, channels),
        ];
        println!(
            "round {round}: mcap crate {:.3} s, McapFile {:.3} s",
            times[0], times[1]
        );
        for (best, time) in best.iter_mut().zip(times) {
            *best = best.min(time);
        }
    }
    // The two files hold the same messages.
    let read = |path: &Path| {
        let bytes = std::fs::read(path).unwrap();
        let count = mcap::MessageStream::new(&bytes).unwrap().count();
        (count, bytes.len())
    };
    let (old_count, old_size) = read(&old);
    let (new_count, new_size) = read(&new);
    assert_eq!((old_count, new_count), (n, n));
    println!("\n{n} state messages of 55 vehicles, best of 3:");
    println!("| writer | s | ns per message | bytes per message | time vs mcap crate |");
    println!("| --- | ---: | ---: | ---: | ---: |");
    for (name, time, size) in [
        ("mcap crate's Writer (baseline)", best[0], old_size),
        ("McapFile", best[1], new_size),
    ] {
        println!(
            "| {name} | {time:.3} | {:.0} | {:.1} | {:.2} |",
            time * 1e9 / n as f64,
            size as f64 / n as f64,
            time / best[0]
        );
    }
}
