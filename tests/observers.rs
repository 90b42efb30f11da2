//! Outside observers: `--observers N` holds the start until N observer
//! tokens are in, so an observer sees every state of the run; one that
//! stalls the lockstep is dropped by Zenoh and named in a warning.

mod common;

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{free_endpoint, stderr, with_sets};
use platoon_messages::{codec, topics, VehicleState};
use platoon_nodes::bus::BusOptions;

/// Launches `sets` on `endpoint` waiting for one observer.
fn launch(sets: &[&str], endpoint: &str, run: &str) -> std::process::Child {
    let extra = [
        "--observers",
        "1",
        "--listen",
        endpoint,
        "--run",
        run,
        "--no-record",
    ];
    common::spawn_platoon(&with_sets("launch", sets, &extra))
}

/// Joins `run` on `endpoint` as observer `name`: `seen` hears every state,
/// then the token is declared (after the subscription, so the clock's seeing
/// it means the subscription is in).
async fn observe(
    endpoint: &str,
    run: &str,
    name: &str,
    seen: impl Fn(VehicleState) + Send + Sync + 'static,
) -> (
    zenoh::Session,
    zenoh::pubsub::Subscriber<()>,
    zenoh::liveliness::LivelinessToken,
) {
    let bus = BusOptions {
        mode: Some(zenoh::config::WhatAmI::Client),
        connect: vec![endpoint.to_string()],
        connect_patience: Some(Duration::from_secs(30)),
        ..BusOptions::default()
    };
    let session = bus.open().await.unwrap();
    let subscriber = session
        .declare_subscriber(topics::all_vehicle_states(run))
        .callback(move |sample| {
            if let Ok(state) = codec::decode::<VehicleState>(&sample.payload().to_bytes()) {
                seen(state);
            }
        })
        .await
        .unwrap();
    let token = session
        .liveliness()
        .declare_token(topics::alive(run, &format!("observer/{name}")))
        .await
        .unwrap();
    (session, subscriber, token)
}

#[test]
fn an_observer_holds_the_start_and_sees_every_state() {
    let endpoint = free_endpoint();
    let launcher = launch(&["duration=20", "warmup=5"], &endpoint, "observed");
    let seen = Arc::new(Mutex::new(BTreeSet::new()));
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let output = runtime.block_on(async {
        // The observer comes once the run's clock is there: it holds the
        // start, or it would miss step 0.
        common::clock_of(&common::client(&endpoint).await, "observed").await;
        let record = seen.clone();
        let (_session, _subscriber, token) = observe(&endpoint, "observed", "test", move |s| {
            record.lock().unwrap().insert((s.id, s.step));
        })
        .await;
        // It leaves once it has all it came for; the launcher waits (5 s at
        // most) for observers that held the start to leave before it closes.
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while seen.lock().unwrap().len() < 55 * 201 && std::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        drop(token);
        tokio::task::spawn_blocking(move || launcher.wait_with_output().unwrap())
            .await
            .unwrap()
    });
    assert!(output.status.success(), "{}", stderr(&output));
    let seen = seen.lock().unwrap();
    // 55 vehicles x 201 steps, step 0 included.
    assert_eq!(seen.len(), 55 * 201);
    assert!(seen.contains(&(54, 0)) && seen.contains(&(54, 200)));
}

#[test]
fn an_observer_that_stalls_the_lockstep_is_dropped_and_named() {
    // 12 000 steps: far more data than the socket buffers of a stalled
    // subscriber hold, so the lockstep blocks on it until Zenoh drops it.
    let endpoint = free_endpoint();
    let launcher = launch(&["duration=1200", "warmup=5"], &endpoint, "stalled");
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (output, zid) = runtime.block_on(async {
        let stalled = std::sync::atomic::AtomicBool::new(false);
        let (session, _subscriber, _token) = observe(&endpoint, "stalled", "slow", move |s| {
            // Blocks Zenoh's receiving thread once, mid-run, longer than
            // Zenoh lets a link stay blocked (5 s).
            if s.step == 100 && !stalled.swap(true, std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_secs(8));
            }
        })
        .await;
        let zid = session.zid().to_string();
        let output = tokio::task::spawn_blocking(move || launcher.wait_with_output().unwrap())
            .await
            .unwrap();
        (output, zid)
    });
    let text = stderr(&output);
    // The run goes on without it, and the launcher says whom it dropped.
    assert!(output.status.success(), "{text}");
    let dropped =
        format!("Unable to push non droppable network message to {zid}. Closing transport!");
    assert!(text.contains(&dropped), "{dropped:?} not in {text}");
}
