//! A recording step by step: every vehicle's state at step k, for k in
//! order, gathered from the per-vehicle channels (which interleave in the
//! file) with memory for only the steps in flight.

use std::collections::BTreeMap;

use platoon_model::Kinematics;

use crate::{RecordingError, RecordingReader};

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

/// A recording's steps, pulled one at a time (an [`Iterator`]).
pub struct Steps {
    reader: RecordingReader,
    n: usize,
    pending: BTreeMap<u64, Gathering>,
    next: u64,
    truncated: Option<String>,
    done: bool,
}

impl Steps {
    /// The steps of `reader`'s recording.
    pub fn new(reader: RecordingReader) -> Steps {
        let n = reader.spec().roster.ring.vehicles as usize;
        Steps {
            reader,
            n,
            pending: BTreeMap::new(),
            next: 0,
            truncated: None,
            done: false,
        }
    }

    /// The next complete step, None at the end (see [`Steps::read`]).
    fn next_step(&mut self) -> Result<Option<(u64, Vec<Kinematics>)>, RecordingError> {
        loop {
            if let Some(entry) = self.pending.first_entry() {
                if *entry.key() == self.next && entry.get().count == self.n {
                    let step = self.next;
                    self.next += 1;
                    return Ok(Some((step, entry.remove().states)));
                }
            }
            if self.done {
                return Ok(None);
            }
            let message = match self.reader.next() {
                None => {
                    self.done = true;
                    continue;
                }
                Some(Ok(m)) => m,
                Some(Err(e @ RecordingError::Truncated { .. })) => {
                    self.truncated = Some(e.to_string());
                    self.done = true;
                    continue;
                }
                Some(Err(e)) => return Err(e),
            };
            // The reader checked it: one state per vehicle and step, in
            // step order, of a vehicle of the roster.
            let Some(state) = message.state else {
                continue;
            };
            let n = self.n;
            let gathering = self.pending.entry(state.step).or_insert_with(|| Gathering {
                states: vec![Kinematics::default(); n],
                count: 0,
            });
            gathering.states[state.id as usize] = Kinematics::from(&state);
            gathering.count += 1;
        }
    }

    /// How far the pass got.
    pub fn read(&self) -> StepsRead {
        StepsRead {
            complete: self.next,
            truncated: self.truncated.clone(),
        }
    }
}

/// Every complete step `(k, states)`, k = 0, 1, ... in order. A truncated
/// file ends the steps at its last complete one (reported by
/// [`Steps::read`]); any other error is an item.
impl Iterator for Steps {
    type Item = Result<(u64, Vec<Kinematics>), RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_step().transpose()
    }
}

/// Calls `each(k, states)` for every complete step k = 0, 1, ... in order;
/// the first error, of the recording or of `each`, ends the pass.
pub fn for_each_step<E: From<RecordingError>>(
    reader: RecordingReader,
    mut each: impl FnMut(u64, &[Kinematics]) -> Result<(), E>,
) -> Result<StepsRead, E> {
    let mut steps = Steps::new(reader);
    for step in &mut steps {
        let (k, states) = step?;
        each(k, &states)?;
    }
    Ok(steps.read())
}
