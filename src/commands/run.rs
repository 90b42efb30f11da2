//! `platoon run`: one scenario with the inline engine.

use std::path::PathBuf;
use std::time::Instant;

use platoon_model::{engine, roster::Roster};

use crate::output;

#[derive(clap::Args)]
pub struct Args {
    /// Launch file (TOML with [scenario] and [topology]).
    file: PathBuf,
    /// Override a key: `--set penetration=0.4`, `--set topology.kind=pf`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let (scenario, _) = super::load_scenario(&args.file, &args.sets)?;
    let roster = Roster::build(&scenario);
    let started = Instant::now();
    let summary = engine::run_observed(&scenario, &roster, |_, _| {});
    output::rate(
        summary.steps,
        summary.duration,
        summary.vehicles,
        started.elapsed(),
    );
    output::summary(&summary, args.json)
}
