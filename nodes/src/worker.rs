//! The worker node: hosts a share of a run's vehicles on one session
//! ([`crate::host`]), so a run can span processes and machines.

use std::sync::Arc;
use std::time::Duration;

use platoon_model::run::RunSpec;
use zenoh::Session;

use crate::Ended;

/// Runs vehicles `ids` of `spec` until the run stops, on one host (which
/// leaves after `silence` without a word from the clock, [`crate::host::run`]).
pub async fn run(
    session: Session,
    spec: Arc<RunSpec>,
    ids: Vec<u32>,
    silence: Option<Duration>,
) -> anyhow::Result<Ended> {
    let n = spec.roster.ring.vehicles;
    if let Some(bad) = ids.iter().find(|&&id| id >= n) {
        anyhow::bail!(
            "vehicle {bad} is not in the roster of run {} ({n} vehicles)",
            spec.run
        );
    }
    crate::host::run(session, spec, ids, silence, None).await
}

/// The vehicles of worker `index` of `workers`: a contiguous share, so most
/// neighbours (predecessor, leader, follower) live in the same worker.
pub fn share(vehicles: u32, index: u32, workers: u32) -> Vec<u32> {
    let start = (vehicles as u64 * index as u64 / workers as u64) as u32;
    let end = (vehicles as u64 * (index as u64 + 1) / workers as u64) as u32;
    (start..end).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn shares_cover_every_vehicle_once() {
        let all: Vec<u32> = (0..3).flat_map(|w| super::share(10, w, 3)).collect();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(super::share(10, 0, 3), vec![0, 1, 2]);
        assert_eq!(super::share(10, 2, 3), vec![6, 7, 8, 9]);
    }
}
