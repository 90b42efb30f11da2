//! External vehicles in command mode: a controller outside the launcher
//! gives their commands. A controller that applies the built-in law gives
//! the built-in run byte for byte (V2V delay, loss, lag and perturbation
//! included); each way a controller can fail ends the run in bounded time
//! with an error naming the vehicle and the step, and a readable recording.

mod common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{client, free_endpoint, json, platoon, state_payloads, stderr, with_sets};
use platoon_messages::Observation;
use platoon_model::composition::Role;
use platoon_model::laws::{CarFollowing, Law, Situation};
use platoon_model::roster::Roster;
use platoon_model::scenario::Scenario;
use platoon_nodes::{controller, spec, Ended};

fn path_str(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

/// `platoon launch launch/ring.toml` with `sets`, its vehicles `external`
/// left to a controller on `endpoint`.
fn spawn_launch(sets: &[&str], extra: &[&str], endpoint: &str, run: &str, record: &Path) -> Child {
    let mut args = with_sets("launch", sets, extra);
    args.extend([
        "--listen",
        endpoint,
        "--run",
        run,
        "--record",
        path_str(record),
    ]);
    common::spawn_platoon(&args)
}

/// A hand-written controller of vehicle 3 on `session`: it answers the
/// observation of step k with a command of 0 for step `answer(k)`, if any.
async fn answer_vehicle_3(
    session: &zenoh::Session,
    run: &str,
    answer: impl Fn(u64) -> Option<u64> + Send + Sync + 'static,
) -> zenoh::pubsub::Subscriber<()> {
    use platoon_messages::{codec, topics, Command as Cmd};
    use zenoh::Wait;
    let publisher = session
        .declare_publisher(topics::command(run, 3))
        .await
        .unwrap();
    session
        .declare_subscriber(topics::observation(run, 3))
        .callback(move |sample| {
            let o: Observation = codec::decode(&sample.payload().to_bytes()).unwrap();
            if let Some(step) = answer(o.step) {
                let command = Cmd {
                    step,
                    acceleration: 0.0,
                };
                publisher.put(codec::encode(&command)).wait().unwrap();
            }
        })
        .await
        .unwrap()
}

/// Drives vehicles `ids` of the run on `endpoint` with `control`, which
/// gets the built-in law of the vehicle with each observation.
fn drive(
    endpoint: &str,
    run: &str,
    ids: &[u32],
    mut control: impl FnMut(&Observation, &Law) -> f64 + Send + 'static,
) -> Ended {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let session = client(endpoint).await;
        let spec = spec::fetch(&session, run, Duration::from_secs(30))
            .await
            .unwrap();
        let laws = spec.roster.laws();
        let ended = controller::drive(&session, &spec, ids, move |o| {
            control(o, &laws[o.id as usize])
        })
        .await
        .unwrap();
        session.close().await.unwrap();
        ended
    })
}

fn built_in(o: &Observation, law: &Law) -> f64 {
    law.acceleration(&Situation::from_observation(o))
}

/// The first vehicle of `role` in the roster of `sets`.
fn first(sets: &[&str], role: Role) -> u32 {
    let mut scenario = Scenario::from_launch_file(include_str!("../launch/ring.toml")).unwrap();
    for set in sets {
        scenario.assign(set).unwrap();
    }
    let roster = Roster::build(&scenario);
    roster.vehicles.iter().find(|v| v.role == role).unwrap().id
}

fn wait(child: Child) -> Output {
    child.wait_with_output().expect("the launcher ends")
}

#[test]
fn a_controller_with_the_built_in_law_gives_the_built_in_run_byte_for_byte() {
    let sets = [
        "strategy=BS-CS",
        "duration=20",
        "warmup=5",
        "delay_steps=2",
        "loss=0.2",
        "lag=0.3",
        "perturbation.vehicle=0",
        "perturbation.at=2",
        "perturbation.duration=3",
        "perturbation.accel=-4",
    ];
    let dir = tempfile::tempdir().unwrap();
    let inline = dir.path().join("inline.mcap");
    let mut expected = json(&platoon(&with_sets(
        "run",
        &sets,
        &["--record", path_str(&inline)],
    )));
    let expected_states = state_payloads(&inline);
    // An HV, a leader (its gap behind by V2V) and a follower (its leader).
    let ids = [
        first(&sets, Role::HV),
        first(&sets, Role::LV1),
        first(&sets, Role::PV),
    ];
    let list = ids.map(|id| id.to_string()).join(",");
    expected["external"] = serde_json::json!(ids);
    for hosting in ["tasks", "workers:2"] {
        let endpoint = free_endpoint();
        let run = format!("ext-{}", hosting.replace(':', "-"));
        let recording = dir.path().join(format!("{run}.mcap"));
        let extra = ["--hosting", hosting, "--external", &list];
        let launch = spawn_launch(&sets, &extra, &endpoint, &run, &recording);
        assert_eq!(drive(&endpoint, &run, &ids, built_in), Ended::Stopped);
        let output = wait(launch);
        assert_eq!(json(&output), expected, "summary in {hosting}");
        assert!(
            state_payloads(&recording) == expected_states,
            "states in {hosting} differ from the built-in run"
        );
        let info = platoon(&["info", path_str(&recording)]);
        let text = String::from_utf8_lossy(&info.stdout);
        assert!(
            text.contains(&format!(
                "external     {}  (commands",
                platoon_model::ids::format(&{
                    let mut sorted = ids;
                    sorted.sort_unstable();
                    sorted
                })
            )),
            "{text}"
        );
    }
}

/// Runs 600 steps with vehicle 3 external under a controller that applies
/// the built-in law but commands `bad` at step 50; the launcher's output.
fn failing_run(name: &str, bad: f64) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("failed.mcap");
    let sets = ["duration=60", "warmup=5"];
    let started = Instant::now();
    let launch = spawn_launch(&sets, &["--external", "3"], &endpoint, name, &recording);
    let ended = drive(&endpoint, name, &[3], move |o, law| match o.step {
        50 => bad,
        _ => built_in(o, law),
    });
    assert!(matches!(ended, Ended::Aborted(_)), "{ended:?}");
    let output = wait(launch);
    assert!(started.elapsed() < Duration::from_secs(30), "bounded time");
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let info = platoon(&["info", path_str(&recording)]);
    assert!(info.status.success(), "{}", stderr(&info));
    output
}

#[test]
fn a_nan_command_ends_the_run_naming_vehicle_and_step() {
    for (name, bad, shown) in [
        ("ext-nan", f64::NAN, "NaN"),
        ("ext-inf", f64::INFINITY, "inf"),
    ] {
        let text = stderr(&failing_run(name, bad));
        let expected = format!("the command for vehicle 3 at step 50 is {shown} (not finite)");
        assert!(text.contains(&expected), "{text}");
    }
}

/// Launches 600 steps with vehicle 3 external (`extra` options) under a
/// hand-written controller that answers observation k with `answer(k)`
/// (the step it claims, or nothing); the launcher's output, after checking
/// that the run failed in bounded time with a readable recording.
fn hand_controlled_run(
    name: &str,
    extra: &[&str],
    answer: impl Fn(u64) -> Option<u64> + Send + Sync + 'static,
) -> String {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("failed.mcap");
    let sets = ["duration=60", "warmup=5"];
    let mut options = vec!["--external", "3"];
    options.extend_from_slice(extra);
    let started = Instant::now();
    let launch = spawn_launch(&sets, &options, &endpoint, name, &recording);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let output = runtime.block_on(async {
        let session = client(&endpoint).await;
        let _controller = answer_vehicle_3(&session, name, answer).await;
        tokio::task::spawn_blocking(move || wait(launch))
            .await
            .unwrap()
    });
    assert!(started.elapsed() < Duration::from_secs(30), "bounded time");
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(platoon(&["info", path_str(&recording)]).status.success());
    stderr(&output)
}

#[test]
fn a_command_for_the_wrong_step_ends_the_run_naming_vehicle_and_step() {
    // Answering step 50 as if it were 49.
    let text = hand_controlled_run("ext-wrong", &[], |k| Some(if k == 50 { 49 } else { k }));
    assert!(
        text.contains("a command for vehicle 3 at step 49 while step 50 was due"),
        "{text}"
    );
}

#[test]
fn a_missing_command_ends_the_run_within_the_step_timeout() {
    // Every step up to 49 answered, then silence.
    let extra = ["--step-timeout", "1"];
    let text = hand_controlled_run("ext-missing", &extra, |k| (k < 50).then_some(k));
    assert!(
        text.contains(
            "step 51: no state from vehicle(s) [3] within 1s \
             (external [3]: no command for step 50 from the controller)"
        ),
        "{text}"
    );
}

#[test]
fn a_late_command_ends_the_run_within_the_step_timeout() {
    // The answer to step 50 comes 2 s late, after the 1 s step timeout.
    let extra = ["--step-timeout", "1"];
    let text = hand_controlled_run("ext-late", &extra, |k| {
        if k == 50 {
            std::thread::sleep(Duration::from_secs(2));
        }
        Some(k)
    });
    assert!(
        text.contains("(external [3]: no command for step 50 from the controller)"),
        "{text}"
    );
}

#[test]
fn a_controller_whose_launcher_is_killed_ends_naming_the_step() {
    // SIGKILL: the launcher never undeclares the clock's token; the link's
    // end takes it away, which a watch with history hears.
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("killed-launcher.mcap");
    let sets = ["duration=3600", "warmup=5"];
    let mut launch = spawn_launch(
        &sets,
        &["--external", "3"],
        &endpoint,
        "ext-launcher-killed",
        &recording,
    );
    let pid = launch.id() as i32;
    let ended = drive(&endpoint, "ext-launcher-killed", &[3], move |o, law| {
        if o.step == 20 {
            // SAFETY: kill(2) on the launcher this test started.
            unsafe { libc::kill(pid, libc::SIGKILL) };
        }
        built_in(o, law)
    });
    assert_eq!(
        ended,
        Ended::Aborted("the clock left the run at step 20".into())
    );
    assert!(launch.wait().unwrap().code().is_none(), "killed");
}

#[test]
fn a_killed_controller_ends_the_run_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("killed.mcap");
    // An hour: far longer than the second the controller lives.
    let sets = ["duration=3600", "warmup=5"];
    let started = Instant::now();
    let mut args = with_sets("launch", &sets, &["--external", "3"]);
    let record = path_str(&recording);
    args.extend([
        "--listen",
        &endpoint,
        "--run",
        "ext-killed",
        "--record",
        record,
    ]);
    let launch = common::Watched::spawn(&args);
    let example = Path::new(env!("CARGO_BIN_EXE_platoon"))
        .parent()
        .unwrap()
        .join("examples/external_controller");
    let mut controller = Command::new(&example)
        .args([
            "--run",
            "ext-killed",
            "--connect",
            &endpoint,
            "--vehicles",
            "3",
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", example.display()));
    // The lockstep starts once the controller is there.
    launch.wait_for(common::LOCKSTEP_STARTS, Duration::from_secs(30));
    controller.kill().unwrap();
    controller.wait().unwrap();
    let output = launch.wait();
    assert!(started.elapsed() < Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(
        text.contains("the controller of vehicle 3 left the run at step"),
        "{text}"
    );
    assert!(platoon(&["info", path_str(&recording)]).status.success());
}

#[test]
fn a_run_without_its_controller_names_who_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let output = platoon(&with_sets(
        "launch",
        &["duration=10", "warmup=5"],
        &[
            "--external",
            "3",
            "--startup-timeout",
            "1",
            "--record",
            path_str(&dir.path().join("alone.mcap")),
        ],
    ));
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(
        text.contains(
            "vehicle/3 (external: no command from its controller for its step-0 observation)"
        ),
        "{text}"
    );
    // The inline engine has no bus for a controller: bad input.
    let output = platoon(&with_sets("run", &["external=3"], &[]));
    common::assert_bad_input(&output, "external vehicles run with `platoon launch`");
}

#[test]
fn a_whole_vehicle_outside_the_launcher_joins_the_run_byte_for_byte() {
    // Node mode: the launcher hosts every vehicle but 3 and 17; outside
    // processes are them (here `platoon node vehicle`, as any program
    // speaking the protocol would be).
    let sets = ["strategy=BS-CS", "duration=20", "warmup=5", "delay_steps=1"];
    let dir = tempfile::tempdir().unwrap();
    let inline = dir.path().join("inline.mcap");
    let expected = json(&platoon(&with_sets(
        "run",
        &sets,
        &["--record", path_str(&inline)],
    )));
    for hosting in ["tasks", "workers:2"] {
        let endpoint = free_endpoint();
        let run = format!("outside-{}", hosting.replace(':', "-"));
        let recording = dir.path().join(format!("{run}.mcap"));
        let extra = ["--hosting", hosting, "--outside", "3,17"];
        let launch = spawn_launch(&sets, &extra, &endpoint, &run, &recording);
        let vehicles: Vec<Child> = ["3", "17"]
            .iter()
            .map(|id| {
                Command::new(env!("CARGO_BIN_EXE_platoon"))
                    .args(["node", "vehicle", "--id", id, "--run", &run])
                    .args(["--connect", &endpoint])
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let output = wait(launch);
        assert_eq!(json(&output), expected, "summary in {hosting}");
        for vehicle in vehicles {
            let done = vehicle.wait_with_output().unwrap();
            assert!(done.status.success(), "{}", stderr(&done));
        }
        assert!(
            state_payloads(&recording) == state_payloads(&inline),
            "states in {hosting} differ from the inline run"
        );
    }
    // Without its outside vehicle the run names it.
    let output = platoon(&with_sets(
        "launch",
        &sets,
        &["--outside", "3", "--startup-timeout", "1", "--no-record"],
    ));
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("no answer from vehicle/3"),
        "{}",
        stderr(&output)
    );
    let output = platoon(&with_sets(
        "launch",
        &sets,
        &["--outside", "3", "--external", "3"],
    ));
    common::assert_bad_input(&output, "vehicle 3 is both --outside");
}

/// A message another program slips onto the bus: its key and payload.
type Forged = (String, Vec<u8>);

/// Vehicle 3 of a 600-step run, external: the test is its controller (the
/// built-in law) and, at step 50, before it answers, publishes `forge`'s
/// messages through its own session, so they reach the run before vehicle
/// 3's step-51 state does. The launcher's output and the recording.
fn forged_run(
    name: &'static str,
    hosting: &str,
    forge: fn(&str) -> Vec<Forged>,
) -> (Output, tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = free_endpoint();
    let recording = dir.path().join("forged.mcap");
    let sets = ["duration=60", "warmup=5"];
    let extra = ["--external", "3", "--hosting", hosting];
    let launch = spawn_launch(&sets, &extra, &endpoint, name, &recording);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        use zenoh::Wait;
        let session = client(&endpoint).await;
        let spec = spec::fetch(&session, name, Duration::from_secs(30))
            .await
            .unwrap();
        let laws = spec.roster.laws();
        // Declared before the run starts: a client's first `put` on a key
        // may go nowhere while Zenoh still learns who subscribes to it.
        let mut forged = Vec::new();
        for (key, payload) in forge(name) {
            let publisher = platoon_nodes::bus::lockstep_publisher(&session, key).await;
            forged.push((publisher.unwrap(), payload));
        }
        let ended = controller::drive(&session, &spec, &[3], move |o| {
            if o.step == 50 {
                for (publisher, payload) in &forged {
                    publisher.put(payload.clone()).wait().unwrap();
                }
            }
            built_in(o, &laws[o.id as usize])
        })
        .await
        .unwrap();
        drop(ended);
        session.close().await.unwrap();
    });
    (wait(launch), dir, recording)
}

#[test]
fn forged_states_ticks_and_control_change_nothing() {
    use platoon_messages::{codec, topics, Control, Tick, VehicleState};
    let forge = |run: &str| {
        let state = |id, step| VehicleState {
            id,
            step,
            t: 0.0,
            x: 1.0,
            v: 30.0,
            a: 0.0,
        };
        let tick = |step| Tick { step, t: 0.0 };
        vec![
            // Once this stalled the run and landed in the recording; 26 is
            // read across the seam of workers:2 (by 27).
            (
                topics::vehicle_state(run, 2),
                codec::encode(&state(2, u64::MAX)),
            ),
            (
                topics::vehicle_state(run, 26),
                codec::encode(&state(26, u64::MAX)),
            ),
            (topics::vehicle_state(run, 4), codec::encode(&state(4, 400))),
            (topics::clock(run), codec::encode(&tick(7))),
            (topics::clock(run), codec::encode(&tick(1 << 40))),
            // Not from the run's clock (no identity attached): ignored,
            // though the tick is for the step under way.
            (topics::clock(run), codec::encode(&tick(50))),
            (topics::control(run), codec::encode(&Control::Stop)),
            (
                topics::control(run),
                codec::encode(&Control::Error {
                    message: "forged".into(),
                }),
            ),
        ]
    };
    let dir = tempfile::tempdir().unwrap();
    let inline = dir.path().join("inline.mcap");
    let mut expected = json(&platoon(&with_sets(
        "run",
        &["duration=60", "warmup=5"],
        &["--record", path_str(&inline)],
    )));
    expected["external"] = serde_json::json!([3]);
    for (name, hosting) in [("forged-tasks", "tasks"), ("forged-workers", "workers:2")] {
        let (output, _dir, recording) = forged_run(name, hosting, forge);
        let text = stderr(&output);
        assert!(output.status.success(), "{hosting}: {text}");
        assert!(text.contains("outside the lockstep's window"), "{text}");
        assert!(text.contains("from another clock than the run's"), "{text}");
        assert_eq!(json(&output), expected, "{hosting}");
        assert!(
            state_payloads(&recording) == state_payloads(&inline),
            "{hosting}"
        );
        // The recording holds exactly what the run used: it reads as consistent.
        let analysis = json(&platoon(&["analyze", path_str(&recording), "--json"]));
        assert_eq!(analysis["mean_speed"], expected["mean_speed"]);
    }
}

#[test]
fn two_different_states_of_one_vehicle_and_step_end_the_run_naming_them() {
    use platoon_messages::{codec, topics, VehicleState};
    // Copies of vehicle 3's states of steps 50 and 51 with other values,
    // sent as its step-50 observation comes: the clock is then collecting
    // step 50 (and sees a second state of 50) or 51 (and sees the forged 51
    // before the real one, which waits for this controller's command).
    let forge = |run: &str| {
        // Well-formed (its step's time, finite values): only their values lie.
        let forged = |step: u64| VehicleState {
            id: 3,
            step,
            t: step as f64 * 0.1,
            x: 1.0,
            v: 30.0,
            a: 0.0,
        };
        let key = topics::vehicle_state(run, 3);
        vec![
            (key.clone(), codec::encode(&forged(50))),
            (key, codec::encode(&forged(51))),
        ]
    };
    let (output, _dir, recording) = forged_run("forged-twin", "tasks", forge);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(
        text.contains("two different states of vehicle 3 at step 50")
            || text.contains("two different states of vehicle 3 at step 51"),
        "{text}"
    );
    // The recording is closed and readable (it keeps the first copy it got).
    let info = platoon(&["info", path_str(&recording)]);
    assert!(info.status.success(), "{}", stderr(&info));
}

#[test]
fn a_second_clock_for_a_live_run_refuses_to_start() {
    // The first run waits for an observer, so it is surely live.
    let endpoint = free_endpoint();
    let sets = ["duration=10", "warmup=5"];
    let first = Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(with_sets(
            "launch",
            &sets,
            &["--run", "dup", "--listen", &endpoint],
        ))
        .args(["--observers", "1", "--no-record"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let session = runtime.block_on(async {
        let session = client(&endpoint).await;
        common::clock_of(&session, "dup").await;
        session
    });
    let second = platoon(&with_sets(
        "launch",
        &sets,
        &["--run", "dup", "--connect", &endpoint, "--no-record"],
    ));
    assert_eq!(second.status.code(), Some(1), "{}", stderr(&second));
    assert!(
        stderr(&second).contains("run dup already has a clock on this network"),
        "{}",
        stderr(&second)
    );
    // The first run is untouched: its observer comes, and it ends well.
    let output = runtime.block_on(async {
        let _token = session
            .liveliness()
            .declare_token(platoon_messages::topics::alive("dup", "observer/test"))
            .await
            .unwrap();
        tokio::task::spawn_blocking(move || wait(first))
            .await
            .unwrap()
    });
    assert!(output.status.success(), "{}", stderr(&output));
}
