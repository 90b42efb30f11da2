//! Wire types, topic names and the one codec of the platoon simulator.
//!
//! Everything that crosses the Zenoh bus or lands in a recording is one of the
//! types here, encoded by [`codec`]: bincode 2 with fixed-width little-endian
//! integers, so a client in another language decodes a [`VehicleState`] with a
//! plain struct layout (`struct.unpack('<IQdddd', payload)` in Python).
//!
//! ```
//! use platoon_messages::{codec, VehicleState};
//! let state = VehicleState { id: 3, step: 10, t: 1.0, x: 12.5, v: 4.0, a: 0.5 };
//! let bytes = codec::encode(&state);
//! assert_eq!(bytes.len(), VehicleState::ENCODED_LEN);
//! assert_eq!(codec::decode::<VehicleState>(&bytes).unwrap(), state);
//! ```

#![warn(missing_docs)]

pub mod codec;
pub mod topics;

use serde::{Deserialize, Serialize};

/// The state of one vehicle at one step, as published on
/// `platoon/<run>/vehicle/<id>/state`.
///
/// `a` is the acceleration realised over the interval that ended at this step
/// (docs/model.md section 3). Layout on the wire: `u32 id, u64 step, f64 t, f64 x,
/// f64 v, f64 a`, little-endian, 44 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// The vehicle's id (its place in the roster).
    pub id: u32,
    /// The step k this state belongs to.
    pub step: u64,
    /// Simulation time of the step, `step * dt`.
    pub t: f64,
    /// Unwrapped arc position along the ring (m).
    pub x: f64,
    /// Speed (m/s).
    pub v: f64,
    /// Realised acceleration (m/s²).
    pub a: f64,
}

impl VehicleState {
    /// Bytes of an encoded state.
    pub const ENCODED_LEN: usize = 44;
}

/// A clock tick on `platoon/<run>/clock`: vehicles holding the step-`step`
/// states they read compute and publish their step-`step + 1` state.
///
/// Layout: `u64 step, f64 t`, 16 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tick {
    /// The step k the vehicles compute from.
    pub step: u64,
    /// Its time `k dt` (s).
    pub t: f64,
}

/// Run control on `platoon/<run>/control`.
///
/// Layout: a `u32` variant index (0 start, 1 stop, 2 error, 3 hello)
/// followed by the variant's fields; strings as a `u64` length and UTF-8 bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Control {
    /// Every node is present and every link is live: the lockstep begins;
    /// `steps` ticks will follow.
    Start {
        /// K, the ticks to come.
        steps: u64,
    },
    /// The run is over (normally after the last step); nodes exit.
    Stop,
    /// The run failed; nodes exit. `message` says why.
    Error {
        /// Why the run failed.
        message: String,
    },
    /// The handshake: every vehicle answers with its step-0 state and, once it
    /// holds the step-0 states it reads, a [`Ready`]. Repeated until all are.
    Hello,
}

/// What an external vehicle's law would receive at step k, published by
/// the host of its physics on `platoon/<run>/vehicle/<id>/observation`
/// (docs/protocol.md): the vehicle's own state, what it senses of its
/// predecessor, and the leader and the gap behind where its topology offers
/// them (the `has_` flag is 0 and the fields are 0 otherwise). The values
/// are exactly those of the built-in law's situation, V2V delay and loss
/// included.
///
/// Layout, little-endian, 106 bytes: `u32 id, u64 step, f64 t, f64 x, f64 v,
/// f64 a, f64 gap, f64 predecessor_v, f64 predecessor_a, u8 has_leader, f64
/// leader_v, f64 leader_a, f64 leader_distance, u32 leader_places, u8
/// has_gap_behind, f64 gap_behind` (`struct.unpack('<IQdddddddBdddIBd', payload)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The vehicle's id.
    pub id: u32,
    /// The step k the command is for.
    pub step: u64,
    /// Its time `k dt` (s).
    pub t: f64,
    /// Own unwrapped position (m).
    pub x: f64,
    /// Own speed (m/s).
    pub v: f64,
    /// Own realised acceleration (m/s²).
    pub a: f64,
    /// Gap to the predecessor (m): its rear to this vehicle's front.
    pub gap: f64,
    /// The predecessor's speed (m/s).
    pub predecessor_v: f64,
    /// The predecessor's acceleration (m/s², by V2V for a CAV).
    pub predecessor_a: f64,
    /// Whether the topology offers the platoon leader.
    pub has_leader: bool,
    /// The leader's speed (m/s).
    pub leader_v: f64,
    /// The leader's acceleration (m/s²).
    pub leader_a: f64,
    /// From this vehicle's front to the leader's (m).
    pub leader_distance: f64,
    /// Vehicles from the leader back to this one (its first follower has 1).
    pub leader_places: u32,
    /// Whether the topology offers the gap behind (BS).
    pub has_gap_behind: bool,
    /// The gap behind (m).
    pub gap_behind: f64,
}

impl Observation {
    /// Bytes of an encoded observation.
    pub const ENCODED_LEN: usize = 106;
}

/// An external controller's answer to the observation of step `step`, on
/// `platoon/<run>/vehicle/<id>/command`: the acceleration the vehicle's law
/// would command (m/s², before clamping; the host applies the perturbation,
/// the actuator lag and the clamps as for any vehicle).
///
/// Layout: `u64 step, f64 acceleration`, 16 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// The step k of the observation answered.
    pub step: u64,
    /// The commanded acceleration (m/s²).
    pub acceleration: f64,
}

/// A node's answer to [`Control::Hello`] on `platoon/<run>/ready`: it holds
/// every step-0 state it reads, so every link it depends on is live.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Ready {
    /// `vehicle/<id>` or `recorder`.
    pub node: String,
}
