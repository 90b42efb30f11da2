//! An external controller in Rust: drives vehicles of a running launch with
//! the built-in law of their roster entry, through the bus.
//!
//! ```sh
//! cargo build --release --example external_controller
//! platoon launch launch/ring.toml --external 3 --listen tcp/127.0.0.1:7450 --run demo &
//! target/release/examples/external_controller --run demo --connect tcp/127.0.0.1:7450 --vehicles 3
//! ```
//!
//! The recording is then byte-identical to the run without `--external`:
//! the observation is exactly what the built-in law receives. Replace the
//! law call with your own controller.

use std::time::Duration;

use clap::Parser;
use platoon_model::laws::{CarFollowing, Situation};
use platoon_nodes::bus::BusOptions;
use platoon_nodes::{controller, spec};

#[derive(Parser)]
struct Args {
    /// The run id of the launch.
    #[arg(long)]
    run: String,
    /// The launch's `--listen` endpoint.
    #[arg(long)]
    connect: String,
    /// The external vehicles to drive: `3` or `3-5`.
    #[arg(long)]
    vehicles: String,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let bus = BusOptions {
        mode: Some(zenoh::config::WhatAmI::Client),
        connect: vec![args.connect],
        connect_patience: Some(Duration::from_secs(30)),
        ..BusOptions::default()
    };
    let session = bus.open().await?;
    let spec = spec::fetch(&session, &args.run, Duration::from_secs(30)).await?;
    let ids = platoon_launch::parse_vehicles(&args.vehicles, spec.roster.vehicles.len())?;
    let laws = spec.roster.laws();
    let ended = controller::drive(&session, &spec, &ids, move |observation| {
        laws[observation.id as usize].acceleration(&Situation::from_observation(observation))
    })
    .await?;
    println!("{ended:?}");
    session.close().await.map_err(platoon_nodes::bus::zerr)?;
    Ok(())
}
