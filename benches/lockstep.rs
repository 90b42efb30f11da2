//! Lockstep throughput on Zenoh against the raw exchange measured in the same
//! run: 100 vehicles, each waiting for its predecessor's state of the step
//! and publishing a 44-byte state on every tick, with a clock barrier; no law,
//! no recorder. The raw limits of the issue first (each vehicle a task fed by
//! a channel, Zenoh's default runtimes), then the same exchange stepped in
//! Zenoh's callbacks as the nodes do, then the real launcher (laws on) in
//! `tasks` with and without the recorder, `workers:2` and `processes`.
//!
//! `cargo bench --bench lockstep`

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use platoon_launch::{Hosting, LaunchOptions};
use platoon_model::run::RunSpec;
use platoon_model::scenario::Scenario;
use platoon_nodes::bus::{
    forward, free_loopback_port, lockstep_publisher, on_sample, BusOptions, ONE_THREAD_RUNTIME,
};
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

/// How a raw vehicle does its work.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Style {
    /// The callbacks forward into a channel, a task steps (docs/design.md).
    Task,
    /// The callbacks step and publish (the nodes; zenoh's `z_pong`), and a
    /// process of vehicles runs Zenoh on one thread.
    Callback,
}

/// A raw vehicle's subscriptions and the end of its run.
type RawVehicle = (
    Vec<zenoh::pubsub::Subscriber<()>>,
    tokio::sync::oneshot::Receiver<()>,
);

/// One raw vehicle: on tick k, once it holds its predecessor's step-k state,
/// publishes its step-(k+1) state. No law.
async fn raw_vehicle(session: zenoh::Session, i: u32, steps: u64, style: Style) -> RawVehicle {
    match style {
        Style::Task => raw_vehicle_task(session, i, steps).await,
        Style::Callback => raw_vehicle_callback(session, i, steps).await,
    }
}

/// The raw vehicle's state: what it answers to a tick (`true`) or a
/// predecessor's state (`false`) of step `s`.
struct Raw {
    i: u32,
    steps: u64,
    tick: Option<u64>,
    have: u64,
    step: u64,
    done: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Raw {
    fn new(i: u32, steps: u64, done: tokio::sync::oneshot::Sender<()>) -> Raw {
        let (tick, have, step, done) = (None, 0, 0, Some(done));
        Raw {
            i,
            steps,
            tick,
            have,
            step,
            done,
        }
    }

    fn handle(&mut self, is_tick: bool, s: u64) -> Option<Vec<u8>> {
        let mut out = None;
        match (is_tick, s) {
            (true, HELLO) if self.step == 0 => out = Some(state_payload(self.i, 0)),
            (true, s) => self.tick = Some(s),
            (false, s) => self.have = self.have.max(s + 1),
        }
        if self.tick == Some(self.step) && self.have > self.step {
            self.step += 1;
            self.tick = None;
            out = Some(state_payload(self.i, self.step));
            if self.step == self.steps {
                let _ = self.done.take().map(|done| done.send(()));
            }
        }
        out
    }
}

fn decode_tick(payload: &[u8]) -> u64 {
    u64::from_le_bytes(payload[0..8].try_into().unwrap())
}

fn decode_step(payload: &[u8]) -> u64 {
    u64::from_le_bytes(payload[4..12].try_into().unwrap())
}

async fn raw_vehicle_callback(session: zenoh::Session, i: u32, steps: u64) -> RawVehicle {
    use std::sync::Mutex;
    use zenoh::Wait;
    let pred = (i + VEHICLES - 1) % VEHICLES;
    let publisher = lockstep_publisher(&session, format!("raw/state/{i}"))
        .await
        .unwrap();
    let (done, finished) = tokio::sync::oneshot::channel();
    let raw = Mutex::new(Raw::new(i, steps, done));
    let node = Arc::new(move |is_tick: bool, s: u64| {
        let out = raw.lock().unwrap().handle(is_tick, s);
        if let Some(payload) = out {
            publisher.put(payload).wait().unwrap();
        }
    });
    let on_state = node.clone();
    let keep = vec![
        on_sample(&session, format!("raw/state/{pred}"), move |_, p, _| {
            on_state(false, decode_step(p))
        })
        .await
        .unwrap(),
        on_sample(&session, "raw/tick".into(), move |_, p, _| {
            node(true, decode_tick(p))
        })
        .await
        .unwrap(),
    ];
    (keep, finished)
}

async fn raw_vehicle_task(session: zenoh::Session, i: u32, steps: u64) -> RawVehicle {
    let pred = (i + VEHICLES - 1) % VEHICLES;
    let (events, mut inbox) = mpsc::unbounded_channel::<(bool, u64)>();
    let keep = vec![
        forward(
            &session,
            format!("raw/state/{pred}"),
            None,
            events.clone(),
            |_, p, _| Some((false, decode_step(p))),
        )
        .await
        .unwrap(),
        forward(&session, "raw/tick".into(), None, events, |_, p, _| {
            Some((true, decode_tick(p)))
        })
        .await
        .unwrap(),
    ];
    let publisher = lockstep_publisher(&session, format!("raw/state/{i}"))
        .await
        .unwrap();
    let (done, finished) = tokio::sync::oneshot::channel();
    tokio::spawn(async move {
        let mut raw = Raw::new(i, steps, done);
        while let Some((is_tick, s)) = inbox.recv().await {
            if let Some(payload) = raw.handle(is_tick, s) {
                publisher.put(payload).await.unwrap();
            }
            if raw.step == steps {
                break;
            }
        }
    });
    (keep, finished)
}

/// The clock of the raw exchange: Hello until every step-0 state is in (and
/// at least `settle`, so remote declarations have arrived), then the lockstep.
async fn raw_clock(session: &zenoh::Session, steps: u64, settle: Duration) -> f64 {
    let (to_clock, mut inbox) = mpsc::unbounded_channel::<(u32, u64)>();
    let _states = forward(session, "raw/state/*".into(), None, to_clock, |_, p, _| {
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
async fn raw_shared(steps: u64, style: Style) -> f64 {
    let session = BusOptions::default().open().await.unwrap();
    let mut keep = Vec::new();
    for i in 0..VEHICLES {
        keep.push(raw_vehicle(session.clone(), i, steps, style).await);
    }
    let rate = raw_clock(&session, steps, Duration::ZERO).await;
    drop(keep);
    session.close().await.unwrap();
    rate
}

/// The raw exchange with the vehicles in a second process on `sessions`
/// client sessions, the clock on a router session here.
async fn raw_remote(steps: u64, sessions: usize, processes: u32, style: Style) -> f64 {
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port().unwrap());
    let bus = BusOptions {
        mode: Some(zenoh::config::WhatAmI::Router),
        listen: vec![endpoint.clone()],
        ..BusOptions::default()
    };
    let session = bus.open().await.unwrap();
    // Vehicles first..last of each child process, on its `sessions` sessions.
    let children: Vec<_> = (0..processes)
        .map(|p| {
            let (first, last) = (VEHICLES * p / processes, VEHICLES * (p + 1) / processes);
            let mut child = std::process::Command::new(std::env::current_exe().unwrap());
            if style == Style::Callback {
                child.env("ZENOH_RUNTIME", ONE_THREAD_RUNTIME);
            }
            let spec = format!("{endpoint} {sessions} {steps} {first} {last} {style:?}");
            child.env(CHILD, spec).spawn().unwrap()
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
    let style = match parts[5] {
        "Task" => Style::Task,
        _ => Style::Callback,
    };
    let bus = BusOptions {
        mode: Some(zenoh::config::WhatAmI::Client),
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
        vehicles.push(raw_vehicle(session, i, steps, style).await);
    }
    for (_subscribers, finished) in vehicles {
        finished.await.unwrap();
    }
    // Let the last states leave before the sessions close.
    tokio::time::sleep(Duration::from_millis(200)).await;
}

/// The launcher's scenario: 100 vehicles, `steps` steps, defaults otherwise.
fn scenario(steps: u64) -> Scenario {
    let mut scenario = Scenario::default();
    scenario.vehicles = Some(VEHICLES);
    scenario.duration = steps as f64 * scenario.dt;
    scenario.warmup = 0.0;
    scenario.validate().unwrap();
    scenario
}

/// The inline engine on the same scenario: steps per second, best of three.
fn inline(steps: u64) -> f64 {
    let scenario = scenario(steps);
    (0..3)
        .map(|_| {
            let started = Instant::now();
            std::hint::black_box(platoon_model::engine::run(&scenario));
            steps as f64 / started.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

async fn launched(hosting: Hosting, record: bool, steps: u64) -> (f64, Option<(u64, u64)>) {
    let scenario = scenario(steps);
    let path = std::env::temp_dir().join(format!("platoon-bench-{}.mcap", std::process::id()));
    let options = LaunchOptions {
        hosting,
        record: record.then(|| path.clone()),
        bus: BusOptions::default(),
        worker_config: None,
        clock: ClockOptions {
            startup_timeout: Duration::from_secs(120),
            ..ClockOptions::default()
        },
        executable: PathBuf::from(env!("CARGO_BIN_EXE_platoon")),
        outside: Vec::new(),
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
        use Style::{Callback, Task};
        let raw = raw_shared(3000, Task).await;
        println!("raw lockstep, one shared session      {raw:>8.0} steps/s  (the limit)");
        let raw_two = raw_remote(1000, 1, 1, Task).await;
        println!("raw lockstep, vehicles in 2nd process {raw_two:>8.0} steps/s  (the two-process limit)");
        let raw_clients = raw_remote(300, VEHICLES as usize, 1, Task).await;
        println!("raw lockstep, 100 client sessions     {raw_clients:>8.0} steps/s  (the many-clients limit, one process)");
        let raw_processes = raw_remote(200, 1, VEHICLES, Task).await;
        println!("raw lockstep, 100 client processes    {raw_processes:>8.0} steps/s  (the many-clients limit, a process each)");
        let shared_callback = raw_shared(3000, Callback).await;
        println!("raw in callbacks, one shared session  {shared_callback:>8.0} steps/s");
        let two_callback = raw_remote(1000, 1, 1, Callback).await;
        println!("raw in callbacks, 2nd process         {two_callback:>8.0} steps/s  (Zenoh on one thread there)");
        let processes_callback = raw_remote(200, 1, VEHICLES, Callback).await;
        println!("raw in callbacks, 100 processes       {processes_callback:>8.0} steps/s  (Zenoh on one thread in each)");
        let inline = inline(36_000);
        println!("inline engine, same scenario         {inline:>8.0} steps/s  (no bus)");
        let (tasks, file) = launched(Hosting::Tasks, true, 3000).await;
        let (bytes, messages) = file.unwrap();
        println!(
            "launch tasks, laws + recorder          {tasks:>8.0} steps/s  {:.0} % of the limit, {:.1} % of inline, {:.1} MCAP bytes per message",
            100.0 * tasks / raw,
            100.0 * tasks / inline,
            bytes as f64 / messages as f64
        );
        let (bare, _) = launched(Hosting::Tasks, false, 3000).await;
        println!(
            "launch tasks, laws, no recorder        {bare:>8.0} steps/s  {:.0} % of the limit, {:.1} % of inline, {:.0} % in callbacks",
            100.0 * bare / raw,
            100.0 * bare / inline,
            100.0 * bare / shared_callback
        );
        let (workers, _) = launched(Hosting::Workers(2), true, 1000).await;
        println!(
            "launch workers:2, laws + recorder      {workers:>8.0} steps/s  {:.0} % of the two-process limit, {:.2} % of inline, {:.0} % in callbacks",
            100.0 * workers / raw_two,
            100.0 * workers / inline,
            100.0 * workers / two_callback
        );
        let (processes, _) = launched(Hosting::Processes, true, 200).await;
        println!(
            "launch processes, laws + recorder      {processes:>8.0} steps/s  {:.0} % of 100 sessions, {:.0} % of 100 processes, {:.3} % of inline, {:.0} % in callbacks",
            100.0 * processes / raw_clients,
            100.0 * processes / raw_processes,
            100.0 * processes / inline,
            100.0 * processes / processes_callback
        );
    });
}
