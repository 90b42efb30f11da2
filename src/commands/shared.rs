//! What several commands take alike: the scenario of a launch file, the
//! run id, where a recording goes, a timeout in seconds.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use platoon_messages::topics;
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

/// A run id from the scenario name and the clock, safe in a key expression
/// and as a file name: other characters than letters, digits, `-` and `_`
/// become `_`, and the name part is at most 64 characters.
pub fn default_run_id(name: &str) -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    let name: String = name
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{name}-{millis}")
}

/// The run id `--run` gives, checked, or else [`default_run_id`].
pub fn run_id(given: Option<&str>, name: &str) -> anyhow::Result<String> {
    match given {
        None => Ok(default_run_id(name)),
        Some(run) if topics::is_valid_run_id(run) => Ok(run.to_string()),
        Some(run) => Err(bad_input(format!(
            "--run `{run}` is invalid: expected at most {} letters, digits, '-', '_' or '.', \
             not starting with '.'",
            topics::MAX_RUN_ID_LEN
        ))),
    }
}

/// Where a run's recording goes unless `--record` says: a folder for
/// outputs, apart from the sources, named by the run id alone.
pub fn default_recording(run: &str) -> PathBuf {
    PathBuf::from("results/recordings").join(format!("{run}.mcap"))
}

/// Seconds a flag `--key` gives, as a duration: finite and above 0.
pub fn timeout(key: &str, seconds: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| {
            bad_input(format!(
                "--{key} {seconds} is invalid: expected seconds > 0"
            ))
        })
}
