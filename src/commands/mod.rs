//! One module per subcommand.

pub mod bus;
pub mod composition;
pub mod launch;
pub mod node;
pub mod recording;
pub mod replay;
pub mod run;
pub mod stability;
pub mod sweep;
pub mod view;

use std::path::Path;

use anyhow::Context;
use platoon_model::scenario::Scenario;

use crate::bad_input;

/// The scenario of a launch file with `--set` overrides, validated.
pub fn load_scenario(file: &Path, sets: &[String]) -> anyhow::Result<(Scenario, String)> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| bad_input(format!("cannot read launch file {}: {e}", file.display())))?;
    let mut scenario = Scenario::from_launch_file(&text)
        .with_context(|| format!("in launch file {}", file.display()))?;
    for set in sets {
        scenario.assign(set)?;
    }
    scenario.validate()?;
    Ok((scenario, text))
}
