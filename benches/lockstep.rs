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

/// The raw exchange on one shared session: steps per second.
async fn raw_shared(steps: u64) -> f64 {
    let session = BusOptions::default().open().await.unwrap();
    let (to_clock, mut clock_inbox) = mpsc::unbounded_channel::<u64>();
    let _clock_sub = forward(&session, "raw/state/*".into(), to_clock, |_, p| {
        Some(u64::from_le_bytes(p[4..12].try_into().unwrap()))
    })
    .await
    .unwrap();
    let mut keep = Vec::new();
    for i in 0..VEHICLES {
        let pred = (i + VEHICLES - 1) % VEHICLES;
        let (events, mut inbox) = mpsc::unbounded_channel::<(bool, u64)>();
        keep.push(
            forward(
                &session,
                format!("raw/state/{pred}"),
                events.clone(),
                |_, p| Some((false, u64::from_le_bytes(p[4..12].try_into().unwrap()))),
            )
            .await
            .unwrap(),
        );
        keep.push(
            forward(&session, "raw/tick".into(), events, |_, p| {
                Some((true, u64::from_le_bytes(p[0..8].try_into().unwrap())))
            })
            .await
            .unwrap(),
        );
        let publisher = lockstep_publisher(&session, format!("raw/state/{i}"))
            .await
            .unwrap();
        tokio::spawn(async move {
            let (mut tick, mut have) = (None, 0u64);
            let mut step = 0u64;
            while let Some((is_tick, s)) = inbox.recv().await {
                if is_tick {
                    tick = Some(s)
                } else {
                    have = have.max(s + 1)
                }
                if tick == Some(step) && have > step {
                    step += 1;
                    tick = None;
                    let mut payload = [0u8; 44];
                    payload[0..4].copy_from_slice(&i.to_le_bytes());
                    payload[4..12].copy_from_slice(&step.to_le_bytes());
                    publisher.put(payload.to_vec()).await.unwrap();
                }
                if step == steps {
                    break;
                }
            }
        });
    }
    // Step 0 states, so every vehicle can answer tick 0.
    let seeds = lockstep_publisher(&session, "raw/state/seed".into())
        .await
        .unwrap();
    drop(seeds);
    for i in 0..VEHICLES {
        let p = lockstep_publisher(&session, format!("raw/state/{i}"))
            .await
            .unwrap();
        let mut payload = [0u8; 44];
        payload[0..4].copy_from_slice(&i.to_le_bytes());
        p.put(payload.to_vec()).await.unwrap();
    }
    for _ in 0..VEHICLES {
        clock_inbox.recv().await;
    }
    let ticks = lockstep_publisher(&session, "raw/tick".into())
        .await
        .unwrap();
    let started = Instant::now();
    for k in 0..steps {
        ticks.put(k.to_le_bytes().to_vec()).await.unwrap();
        let mut count = 0;
        while count < VEHICLES {
            if clock_inbox.recv().await == Some(k + 1) {
                count += 1;
            }
        }
    }
    let rate = steps as f64 / started.elapsed().as_secs_f64();
    drop(keep);
    session.close().await.unwrap();
    rate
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
    runtime.block_on(async {
        let raw = raw_shared(3000).await;
        println!("raw lockstep, one shared session      {raw:>8.0} steps/s  (the limit)");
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
        println!("launch workers:2, laws + recorder      {workers:>8.0} steps/s");
        let (processes, _) = launched(Hosting::Processes, true, 200).await;
        println!("launch processes, laws + recorder      {processes:>8.0} steps/s");
    });
}
