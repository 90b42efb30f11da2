//! One module per subcommand, and what several of them share: the
//! scenario, run id and timeouts (`shared`), the Zenoh options and joining a
//! run (`bus`), the browser page (`page`).

pub mod bus;
pub mod composition;
pub mod launch;
pub mod node;
pub mod page;
pub mod recording;
pub mod replay;
pub mod run;
pub mod shared;
pub mod stability;
pub mod sweep;
pub mod view;
