//! A recording step by step: every vehicle's state at step k, for k in
//! order, gathered from the per-vehicle channels (which interleave in the
//! file) with memory for only the steps in flight.

use std::collections::BTreeMap;

use platoon_messages::{codec, VehicleState};
use platoon_model::Kinematics;

use crate::{Kind, RecordingError, RecordingReader};

/// How far a pass over the steps got.
#[derive(Debug, Clone, PartialEq)]
pub struct StepsRead {
    /// Steps with every vehicle's state.
    pub complete: u64,
    /// Why the file ended early, for a truncated file.
    pub truncated: Option<String>,
}

struct Gathering {
    states: Vec<Kinematics>,
    count: usize,
}

/// Calls `each(k, states)` for every complete step k = 0, 1, ... in order.
/// A truncated file ends the pass at its last complete step (reported in
/// [`StepsRead::truncated`]); any other error is returned.
pub fn for_each_step(
    reader: &mut RecordingReader,
    mut each: impl FnMut(u64, &[Kinematics]),
) -> Result<StepsRead, RecordingError> {
    let n = reader.spec().roster.ring.vehicles as usize;
    let mut pending: BTreeMap<u64, Gathering> = BTreeMap::new();
    let mut next = 0u64;
    let mut truncated = None;
    while let Some(message) = reader.next_message() {
        let message = match message {
            Ok(m) => m,
            Err(e @ RecordingError::Truncated { .. }) => {
                truncated = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e),
        };
        if message.kind != Kind::State {
            continue;
        }
        let Ok(state) = codec::decode::<VehicleState>(&message.data) else {
            continue;
        };
        if state.id as usize >= n || state.step < next {
            continue;
        }
        let gathering = pending.entry(state.step).or_insert_with(|| Gathering {
            states: vec![Kinematics::default(); n],
            count: 0,
        });
        gathering.states[state.id as usize] = Kinematics {
            x: state.x,
            v: state.v,
            a: state.a,
        };
        gathering.count += 1;
        while let Some(entry) = pending.first_entry() {
            if *entry.key() != next || entry.get().count < n {
                break;
            }
            each(next, &entry.get().states);
            entry.remove();
            next += 1;
        }
    }
    Ok(StepsRead {
        complete: next,
        truncated,
    })
}
