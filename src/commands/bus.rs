//! The Zenoh options every networked command takes, parsed once.

use std::path::{Path, PathBuf};

use platoon_nodes::bus::BusOptions;

#[derive(clap::Args, Debug, Clone)]
pub struct BusArgs {
    /// Listen on a Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Connect to a Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file (authentication, TLS, access control;
    /// launch/secure/). The endpoints above are added to its own.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl BusArgs {
    pub fn options(&self, mode: Option<String>) -> anyhow::Result<BusOptions> {
        if let Some(path) = &self.zenoh_config {
            check_config("--zenoh-config", path)?;
        }
        for (flag, endpoints) in [("--listen", &self.listen), ("--connect", &self.connect)] {
            for endpoint in endpoints {
                check_endpoint(flag, endpoint)?;
            }
        }
        Ok(BusOptions {
            mode,
            connect_patience: None,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            config_file: self.zenoh_config.clone(),
            hosts_vehicles: false,
        })
    }
}

/// A Zenoh configuration file Zenoh can read, checked before anything
/// starts so that its errors are bad input (exit 2) naming `flag`.
pub fn check_config(flag: &str, path: &Path) -> anyhow::Result<()> {
    if !path.is_file() {
        return Err(crate::bad_input(format!(
            "{flag} {}: cannot read this Zenoh configuration",
            path.display()
        )));
    }
    zenoh::Config::from_file(path).map_err(|e| {
        let why = without_location(&e);
        crate::bad_input(format!("{flag} {}: {why}", path.display()))
    })?;
    Ok(())
}

/// An endpoint this build can use: Zenoh's syntax, and TCP or TLS (the
/// transports compiled in).
fn check_endpoint(flag: &str, text: &str) -> anyhow::Result<()> {
    let endpoint: zenoh::config::EndPoint = text.parse().map_err(|e: zenoh::Error| {
        let why = without_location(&e);
        crate::bad_input(format!(
            "{flag} {text} is not a Zenoh endpoint ({why}): expected e.g. tcp/127.0.0.1:7447"
        ))
    })?;
    match endpoint.protocol().as_str() {
        "tcp" | "tls" => Ok(()),
        other => Err(crate::bad_input(format!(
            "{flag} {text}: this build speaks tcp and tls (Zenoh's {other} transport is not \
             built in)"
        ))),
    }
}

/// A Zenoh error's text without the source location Zenoh appends
/// (` at /…/endpoint.rs:615.`).
fn without_location(error: &dyn std::fmt::Display) -> String {
    let text = error.to_string();
    text.split(" at /")
        .next()
        .unwrap_or(&text)
        .trim_end()
        .to_string()
}
