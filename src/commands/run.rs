//! `platoon run`: one scenario with the inline engine.

use std::path::PathBuf;
use std::time::Instant;

use platoon_model::engine;
use platoon_model::run::RunSpec;
use platoon_recordings::writer::record_inline;
use platoon_recordings::RecordingWriter;

use crate::output;

#[derive(clap::Args)]
pub struct Args {
    /// Launch file (TOML with [scenario] and [topology]).
    file: PathBuf,
    /// Override a key: `--set penetration=0.4`, `--set topology.kind=pf`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Write the run to an MCAP recording, as `launch` would.
    #[arg(long, value_name = "OUT.mcap")]
    record: Option<PathBuf>,
    /// Run id in the recording's topics (default <name>-<unix ms>).
    #[arg(long)]
    run: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let (scenario, launch_file) = super::shared::load_scenario(&args.file, &args.sets)?;
    scenario.check_inline()?;
    let run = super::shared::run_id(args.run.as_deref(), &scenario.name)?;
    let spec = RunSpec::new(run, scenario, launch_file);
    let started = Instant::now();
    let summary = match &args.record {
        None => engine::run(&spec.scenario),
        Some(path) => {
            crate::signals::install()?;
            let writer = RecordingWriter::create(path, &spec)?;
            let stop = || crate::signals::caught().map(|signal| format!("interrupted by {signal}"));
            record_inline(&spec, writer, stop)?
        }
    };
    output::rate(
        summary.steps,
        summary.duration,
        summary.vehicles,
        started.elapsed(),
    );
    if let Some(path) = &args.record {
        eprintln!("recording: {}", path.display());
    }
    output::summary(&summary, args.json)
}
