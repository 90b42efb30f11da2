//! Secured runs (launch/secure/, docs/security.md): mutual TLS, user and
//! password, and access control, all Zenoh's own. A secured run equals
//! inline mode in every hosting; a session without credentials cannot join;
//! an observer the rules let only read cannot publish a state, a tick or a
//! control message, even one carrying the clock's identity, which in an
//! unsecured run does end the run.

mod common;

use std::path::PathBuf;
use std::process::{Child, Output};
use std::time::Duration;

use common::{json, platoon, stderr, with_sets};
use platoon_messages::{codec, topics, Control, Tick, VehicleState};
use zenoh::Wait;

/// A change to a session's configuration.
type Edit = fn(&mut zenoh::Config);

const SETS: [&str; 2] = ["duration=30", "warmup=5"];

/// The example's configurations with certificates made for this test, in
/// a folder of its own, the launcher on a free port.
struct Secure {
    dir: tempfile::TempDir,
    endpoint: String,
}

impl Secure {
    fn new() -> Secure {
        let dir = tempfile::tempdir().unwrap();
        let port = common::free_endpoint()
            .rsplit(':')
            .next()
            .unwrap()
            .to_string();
        common::secure_example(dir.path(), &[], |text| {
            text.replace("127.0.0.1:7447", &format!("127.0.0.1:{port}"))
        });
        Secure {
            dir,
            endpoint: format!("tls/127.0.0.1:{port}"),
        }
    }

    fn config(&self, role: &str) -> PathBuf {
        self.dir.path().join(format!("{role}.json5"))
    }

    fn config_str(&self, role: &str) -> String {
        self.config(role).display().to_string()
    }

    /// A client session with the role's configuration, edited by `edit`
    /// (which may take credentials away); one try of at most 3 s.
    async fn session(
        &self,
        role: &str,
        edit: impl FnOnce(&mut zenoh::Config),
    ) -> zenoh::Result<zenoh::Session> {
        let mut config = zenoh::Config::from_file(self.config(role)).unwrap();
        config
            .insert_json5("connect/endpoints", &format!("[\"{}\"]", self.endpoint))
            .unwrap();
        config.insert_json5("connect/timeout_ms", "3000").unwrap();
        edit(&mut config);
        zenoh::open(config).await
    }
}

/// `platoon launch launch/ring.toml` on the secured bus (`extra` says
/// `--record` or `--no-record`).
fn spawn_secured(secure: &Secure, run: &str, extra: &[&str]) -> Child {
    let launcher = secure.config_str("launcher");
    let worker = secure.config_str("worker");
    let mut args = with_sets("launch", &SETS, &["--run", run]);
    args.extend(["--zenoh-config", &launcher, "--worker-config", &worker]);
    args.extend_from_slice(extra);
    common::spawn_platoon(&args)
}

fn wait(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

fn inline() -> serde_json::Value {
    json(&platoon(&with_sets("run", &SETS, &[])))
}

#[test]
fn secured_runs_equal_inline_mode_in_every_hosting() {
    let secure = Secure::new();
    let inline_recording = secure.dir.path().join("inline.mcap");
    let record = inline_recording.display().to_string();
    let expected = json(&platoon(&with_sets("run", &SETS, &["--record", &record])));
    for hosting in ["tasks", "workers:2", "processes"] {
        let run = format!("secure-{}", hosting.replace(':', "-"));
        let recording = secure.dir.path().join(format!("{run}.mcap"));
        let record = recording.display().to_string();
        let extra = ["--hosting", hosting, "--record", &record];
        let output = wait(spawn_secured(&secure, &run, &extra));
        assert!(output.status.success(), "{hosting}: {}", stderr(&output));
        assert_eq!(json(&output), expected, "{hosting}");
        assert!(
            common::state_payloads(&recording) == common::state_payloads(&inline_recording),
            "{hosting}: the recordings' states differ"
        );
    }
}

/// Forgeries an observer tries once it heard the clock's first tick, with
/// the identity that tick carried: a state for vehicle 3 at the next step,
/// the next tick, a Stop and an Error.
fn forgeries(run: &str, tick: Tick) -> Vec<(String, Vec<u8>)> {
    let state = VehicleState {
        id: 3,
        step: tick.step + 1,
        t: (tick.step + 1) as f64 * 0.1,
        x: 1.0,
        v: 30.0,
        a: 0.0,
    };
    let next = Tick {
        step: tick.step + 1,
        t: tick.t + 0.1,
    };
    vec![
        (topics::vehicle_state(run, 3), codec::encode(&state)),
        (topics::clock(run), codec::encode(&next)),
        (topics::control(run), codec::encode(&Control::Stop)),
        (
            topics::control(run),
            codec::encode(&Control::Error {
                message: "forged".into(),
            }),
        ),
    ]
}

/// Watches run `run` on `session` as observer `observer/test` and, at the
/// first tick, publishes [`forgeries`] with that tick's attachment; returns
/// the distinct (vehicle, step) states it saw once the run's launcher ends.
async fn observe_and_forge(session: zenoh::Session, run: &str, launch: Child) -> (Output, usize) {
    let seen = std::sync::Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
    let _states = {
        let seen = seen.clone();
        session
            .declare_subscriber(topics::all_vehicle_states(run))
            .callback(move |sample| {
                if let Ok(state) = codec::decode::<VehicleState>(&sample.payload().to_bytes()) {
                    seen.lock().unwrap().insert((state.id, state.step));
                }
            })
            .await
            .unwrap()
    };
    let (first_tick, ticks) = std::sync::mpsc::sync_channel(1);
    let _ticks = session
        .declare_subscriber(topics::clock(run))
        .callback(move |sample| {
            let tick = codec::decode::<Tick>(&sample.payload().to_bytes()).unwrap();
            let attachment = sample.attachment().map(|a| a.to_bytes().to_vec());
            let _ = first_tick.try_send((tick, attachment));
        })
        .await
        .unwrap();
    let mut publishers = Vec::new();
    for (key, payload) in forgeries(run, Tick { step: 0, t: 0.0 }) {
        let publisher = session.declare_publisher(key.clone()).await.unwrap();
        publishers.push((key, publisher, payload.len()));
    }
    let _token = session
        .liveliness()
        .declare_token(topics::alive(run, "observer/test"))
        .await
        .unwrap();
    let (tick, attachment) = tokio::task::spawn_blocking(move || ticks.recv().unwrap())
        .await
        .unwrap();
    let attachment = attachment.expect("the clock's ticks carry its identity");
    for ((_, publisher, _), (_, payload)) in publishers.iter().zip(forgeries(run, tick)) {
        publisher
            .put(payload)
            .attachment(attachment.clone())
            .wait()
            .unwrap();
    }
    let output = tokio::task::spawn_blocking(move || wait(launch))
        .await
        .unwrap();
    let count = seen.lock().unwrap().len();
    session.close().await.unwrap();
    (output, count)
}

#[test]
fn without_credentials_no_session_joins_and_a_reader_cannot_publish() {
    let secure = Secure::new();
    let run = "secure-rules";
    // The run waits for its observer: every try below meets a live run.
    // With workers the launcher listens on the configuration's endpoint
    // (where the observer connects) and on its own for the workers.
    let extra = ["--observers", "1", "--hosting", "workers:2", "--no-record"];
    let launch = spawn_secured(&secure, run, &extra);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (output, seen) = runtime.block_on(async {
        // Before the launcher listens, every try fails anyway: wait for it.
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let observer = loop {
            match secure.session("observer", |_| {}).await {
                Ok(session) => break session,
                Err(e) if std::time::Instant::now() > deadline => {
                    panic!("no session on the configuration's endpoint: {e}")
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        };
        let tries: [(&str, Edit); 4] = [
            ("no client certificate (mutual TLS)", |c| {
                c.insert_json5("transport/link/tls/enable_mtls", "false")
                    .unwrap();
            }),
            ("no user and password", |c| {
                c.insert_json5("transport/auth/usrpwd", "{}").unwrap();
            }),
            ("a wrong password", |c| {
                c.insert_json5("transport/auth/usrpwd/password", "\"guess\"")
                    .unwrap();
            }),
            ("the worker's user with the observer's password", |c| {
                c.insert_json5("transport/auth/usrpwd/user", "\"worker\"")
                    .unwrap();
            }),
        ];
        for (what, edit) in tries {
            let session = secure.session("observer", edit).await;
            assert!(session.is_err(), "a session with {what} joined the run");
        }
        // Plain TCP to the TLS port: no session either.
        let mut plain = zenoh::Config::default();
        let tcp = secure.endpoint.replace("tls/", "tcp/");
        plain
            .insert_json5("connect/endpoints", &format!("[\"{tcp}\"]"))
            .unwrap();
        plain.insert_json5("connect/timeout_ms", "3000").unwrap();
        plain.insert_json5("mode", "\"client\"").unwrap();
        plain
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        assert!(
            zenoh::open(plain).await.is_err(),
            "a plain TCP session joined"
        );
        observe_and_forge(observer, run, launch).await
    });
    // Nothing the observer published reached the run: it ends well, as
    // inline mode does, and the observer read every state of its 300 steps.
    assert!(output.status.success(), "{}", stderr(&output));
    let expected = inline();
    assert_eq!(json(&output), expected);
    let vehicles = expected["vehicles"].as_u64().unwrap() as usize;
    assert_eq!(seen, vehicles * 301);
}

#[test]
fn in_an_unsecured_run_a_forger_with_the_clocks_identity_can_still_end_it() {
    // What docs/security.md says the secured configuration is for: the
    // same observer and forgeries, on a bus without rules.
    let endpoint = common::free_endpoint();
    let run = "unsecured-forger";
    let mut args = with_sets("launch", &SETS, &["--run", run, "--no-record"]);
    args.extend(["--listen", &endpoint, "--observers", "1"]);
    let launch = common::spawn_platoon(&args);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (output, _) = runtime.block_on(async {
        let bus = platoon_nodes::bus::BusOptions {
            mode: Some(zenoh::config::WhatAmI::Client),
            connect: vec![endpoint.clone()],
            connect_patience: Some(Duration::from_secs(30)),
            ..Default::default()
        };
        observe_and_forge(bus.open().await.unwrap(), run, launch).await
    });
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    // The forged state conflicts with vehicle 3's, or the forged Error or
    // Stop comes first: the run ends either way, and says so.
    assert!(
        text.contains("two different states of vehicle 3")
            || text.contains("forged")
            || text.contains("stopped")
            || text.contains("left the run"),
        "{text}"
    );
}
