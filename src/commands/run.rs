//! `platoon run`: one scenario with the inline engine.

use std::path::PathBuf;
use std::time::Instant;

use platoon_messages::{codec, topics, Control, Tick};
use platoon_model::engine;
use platoon_model::run::RunSpec;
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
    let (scenario, launch_file) = super::load_scenario(&args.file, &args.sets)?;
    let run = args
        .run
        .clone()
        .unwrap_or_else(|| super::launch::default_run_id(&scenario.name));
    let spec = RunSpec::new(run, scenario, launch_file);
    let started = Instant::now();
    let summary = match &args.record {
        None => engine::run_observed(&spec.scenario, &spec.roster, |_, _| {}),
        Some(path) => record(&spec, path)?,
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

/// Runs inline and writes the layout a launched run's recorder writes.
fn record(spec: &RunSpec, path: &std::path::Path) -> anyhow::Result<engine::Summary> {
    let run = spec.run.as_str();
    let mut writer = RecordingWriter::create(path, spec)?;
    let state_topics: Vec<String> = (0..spec.roster.ring.vehicles)
        .map(|i| topics::vehicle_state(run, i))
        .collect();
    let (clock, control) = (topics::clock(run), topics::control(run));
    let steps = spec.scenario.steps();
    writer.write(&control, 0, &codec::encode(&Control::Start { steps }))?;
    let mut failure = None;
    let summary = engine::run_observed(&spec.scenario, &spec.roster, |k, states| {
        if failure.is_some() {
            return;
        }
        let time = spec.log_time(k);
        let result = states
            .iter()
            .enumerate()
            .try_for_each(|(i, s)| {
                writer.write(
                    &state_topics[i],
                    time,
                    &codec::encode(&spec.state_message(i as u32, k, *s)),
                )
            })
            .and_then(|_| match k < steps {
                true => writer.write(
                    &clock,
                    time,
                    &codec::encode(&Tick {
                        step: k,
                        t: spec.scenario.time(k),
                    }),
                ),
                false => Ok(()),
            });
        failure = result.err();
    });
    if let Some(error) = failure {
        return Err(error.into());
    }
    writer.write(
        &control,
        spec.log_time(steps),
        &codec::encode(&Control::Stop),
    )?;
    writer.finish()?;
    Ok(summary)
}
