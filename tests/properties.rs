//! Property tests over the three untrusted surfaces the fuzzers cover
//! (launch files with `--set`, bus messages, recordings), with generated
//! inputs that are near the valid ones.

#[path = "../fuzz/checks.rs"]
mod checks;

use platoon_messages::{codec, Control, Ready, Tick, VehicleState};
use platoon_model::keys::KEYS;
use platoon_model::scenario::{Scenario, ScenarioError};
use proptest::prelude::*;

/// A TOML value as `--set` would take it: numbers of every size, strings,
/// names of strategies and topologies.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| format!("{x:e}")),
        any::<i64>().prop_map(|i| i.to_string()),
        (0u32..200).prop_map(|i| i.to_string()),
        (0.0f64..1.0).prop_map(|x| x.to_string()),
        "[a-zA-Z0-9./_-]{0,12}",
        prop::sample::select(vec!["VTG1-CS", "BS-BS", "pf", "bdl", "\"x\"", "inf", "nan"])
            .prop_map(str::to_string),
    ]
}

/// A key: one of the table's, or a near miss.
fn key() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(KEYS.iter().map(|k| k.name).collect::<Vec<_>>())
            .prop_map(str::to_string),
        1 => "[a-z_.]{1,20}",
    ]
}

proptest! {
    #[test]
    fn any_assignments_give_a_scenario_or_an_error_naming_a_key(
        sets in prop::collection::vec((key(), value()), 0..8)
    ) {
        let mut scenario = Scenario::default();
        let mut result = Ok(());
        for (key, value) in &sets {
            result = scenario.assign(&format!("{key}={value}"));
            if result.is_err() {
                break;
            }
        }
        let result = result.and_then(|()| scenario.validate());
        let known = |name: &str| KEYS.iter().any(|k| k.name == name);
        match result {
            Ok(()) => {
                let launch_file = sets
                    .iter()
                    .map(|(k, v)| format!("{k}={v}"))
                    .collect::<Vec<_>>()
                    .join("\n");
                checks::check_launch_file(format!("\n--\n{launch_file}").as_bytes());
            }
            Err(ScenarioError::BadValue { key, .. }) => prop_assert!(known(&key), "{key}"),
            Err(ScenarioError::UnknownKey(key)) => prop_assert!(!known(&key), "{key}"),
            Err(other) => prop_assert!(false, "unexpected {other}"),
        }
    }

    #[test]
    fn any_launch_file_text_is_a_scenario_or_an_error(text in "(\\[[a-z]{0,12}\\]\n|[a-z_]{1,12} = [0-9a-z\".e+-]{0,10}\n){0,12}") {
        checks::check_launch_file(text.as_bytes());
    }

    #[test]
    fn every_message_has_its_layout_and_round_trips(
        id in any::<u32>(), step in any::<u64>(), t in any::<f64>(),
        x in any::<f64>(), v in any::<f64>(), a in any::<f64>(),
        text in ".{0,40}", cut in 0usize..44,
    ) {
        let state = VehicleState { id, step, t, x, v, a };
        let bytes = codec::encode(&state);
        prop_assert_eq!(bytes.len(), VehicleState::ENCODED_LEN);
        let back: VehicleState = codec::decode(&bytes).unwrap();
        prop_assert_eq!(codec::encode(&back), bytes.clone());
        // Any shorter payload is an error, never a state.
        prop_assert!(codec::decode::<VehicleState>(&bytes[..cut]).is_err());
        let tick = Tick { step, t };
        prop_assert_eq!(codec::encode(&tick).len(), 16);
        for control in [
            Control::Start { steps: step },
            Control::Stop,
            Control::Error { message: text.clone() },
            Control::Hello,
        ] {
            checks::check_bus_message(&codec::encode(&control));
        }
        checks::check_bus_message(&codec::encode(&Ready { node: text }));
    }

    #[test]
    fn any_bytes_decode_to_a_message_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        checks::check_bus_message(&bytes);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn a_cut_or_damaged_recording_is_read_or_refused(cut in 0.0f64..1.0, flip in any::<usize>(), bits in 1u8..) {
        let small = include_bytes!("../fuzz/corpus/recording/small.mcap");
        let dir = tempfile::tempdir().unwrap();
        let end = (small.len() as f64 * cut) as usize;
        checks::check_recording(&small[..end], dir.path());
        let mut damaged = small.to_vec();
        let at = flip % damaged.len();
        damaged[at] ^= bits;
        checks::check_recording(&damaged, dir.path());
    }
}
