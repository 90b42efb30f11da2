//! The worker node: hosts a share of a run's vehicles as tasks on one
//! session, so a run can span processes and machines (one worker per host).

use std::sync::Arc;

use platoon_model::run::RunSpec;
use zenoh::Session;

use crate::vehicle::{self, Ended};

/// Runs vehicles `ids` of `spec` until the run stops; the first abort (in
/// time) is the worker's.
pub async fn run(session: Session, spec: Arc<RunSpec>, ids: Vec<u32>) -> anyhow::Result<Ended> {
    let n = spec.roster.ring.vehicles;
    if let Some(bad) = ids.iter().find(|&&id| id >= n) {
        anyhow::bail!(
            "vehicle {bad} is not in the roster of run {} ({n} vehicles)",
            spec.run
        );
    }
    let mut vehicles = tokio::task::JoinSet::new();
    for id in ids {
        vehicles.spawn(vehicle::run(session.clone(), spec.clone(), id));
    }
    let mut ended = Ended::Stopped;
    while let Some(finished) = vehicles.join_next().await {
        match finished?? {
            Ended::Stopped => {}
            aborted if ended == Ended::Stopped => ended = aborted,
            Ended::Aborted(_) => {}
        }
    }
    Ok(ended)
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
