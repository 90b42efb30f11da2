//! `platoon`: connected automated vehicle platoons in mixed traffic.
//!
//! The binary is thin: it parses the command line, calls the crates, and
//! maps errors to exit codes (2 for bad input, 1 for a failure while running,
//! 128 + n for a command that signal n stopped cleanly).

#[macro_use]
mod output;
mod commands;
mod signals;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Connected automated vehicle platoons in mixed traffic, on Zenoh.
#[derive(Parser)]
#[command(name = "platoon", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario with the inline engine (no bus).
    Run(commands::run::Args),
    /// Run a scenario on Zenoh: a clock, one node per vehicle, a recorder.
    Launch(commands::launch::Args),
    /// Start one node by hand (clock, vehicle, worker or recorder).
    Node(commands::node::Args),
    /// What a recording holds: channels, counts, time range, scenario, roster.
    Info(commands::recording::InfoArgs),
    /// The run's summary from its recording alone, per role and per vehicle.
    Analyze(commands::recording::AnalyzeArgs),
    /// Run a grid of scenarios on every core; results CSV and figures.
    Sweep(commands::sweep::Args),
    /// Play a recording back over Zenoh, or run some vehicles live inside it.
    Replay(commands::replay::Args),
    /// Figures of a recording: time-space diagram, speed or gap over time.
    Plot(commands::recording::PlotArgs),
    /// Export a recording as CSV or as an MCAP of JSON messages (Foxglove).
    Export(commands::recording::ExportArgs),
    /// String stability of the laws (paper Table 4, Fig. 6).
    Stability(commands::stability::Args),
    /// Simulated composition against Eqs. 1-6 (paper Section 3.5, Table 1).
    Composition(commands::composition::Args),
    /// Watch a recording, or a run on the bus, in the browser.
    View(commands::view::Args),
}

use platoon_model::BadInput;

/// Wraps any error as bad input (exit code 2).
pub fn bad_input(error: impl std::fmt::Display) -> anyhow::Error {
    BadInput(error.to_string()).into()
}

/// mimalloc rather than the system allocator: with 10 000 vehicles the
/// lockstep waits on loads of Zenoh's per-key structures, and mimalloc's
/// placement made it 1.4 times faster (docs/performance.md, scale).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The default log filter: warnings, and of Zenoh only its "Unable to push
/// non droppable network message to <zid>. Closing transport!".
const SLOW_LINKS_ONLY: &str = "warn,zenoh=off,zenoh_transport::unicast::universal::tx=error";

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PLATOON_LOG")
                // Zenoh logs undeclarations racing a closing session as
                // errors; but its dropping a link that blocked the lockstep
                // (a slow subscriber, named by its Zenoh id) is news.
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(SLOW_LINKS_ONLY)),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match platoon_nodes::bus::check_zenoh_runtime().map_err(bad_input) {
        Err(error) => Err(error),
        Ok(()) => dispatch(cli.command),
    };
    // A command a signal stopped has closed what it wrote; it says so with
    // 128 + the signal's number.
    if let Some(code) = signals::exit_code() {
        if let Err(error) = &result {
            eprintln!("error: {error:#}");
        }
        return ExitCode::from(code);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            let bad = error.chain().any(|e| {
                e.is::<BadInput>()
                    || e.is::<platoon_model::scenario::ScenarioError>()
                    || e.downcast_ref::<platoon_recordings::RecordingError>()
                        .is_some_and(platoon_recordings::RecordingError::is_bad_input)
            });
            ExitCode::from(if bad { 2 } else { 1 })
        }
    }
}

fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Run(args) => commands::run::main(args),
        Command::Launch(args) => commands::launch::main(args),
        Command::Node(args) => commands::node::main(args),
        Command::Info(args) => commands::recording::info(args),
        Command::Analyze(args) => commands::recording::analyze_command(args),
        Command::Sweep(args) => commands::sweep::main(args),
        Command::Replay(args) => commands::replay::main(args),
        Command::Plot(args) => commands::recording::plot(args),
        Command::Export(args) => commands::recording::export(args),
        Command::Stability(args) => commands::stability::main(args),
        Command::Composition(args) => commands::composition::main(args),
        Command::View(args) => commands::view::main(args),
    }
}
