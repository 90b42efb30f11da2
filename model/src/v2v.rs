//! The information split of docs/model.md section 10: a CAV senses its
//! predecessor's gap and speed on board (always current); everything else it
//! reads comes by V2V, `delay_steps` old, and each message may be lost, in
//! which case the receiver keeps the last value it received.

use crate::random::uniform_hash;
use crate::scenario::Scenario;
use crate::Kinematics;

/// Delay and loss of the V2V link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Messages are this many steps old when used.
    pub delay: u64,
    /// Probability that a message is lost.
    pub loss: f64,
    /// Seed of the loss draws.
    pub seed: u64,
}

impl Link {
    pub(crate) fn new(scenario: &Scenario) -> Link {
        Link {
            delay: scenario.delay_steps,
            loss: scenario.loss,
            seed: scenario.seed,
        }
    }

    /// No delay and no loss: V2V values are the current states.
    pub(crate) fn is_ideal(&self) -> bool {
        self.delay == 0 && self.loss == 0.0
    }

    /// Whether the message from `from` to `to` for step `step` is lost:
    /// `u(seed, from, to, step) < loss`, a pure draw. Step 0 is never lost.
    pub(crate) fn lost(&self, from: u32, to: u32, step: u64) -> bool {
        step > 0
            && self.loss > 0.0
            && uniform_hash(self.seed, &[from as u64, to as u64, step]) < self.loss
    }
}

/// What one vehicle last received from each of its V2V sources.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    sources: Vec<u32>,
    states: Vec<Kinematics>,
}

impl Received {
    /// Holding the step-0 states of `sources` (`initial(id)`).
    pub(crate) fn new(sources: Vec<u32>, initial: impl Fn(u32) -> Kinematics) -> Received {
        let states = sources.iter().map(|&id| initial(id)).collect();
        Received { sources, states }
    }

    /// At step k the messages for step `k - delay` arrive (none before
    /// `delay` steps have passed), except those `link` loses; `state_at(id, m)`
    /// is the state of `id` at step m.
    pub(crate) fn update(
        &mut self,
        link: &Link,
        receiver: u32,
        step: u64,
        state_at: impl Fn(u32, u64) -> Kinematics,
    ) {
        let Some(sent) = step.checked_sub(link.delay) else {
            return;
        };
        for (i, &source) in self.sources.iter().enumerate() {
            if !link.lost(source, receiver, sent) {
                self.states[i] = state_at(source, sent);
            }
        }
    }

    /// The last state received from `id` (which must be a source).
    pub(crate) fn get(&self, id: u32) -> Kinematics {
        let i = self
            .sources
            .iter()
            .position(|&s| s == id)
            .expect("a V2V source");
        self.states[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(x: f64) -> Kinematics {
        Kinematics { x, v: 0.0, a: 0.0 }
    }

    #[test]
    fn delayed_values_are_those_of_step_k_minus_d() {
        // delay 2, no loss: steps 0, 1, 2 use step 0; step 3 uses step 1.
        let link = Link {
            delay: 2,
            loss: 0.0,
            seed: 1,
        };
        let mut received = Received::new(vec![4], |_| k(0.0));
        for step in 0..=5 {
            received.update(&link, 9, step, |_, m| k(m as f64));
            let expected = step.saturating_sub(2) as f64;
            assert_eq!(received.get(4).x, expected, "step {step}");
        }
    }

    #[test]
    fn lost_messages_keep_the_last_value_and_draws_are_pure() {
        let link = Link {
            delay: 0,
            loss: 0.5,
            seed: 7,
        };
        let mut received = Received::new(vec![1], |_| k(0.0));
        let mut last = 0.0;
        for step in 0..200 {
            received.update(&link, 2, step, |_, m| k(m as f64));
            if !link.lost(1, 2, step) {
                last = step as f64;
            }
            assert_eq!(received.get(1).x, last);
        }
        assert!(!link.lost(1, 2, 0));
        let lost = (1..10_001).filter(|&s| link.lost(1, 2, s)).count();
        assert!((4_800..5_200).contains(&lost), "{lost}");
        assert_eq!(
            link.lost(1, 2, 17),
            Link { delay: 3, ..link }.lost(1, 2, 17)
        );
        assert!(Link {
            delay: 0,
            loss: 0.0,
            seed: 7
        }
        .is_ideal());
    }
}
