#![allow(dead_code)] // each includer uses some of the checks
                     // What every input of the three untrusted surfaces must satisfy: a clear
                     // error or a correct result, never a panic, an abort or an unbounded
                     // allocation. Included by the fuzz targets (`fuzz/fuzz_targets/*.rs`) and by
                     // `tests/fuzz_corpus.rs`, which replays the committed corpora and crash
                     // reproducers as ordinary tests.

use std::path::Path;

use platoon_messages::{codec, Command, Control, Observation, Ready, Tick, VehicleState};
use platoon_model::roster::Roster;
use platoon_model::run::RunSpec;
use platoon_model::scenario::Scenario;

/// A launch file, then `--set` assignments one per line after a line `--`:
/// parsing, assigning and validating give a scenario or a named error; a
/// valid scenario builds its roster.
pub fn check_launch_file(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    let (file, sets) = text.split_once("\n--\n").unwrap_or((&text, ""));
    let Ok(mut scenario) = Scenario::from_launch_file(file) else {
        return;
    };
    for set in sets.lines() {
        if scenario.assign(set).is_err() {
            return;
        }
    }
    if scenario.validate().is_ok() {
        let roster = Roster::build(&scenario);
        assert_eq!(roster.vehicles.len() as u32, scenario.vehicle_count());
    }
}

/// A payload off the bus, decoded as each wire type: an error or a
/// message that encodes back to the very same bytes.
pub fn check_bus_message(bytes: &[u8]) {
    fn round_trip<T: serde::Serialize + serde::de::DeserializeOwned>(bytes: &[u8]) {
        if let Ok(message) = codec::decode::<T>(bytes) {
            assert_eq!(codec::encode(&message), bytes);
        }
    }
    round_trip::<VehicleState>(bytes);
    round_trip::<Tick>(bytes);
    round_trip::<Control>(bytes);
    round_trip::<Ready>(bytes);
    round_trip::<Command>(bytes);
    round_trip::<Observation>(bytes);
    // The roster query's answer: decoding is enough (its floats may be
    // NaN, which compare unequal, and maps reorder).
    let _ = codec::decode::<RunSpec>(bytes);
}

/// A file given to `info`, `analyze`, `export` and `plot`: each reads it
/// whole or stops with an error.
pub fn check_recording(bytes: &[u8], dir: &Path) {
    let path = dir.join("input.mcap");
    std::fs::write(&path, bytes).expect("a scratch file");
    if let Ok(reader) = platoon_recordings::RecordingReader::open(&path) {
        for message in reader {
            if message.is_err() {
                break;
            }
        }
    }
    let _ = platoon_analysis::analyze::analyze(&path, None, true);
    let _ = platoon_analysis::export::csv(&path, &dir.join("out.csv"));
    let _ = platoon_analysis::export::json_mcap(&path, &dir.join("out.json.mcap"));
}
