//! Exports of a recording: CSV for pandas and spreadsheets, and an MCAP of
//! JSON messages with `jsonschema` schemas that Foxglove opens as it is.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use mcap::records::MessageHeader;
use platoon_messages::{codec, Control, Tick, VehicleState};
use serde_json::json;

use platoon_recordings::steps::{for_each_step, StepsRead};
use platoon_recordings::{Kind, RecordingError, RecordingReader};

fn io(path: &Path) -> impl Fn(std::io::Error) -> RecordingError + '_ {
    move |source| RecordingError::Io {
        path: path.display().to_string(),
        reason: source,
    }
}

/// One CSV row per vehicle and step: `step,t,id,role,x,v,a,gap`.
pub fn csv(recording: &Path, out: &Path) -> Result<StepsRead, RecordingError> {
    let reader = RecordingReader::open(recording)?;
    let spec = reader.spec().clone();
    let ring = spec.roster.ring();
    let mut file = BufWriter::new(File::create(out).map_err(io(out))?);
    writeln!(file, "step,t,id,role,x,v,a,gap").map_err(io(out))?;
    let read = for_each_step(reader, |k, states| {
        let t = spec.scenario.time(k);
        for (i, s) in states.iter().enumerate() {
            let gap = ring.gap_of(i as u32, states);
            let role = spec.roster.vehicles[i].role;
            writeln!(file, "{k},{t},{i},{role},{},{},{},{gap}", s.x, s.v, s.a).map_err(io(out))?;
        }
        Ok(())
    })?;
    file.flush().map_err(io(out))?;
    Ok(read)
}

fn schema(kind: Kind) -> serde_json::Value {
    let number = json!({"type": "number"});
    let integer = json!({"type": "integer"});
    match kind {
        Kind::State => json!({
            "type": "object",
            "title": "platoon.VehicleState",
            "properties": {"id": integer, "step": integer, "t": number, "x": number, "v": number, "a": number},
        }),
        Kind::Tick => json!({
            "type": "object",
            "title": "platoon.Tick",
            "properties": {"step": integer, "t": number},
        }),
        Kind::Control => json!({
            "type": "object",
            "title": "platoon.Control",
            "properties": {"kind": {"type": "string"}, "steps": integer, "message": {"type": "string"}},
        }),
    }
}

fn to_json(kind: Kind, data: &[u8]) -> Option<serde_json::Value> {
    Some(match kind {
        Kind::State => {
            let s: VehicleState = codec::decode(data).ok()?;
            json!({"id": s.id, "step": s.step, "t": s.t, "x": s.x, "v": s.v, "a": s.a})
        }
        Kind::Tick => {
            let t: Tick = codec::decode(data).ok()?;
            json!({"step": t.step, "t": t.t})
        }
        Kind::Control => match codec::decode::<Control>(data).ok()? {
            Control::Start { steps } => json!({"kind": "start", "steps": steps}),
            Control::Stop => json!({"kind": "stop"}),
            Control::Error { message } => json!({"kind": "error", "message": message}),
            Control::Hello => json!({"kind": "hello"}),
        },
    })
}

/// The recording's messages as JSON (`jsonschema` schemas) with their
/// topics and log times, and the `platoon` metadata (without a format
/// version: it is not a recording this crate reads back): Foxglove plots it
/// without plug-ins. Payloads that do not decode are left out, a truncated
/// recording is exported up to the cut, and a channel appears once it has a
/// message.
pub fn json_mcap(recording: &Path, out: &Path) -> Result<u64, RecordingError> {
    let mut reader = RecordingReader::open(recording)?;
    let spec = reader.spec().clone();
    let name = out.display().to_string();
    let mcap = |source| RecordingError::Mcap {
        path: name.clone(),
        reason: source,
    };
    let mut writer = platoon_recordings::writer::create_mcap(
        platoon_recordings::writer::create_file(out)?,
        &spec,
        None,
    )
    .map_err(mcap)?;
    let mut schemas: HashMap<&'static str, u16> = HashMap::new();
    let mut channels: HashMap<String, u16> = HashMap::new();
    let mut written = 0u64;
    for message in &mut reader {
        let message = match message {
            Ok(m) => m,
            Err(RecordingError::Truncated { .. }) => break,
            Err(e) => return Err(e),
        };
        let Some(value) = to_json(message.kind, &message.data) else {
            continue;
        };
        let schema = match schemas.get(message.kind.schema_name()) {
            Some(&id) => id,
            None => {
                let text = serde_json::to_vec(&schema(message.kind)).expect("serialisable");
                let id = writer
                    .add_schema(message.kind.schema_name(), "jsonschema", &text)
                    .map_err(mcap)?;
                schemas.insert(message.kind.schema_name(), id);
                id
            }
        };
        let channel = match channels.get(&message.topic) {
            Some(&id) => id,
            None => {
                let id = writer
                    .add_channel(schema, &message.topic, "json", &BTreeMap::new())
                    .map_err(mcap)?;
                channels.insert(message.topic.clone(), id);
                id
            }
        };
        written += 1;
        writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel,
                    sequence: written as u32,
                    log_time: message.log_time,
                    publish_time: message.log_time,
                },
                &serde_json::to_vec(&value).expect("serialisable"),
            )
            .map_err(mcap)?;
    }
    writer.finish().map_err(mcap)?;
    Ok(written)
}
