//! What a vehicle holds of the vehicles it reads: a short history of each
//! one's states by step, so it can use the step-k state even when the
//! neighbour has already published step k+1 (and, with a deeper history,
//! a delayed one).

use platoon_model::Kinematics;

/// The last `depth` states of each neighbour, indexed by step.
#[derive(Debug, Clone)]
pub struct Neighbours {
    ids: Vec<u32>,
    depth: usize,
    /// `slots[n * depth + step % depth]`: neighbour n's state at that step.
    slots: Vec<Option<(u64, Kinematics)>>,
}

impl Neighbours {
    /// Holds `depth` steps of each of `ids` (a vehicle in lockstep needs 2:
    /// the step it computes from and the one a neighbour may already be at).
    pub fn new(ids: Vec<u32>, depth: usize) -> Neighbours {
        let slots = vec![None; ids.len() * depth];
        Neighbours { ids, depth, slots }
    }

    /// The neighbours' ids.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    fn index(&self, id: u32, step: u64) -> Option<usize> {
        let n = self.ids.iter().position(|&i| i == id)?;
        Some(n * self.depth + (step % self.depth as u64) as usize)
    }

    /// Stores a state; false when `id` is not a neighbour. A late copy of
    /// an older step (a step-0 state answering a repeated Hello) never
    /// replaces a newer state in its slot; `Err` when a different state of
    /// the same vehicle and step is already held (two publishers of one
    /// vehicle: never a silent pick). Values compare bit for bit.
    pub fn insert(&mut self, id: u32, step: u64, state: Kinematics) -> Result<bool, ()> {
        let Some(i) = self.index(id, step) else {
            return Ok(false);
        };
        match self.slots[i] {
            Some((held, old)) if held == step && !old.same_bits(&state) => return Err(()),
            Some((held, _)) if held > step => {}
            _ => self.slots[i] = Some((step, state)),
        }
        Ok(true)
    }

    /// The state of `id` at `step`, if held.
    pub fn get(&self, id: u32, step: u64) -> Option<Kinematics> {
        match self.slots[self.index(id, step)?] {
            Some((s, state)) if s == step => Some(state),
            _ => None,
        }
    }

    /// Whether every neighbour's state at `step` is held.
    pub fn complete(&self, step: u64) -> bool {
        self.ids.iter().all(|&id| self.get(id, step).is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_two_steps_and_forgets_older_ones() {
        let mut n = Neighbours::new(vec![3, 7], 2);
        let s = |x| Kinematics { x, v: 0.0, a: 0.0 };
        assert_eq!(n.insert(3, 0, s(1.0)), Ok(true));
        assert_eq!(n.insert(5, 0, s(1.0)), Ok(false));
        // The same state again is no conflict; another one is.
        assert_eq!(n.insert(3, 0, s(1.0)), Ok(true));
        assert_eq!(n.insert(3, 0, s(1.25)), Err(()));
        assert!(!n.complete(0));
        assert_eq!(n.get(7, 0), None);
        n.insert(7, 0, s(2.0)).unwrap();
        assert!(n.complete(0));
        // Vehicle 3 runs one step ahead: both steps are held.
        n.insert(3, 1, s(1.5)).unwrap();
        assert_eq!(n.get(3, 0), Some(s(1.0)));
        assert_eq!(n.get(3, 1), Some(s(1.5)));
        // Step 2 overwrites step 0.
        n.insert(3, 2, s(2.5)).unwrap();
        assert_eq!(n.get(3, 0), None);
        assert_eq!(n.get(3, 2), Some(s(2.5)));
        // A late copy of step 0 does not overwrite step 2.
        n.insert(3, 0, s(1.0)).unwrap();
        assert_eq!(n.get(3, 2), Some(s(2.5)));
        assert_eq!(n.get(3, 0), None);
    }
}
