//! End-to-end tests of `platoon run`, `stability` and `composition`: the real
//! binary, its exit codes and its JSON.

mod common;

use common::{json, platoon, stderr, with_sets};
use platoon_model::{engine, scenario::Scenario};

#[test]
fn run_json_has_the_contract_fields_and_equals_the_library() {
    let sets = ["strategy=BS-CS", "duration=300", "warmup=150", "density=40"];
    let summary = json(&platoon(&with_sets("run", &sets, &[])));
    // The results columns (the roles' counts under `roles`), and N.
    for key in engine::Summary::COLUMNS
        .iter()
        .chain(&["vehicles", "roles"])
    {
        let value = match *key {
            "HV" | "LV1" | "LV2" | "PV" => summary["roles"].get(key),
            _ => summary.get(key),
        };
        assert!(value.is_some(), "missing {key} in {summary}");
    }
    // N = 40, 24 CAVs in one block 16..39, S = 4: 1 LV1, 5 LV2, 18 PV.
    assert_eq!(summary["vehicles"], 40);
    assert_eq!(summary["cavs"], 24);
    assert_eq!(
        summary["roles"],
        serde_json::json!({"HV": 16, "LV1": 1, "LV2": 5, "PV": 18})
    );
    // The command prints exactly what the library computes.
    let mut scenario = Scenario::from_launch_file(include_str!("../launch/ring.toml")).unwrap();
    for set in sets {
        scenario.assign(set).unwrap();
    }
    let expected = serde_json::to_value(engine::run(&scenario)).unwrap();
    assert_eq!(summary, expected);
}

#[test]
fn run_prints_a_table_by_default() {
    let output = platoon(&[
        "run",
        "launch/ring.toml",
        "--set",
        "duration=10",
        "--set",
        "warmup=5",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let table = String::from_utf8_lossy(&output.stdout);
    for line in [
        "strategy     VTG1-CS",
        "vehicles     55",
        "fuel ",
        "collisions   0",
        "min gap",
    ] {
        assert!(table.contains(line), "{line:?} not in\n{table}");
    }
    assert!(stderr(&output).contains("steps/s"));
}

#[test]
fn bad_input_exits_2_with_a_message_naming_it() {
    let cases: [(&[&str], &str); 7] = [
        (
            &["run", "launch/ring.toml", "--set", "penetraton=0.5"],
            "unknown scenario key `penetraton`",
        ),
        (
            &["run", "launch/ring.toml", "--set", "penetration=1.5"],
            "`penetration` = 1.5",
        ),
        (
            &["run", "launch/ring.toml", "--set", "strategy=CS-CS"],
            "`strategy`",
        ),
        (
            &["run", "launch/ring.toml", "--set", "duration"],
            "malformed --set `duration`",
        ),
        (
            &["run", "launch/ring.toml", "--set", "warmup=4000"],
            "`warmup`",
        ),
        (
            &["run", "no/such/file.toml"],
            "cannot read launch file no/such/file.toml",
        ),
        (&["stability", "--speed", "50"], "--speed 50"),
    ];
    for (args, message) in cases {
        let output = platoon(args);
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            stderr(&output)
        );
        assert!(
            stderr(&output).contains(message),
            "{args:?}: {}",
            stderr(&output)
        );
        assert!(!stderr(&output).contains("panicked"));
    }
}

#[test]
fn stability_json_gives_table_4() {
    let report = json(&platoon(&["stability", "--json"]));
    let vtg1 = report["table_4"]
        .as_array()
        .unwrap()
        .iter()
        .find(|row| row["law"] == "VTG1")
        .unwrap();
    assert!((vtg1["criterion"].as_f64().unwrap() - 0.0624).abs() < 1e-6);
    assert_eq!(vtg1["string_stable"], true);
    assert_eq!(report["vtg2_over_speed"].as_array().unwrap().len(), 11);
}

#[test]
fn composition_fits_the_theory() {
    let report = json(&platoon(&["composition", "--json", "--samples", "50"]));
    let experiments = report.as_array().unwrap();
    // O = 0 one sample, O = 0 averaged, O = 1.
    assert_eq!(experiments.len(), 3);
    let averaged = &experiments[1];
    assert_eq!(averaged["samples"], 50);
    for fit in averaged["fits"].as_array().unwrap() {
        assert!(fit["r_squared"].as_f64().unwrap() > 0.99, "{fit}");
    }
    // At O = 1 the theory of LV1 is constant 0: RMSE only. One LV1 in 100
    // vehicles for every p in 0.01..0.99 gives RMSE 0.01 exactly.
    let lv1 = &experiments[2]["fits"][0];
    assert_eq!(lv1["r_squared"], serde_json::Value::Null);
    assert!((lv1["rmse"].as_f64().unwrap() - 0.01).abs() < 1e-12);
}
