//! Lockstep throughput on Zenoh against the raw exchange measured in the same
//! run: 100 vehicles, each waiting for its predecessor's state of the step
//! and publishing a 44-byte state on every tick, with a clock barrier; no law,
//! no recorder, one shared session. Then the real launcher (laws on) in
//! `tasks` with and without the recorder, `workers:2` and `processes`.
//!
//! `cargo bench --bench lockstep`

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use platoon_launch::{Hosting, LaunchOptions};
use platoon_model::run::RunSpec;
use platoon_model::scenario::Scenario;
use platoon_nodes::bus::{forward, lockstep_publisher, BusOptions};
use platoon_nodes::clock::ClockOptions;
use tokio::sync::mpsc;

const VEHICLES: u32 = 100;

/// Tick value that asks every raw vehicle for its step-0 state.
const HELLO: u64 = u64::MAX;

fn state_payload(id: u32, step: u64) -> Vec<u8> {
    let mut payload = vec![0u8; 44];
    payload[0..4].copy_from_slice(&id.to_le_bytes());
    payload[4..12].copy_from_slice(&step.to_le_bytes());
    payload
}

/// One raw vehicle: on tick k, once it holds its predecessor's step-k state,
/// publishes its step-(k+1) state. No law.
async fn raw_vehicle(
    session: zenoh::Session,
    i: u32,
    steps: u64,
) -> (
    Vec<zenoh::pubsub::Subscriber<()>>,
    tokio::task::JoinHandle<()>,
) {
    let pred = (i + VEHICLES - 1) % VEHICLES;
    let (events, mut inbox) = mpsc::unbounded_channel::<(bool, u64)>();
    let keep = vec![
        forward(
            &session,
            format!("raw/state/{pred}"),
            events.clone(),
            |_, p| Some((false, u64::from_le_bytes(p[4..12].try_into().unwrap()))),
        )
        .await
        .unwrap(),
        forward(&session, "raw/tick".into(), events, |_, p| {
            Some((true, u64::from_le_bytes(p[0..8].try_into().unwrap())))
        })
        .await
        .unwrap(),
    ];
    let publisher = lockstep_publisher(&session, format!("raw/state/{i}"))
        .await
        .unwrap();
    let task = tokio::spawn(async move {
        let (mut tick, mut have, mut step) = (None, 0u64, 0u64);
        while let Some((is_tick, s)) = inbox.recv().await {
            match (is_tick, s) {
                (true, HELLO) if step == 0 => publisher.put(state_payload(i, 0)).await.unwrap(),
                (true, s) => tick = Some(s),
                (false, s) => have = have.max(s + 1),
            }
            if tick == Some(step) && have > step {
                step += 1;
                tick = None;
                publisher.put(state_payload(i, step)).await.unwrap();
            }
            if step == steps {
                break;
            }
        }
    });
    (keep, task)
}

/// The clock of the raw exchange: Hello until every step-0 state is in (and
/// at least `settle`, so remote declarations have arrived), then the lockstep.
async fn raw_clock(session: &zenoh::Session, steps: u64, settle: Duration) -> f64 {
    let (to_clock, mut inbox) = mpsc::unbounded_channel::<(u32, u64)>();
    let _states = forward(session, "raw/state/*".into(), to_clock, |_, p| {
        Some((
            u32::from_le_bytes(p[0..4].try_into().unwrap()),
            u64::from_le_bytes(p[4..12].try_into().unwrap()),
        ))
    })
    .await
    .unwrap();
    let ticks = lockstep_publisher(session, "raw/tick".into())
        .await
        .unwrap();
    let started = Instant::now();
    let mut seen = vec![false; VEHICLES as usize];
    while seen.iter().any(|s| !s) || started.elapsed() < settle {
        ticks.put(HELLO.to_le_bytes().to_vec()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        while let Ok((id, 0)) = inbox.try_recv() {
            seen[id as usize] = true;
        }
    }
    tokio::time::sleep(Duration::from_millis(50)).await;
    while inbox.try_recv().is_ok() {}
    let started = Instant::now();
    for k in 0..steps {
        ticks.put(k.to_le_bytes().to_vec()).await.unwrap();
        let mut count = 0;
        while count < VEHICLES {
            let (_, step) = tokio::time::timeout(Duration::from_secs(10), inbox.recv())
                .await
                .expect("a raw state")
                .unwrap();
            if step == k + 1 {
                count += 1;
            }
        }
    }
    steps as f64 / started.elapsed().as_secs_f64()
}

/// The raw exchange on one shared session: steps per second.
async fn raw_shared(steps: u64) -> f64 {
    let session = BusOptions::default().open().await.unwrap();
    let mut keep = Vec::new();
    for i in 0..VEHICLES {
        keep.push(raw_vehicle(session.clone(), i, steps).await);
    }
    let rate = raw_clock(&session, steps, Duration::ZERO).await;
    drop(keep);
    session.close().await.unwrap();
    rate
}

/// The raw exchange with the vehicles in a second process on `sessions`
/// client sessions, the clock on a router session here.
async fn raw_remote(steps: u64, sessions: usize, processes: u32) -> f64 {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let bus = BusOptions {
        mode: Some("router".into()),
        listen: vec![endpoint.clone()],
        ..BusOptions::default()
    };
    let session = bus.open().await.unwrap();
    // Vehicles first..last of each child process, on its `sessions` sessions.
    let children: Vec<_> = (0..processes)
        .map(|p| {
            let (first, last) = (VEHICLES * p / processes, VEHICLES * (p + 1) / processes);
            std::process::Command::new(std::env::current_exe().unwrap())
                .env(
                    CHILD,
                    format!("{endpoint} {sessions} {steps} {first} {last}"),
                )
                .spawn()
                .unwrap()
        })
        .collect();
    let settle = Duration::from_millis(1500 + 30 * processes as u64);
    let rate = raw_clock(&session, steps, settle).await;
    for mut child in children {
        child.wait().unwrap();
    }
    session.close().await.unwrap();
    rate
}

/// The environment variable that makes this program a raw-vehicle child.
const CHILD: &str = "PLATOON_BENCH_RAW_CHILD";

async fn raw_child(spec: &str) {
    let parts: Vec<&str> = spec.split(' ').collect();
    let (endpoint, sessions, steps) = (
        parts[0],
        parts[1].parse::<usize>().unwrap(),
        parts[2].parse::<u64>().unwrap(),
    );
    let (first, last) = (
        parts[3].parse::<u32>().unwrap(),
        parts[4].parse::<u32>().unwrap(),
    );
    let bus = BusOptions {
        mode: Some("client".into()),
        connect: vec![endpoint.to_string()],
        ..BusOptions::default()
    };
    let mut opened = Vec::new();
    for _ in 0..sessions {
        opened.push(bus.open().await.unwrap());
    }
    let mut vehicles = Vec::new();
    let count = (last - first) as usize;
    for i in first..last {
        let session = opened[(i - first) as usize * sessions / count].clone();
        vehicles.push(raw_vehicle(session, i, steps).await);
    }
    for (_subscribers, task) in vehicles {
        task.await.unwrap();
    }
    // Let the last states leave before the sessions close.
    tokio::time::sleep(Duration::from_millis(200)).await;
}

async fn launched(hosting: Hosting, record: bool, steps: u64) -> (f64, Option<(u64, u64)>) {
    let mut scenario = Scenario::default();
    scenario.vehicles = Some(VEHICLES);
    scenario.duration = steps as f64 * scenario.dt;
    scenario.warmup = 0.0;
    scenario.validate().unwrap();
    let path = std::env::temp_dir().join(format!("platoon-bench-{}.mcap", std::process::id()));
    let options = LaunchOptions {
        hosting,
        record: record.then(|| path.clone()),
        bus: BusOptions::default(),
        clock: ClockOptions {
            startup_timeout: Duration::from_secs(120),
            ..ClockOptions::default()
        },
        executable: PathBuf::from(env!("CARGO_BIN_EXE_platoon")),
    };
    let spec = Arc::new(RunSpec::new(
        format!("bench-{}", std::process::id()),
        scenario,
        "",
    ));
    let outcome = platoon_launch::launch(spec, &options, |_| {}, std::future::pending())
        .await
        .unwrap();
    let rate = steps as f64 / outcome.elapsed.as_secs_f64();
    let file = outcome
        .recording
        .map(|r| (std::fs::metadata(&r.path).unwrap().len(), r.messages));
    let _ = std::fs::remove_file(&path);
    (rate, file)
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    if let Ok(spec) = std::env::var(CHILD) {
        return runtime.block_on(raw_child(&spec));
    }
    runtime.block_on(async {
        let raw = raw_shared(3000).await;
        println!("raw lockstep, one shared session      {raw:>8.0} steps/s  (the limit)");
        let raw_two = raw_remote(1000, 1, 1).await;
        println!("raw lockstep, vehicles in 2nd process {raw_two:>8.0} steps/s  (the two-process limit)");
        let raw_clients = raw_remote(300, VEHICLES as usize, 1).await;
        println!("raw lockstep, 100 client sessions     {raw_clients:>8.0} steps/s  (the many-clients limit, one process)");
        let raw_processes = raw_remote(200, 1, VEHICLES).await;
        println!("raw lockstep, 100 client processes    {raw_processes:>8.0} steps/s  (the many-clients limit, a process each)");
        let (tasks, file) = launched(Hosting::Tasks, true, 3000).await;
        let (bytes, messages) = file.unwrap();
        println!(
            "launch tasks, laws + recorder          {tasks:>8.0} steps/s  {:.0} % of the limit, {:.1} MCAP bytes per message",
            100.0 * tasks / raw,
            bytes as f64 / messages as f64
        );
        let (bare, _) = launched(Hosting::Tasks, false, 3000).await;
        println!("launch tasks, laws, no recorder        {bare:>8.0} steps/s  {:.0} % of the limit", 100.0 * bare / raw);
        let (workers, _) = launched(Hosting::Workers(2), true, 1000).await;
        println!("launch workers:2, laws + recorder      {workers:>8.0} steps/s  {:.0} % of the two-process limit", 100.0 * workers / raw_two);
        let (processes, _) = launched(Hosting::Processes, true, 200).await;
        println!(
            "launch processes, laws + recorder      {processes:>8.0} steps/s  {:.0} % of 100 sessions, {:.0} % of 100 processes",
            100.0 * processes / raw_clients,
            100.0 * processes / raw_processes
        );
    });
}
