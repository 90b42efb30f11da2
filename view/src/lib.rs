//! The browser view of a platoon run: one page, served by the binary
//! itself from assets compiled into it, that draws the ring, a growing
//! time-space diagram, a chosen vehicle's speed and gap, the run's figures,
//! its scenario and roster.
//!
//! - [`feed`]: a run as it goes (`launch --view`, or `view --connect` on
//!   the bus, fed by the nodes' observer), sampled at display rate.
//! - [`recording`]: a recording in memory, played per page (play, pause,
//!   speed, seek).
//! - [`picture`]: what the page is sent, as JSON.
//!
//! The page speaks one WebSocket (`/ws`); the protocol is in
//! docs/view.md.

#![warn(missing_docs)]

pub mod feed;
pub mod picture;
pub mod recording;
mod server;

pub use server::{bind, serve, Bound, Server, Source, ViewError};
