//! The Zenoh options every networked command takes, parsed once.

use std::path::PathBuf;

use platoon_nodes::bus::BusOptions;

#[derive(clap::Args, Debug, Clone)]
pub struct BusArgs {
    /// Listen on a Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Connect to a Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file (the flags above override it).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl BusArgs {
    pub fn options(&self, mode: Option<String>) -> anyhow::Result<BusOptions> {
        if let Some(path) = &self.zenoh_config {
            if !path.is_file() {
                return Err(crate::bad_input(format!(
                    "cannot read Zenoh configuration {}",
                    path.display()
                )));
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
