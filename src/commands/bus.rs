//! The Zenoh options every networked command takes, parsed once, and
//! joining a run as a node started by hand.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use platoon_model::run::RunSpec;
use platoon_nodes::bus::{BusOptions, ONE_THREAD_RUNTIME};
use platoon_nodes::spec;
use zenoh::config::WhatAmI;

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
    pub fn options(&self, mode: Option<WhatAmI>) -> anyhow::Result<BusOptions> {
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

/// A `--mode` flag's parser: one of the Zenoh modes `names`.
pub fn modes(
    names: &'static [&'static str],
) -> impl clap::builder::TypedValueParser<Value = WhatAmI> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names)
        .map(|name| name.parse::<WhatAmI>().expect("one of Zenoh's modes"))
}

/// Zenoh on one thread ([`ONE_THREAD_RUNTIME`]) when `needed`, unless the
/// user set `ZENOH_RUNTIME`: called before any thread starts, since Zenoh
/// reads the variable once, when it first needs a runtime.
pub fn one_zenoh_thread_if(needed: bool) {
    if needed && std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", ONE_THREAD_RUNTIME);
    }
}

/// Joins run `run` as a node started by hand: opens the session (a client
/// of what it connects to; a peer that others reach when it only listens)
/// and fetches the run's spec from its clock.
pub async fn join(
    run: &str,
    mode: Option<WhatAmI>,
    patience: f64,
    bus: &BusArgs,
    hosts_vehicles: bool,
) -> anyhow::Result<(zenoh::Session, Arc<RunSpec>)> {
    super::shared::run_id(Some(run), "")?;
    let bus = bus.options(mode)?;
    let connect = bus.connect_endpoints()?;
    let mode = match bus.named_mode()? {
        Some(mode) => mode,
        None if connect.is_empty() && !bus.listen_endpoints()?.is_empty() => WhatAmI::Peer,
        None => WhatAmI::Client,
    };
    if mode == WhatAmI::Client && connect.is_empty() {
        return Err(crate::bad_input(
            "a node started by hand needs --connect ENDPOINT (the endpoint the clock or the \
             launcher listens on with --listen, or a Zenoh router's), or --listen ENDPOINT \
             for others to connect to",
        ));
    }
    let patience = super::shared::timeout("patience", patience)?;
    let session = BusOptions {
        mode: Some(mode),
        hosts_vehicles,
        connect_patience: (mode == WhatAmI::Client).then_some(patience),
        ..bus
    }
    .open()
    .await?;
    let spec = spec::fetch(
        &session,
        run,
        Duration::max(patience, Duration::from_millis(1)),
    )
    .await?;
    Ok((session, Arc::new(spec)))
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

/// A Zenoh key expression (`platoon/*/vehicle/3/state`), checked before
/// anything starts so that a bad one is bad input naming `flag`.
pub fn check_key_expr(flag: &str, text: &str) -> anyhow::Result<()> {
    zenoh::key_expr::KeyExpr::try_from(text).map_err(|e| {
        let why = without_location(&e);
        crate::bad_input(format!(
            "{flag} `{text}` is not a Zenoh key expression: {why}"
        ))
    })?;
    Ok(())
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
