//! What is computed from a recording, apart from the recording format
//! itself (`platoon-recordings`): the run's summary, its stability and
//! waves (`analyze`), exports to CSV and JSON-encoded MCAP, and the plots and
//! figures drawn from it. Nothing here touches the bus.

#![warn(missing_docs)]

pub mod analyze;
pub mod export;
pub mod figures;
pub mod plot;

pub use analyze::{analyze, stability, waves, Analysis, StabilityError};
