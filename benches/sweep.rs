//! The whole paper grid (launch/paper-grid.toml, 1 020 one-hour runs) on one
//! thread and on every core: wall time, vehicle-steps per second, speed-up.
//!
//! `cargo bench --bench sweep`

use std::time::Instant;

use platoon_model::{engine, sweep};
use rayon::prelude::*;

fn main() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/launch/paper-grid.toml"
    ))
    .unwrap();
    let rows = sweep::rows(&text, &[]).unwrap();
    let vehicle_steps: f64 = rows
        .iter()
        .map(|r| r.scenario.vehicle_count() as f64 * (r.scenario.steps() + 1) as f64)
        .sum();
    println!(
        "{} runs, {:.2} billion vehicle-steps",
        rows.len(),
        vehicle_steps / 1e9
    );
    let mut single = 0.0;
    for threads in [
        1,
        std::thread::available_parallelism().map_or(2, |n| n.get()),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let started = Instant::now();
        let fuel: f64 = pool.install(|| {
            rows.par_iter()
                .map(|r| {
                    engine::run(&r.scenario)
                        .figures
                        .fuel_g_per_km
                        .unwrap_or(0.0)
                })
                .sum()
        });
        let seconds = started.elapsed().as_secs_f64();
        if threads == 1 {
            single = seconds;
        }
        println!(
            "{threads} thread(s): {seconds:6.1} s, {:5.1} M vehicle-steps/s, speed-up {:.2} (checksum {fuel:.3})",
            vehicle_steps / seconds / 1e6,
            single / seconds
        );
    }
}
