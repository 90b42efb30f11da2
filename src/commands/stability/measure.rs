//! `platoon stability --measure`: the standard test of string stability in
//! simulation, for every strategy and topology, beside Eq. (26)'s prediction,
//! with the V2V delay at which each damping platoon stops damping.

use std::path::Path;
use std::time::Instant;

use platoon_model::amplification::{Measured, Outcome, StandardTest};
use platoon_model::composition::Role;
use platoon_model::scenario::Scenario;
use platoon_model::stability::partials;
use platoon_model::strategy::{Strategy, STRATEGIES};
use platoon_model::topology::Topology;
use rayon::prelude::*;
use serde::Serialize;

#[derive(clap::Args)]
pub struct MeasureArgs {
    /// Only these strategies (repeat the flag); all ten by default.
    #[arg(long = "strategy", value_name = "LV-PV")]
    strategies: Vec<String>,
    /// Only these topologies (repeat the flag); all five by default.
    #[arg(long = "topology", value_name = "KIND")]
    topologies: Vec<String>,
    /// Vehicles on the test's ring.
    #[arg(long, default_value_t = 100)]
    vehicles: u32,
    /// Platoon size on the test's ring.
    #[arg(long, default_value_t = 20)]
    platoon: u32,
    /// The leader's command while it brakes (m/s²).
    #[arg(long, default_value_t = -1.0, allow_negative_numbers = true)]
    brake: f64,
    /// How long it brakes (s).
    #[arg(long, default_value_t = 10.0)]
    brake_time: f64,
    /// Seconds measured from the start of braking.
    #[arg(long, default_value_t = 200.0)]
    window: f64,
    /// Try V2V delays up to this many steps for the threshold (0 = none).
    #[arg(long, default_value_t = 20)]
    max_delay: u64,
    /// Any scenario key for every test (law tables, lag, loss, delay_steps,
    /// classes, noise, seed); the ring, the platoons and the perturbation
    /// are the test's.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl MeasureArgs {
    /// The first of these flags given with a value other than its default.
    pub fn given(&self) -> Option<&'static str> {
        let defaults = StandardTest::default();
        [
            (!self.strategies.is_empty(), "--strategy"),
            (!self.topologies.is_empty(), "--topology"),
            (self.vehicles != defaults.vehicles, "--vehicles"),
            (self.platoon != defaults.platoon, "--platoon"),
            (self.brake != defaults.brake, "--brake"),
            (self.brake_time != defaults.brake_time, "--brake-time"),
            (self.window != defaults.window, "--window"),
            (self.max_delay != 20, "--max-delay"),
            (!self.sets.is_empty(), "--set"),
        ]
        .into_iter()
        .find_map(|(given, flag)| given.then_some(flag))
    }

    fn test(&self, speed: f64) -> anyhow::Result<StandardTest> {
        let bad = |flag: &str, value: f64, expected: &str| {
            Err(crate::bad_input(format!(
                "{flag} {value} is invalid: expected {expected}"
            )))
        };
        if !(self.brake.is_finite() && self.brake < 0.0) {
            return bad("--brake", self.brake, "a deceleration < 0 (m/s²)");
        }
        for (flag, value) in [("--brake-time", self.brake_time), ("--window", self.window)] {
            if !(value.is_finite() && value > 0.0) {
                return bad(flag, value, "a time > 0 (s)");
            }
        }
        if !(4..=10_000).contains(&self.vehicles) {
            return bad("--vehicles", self.vehicles.into(), "4 to 10 000 vehicles");
        }
        if !(2..=self.vehicles / 2).contains(&self.platoon) {
            return bad(
                "--platoon",
                self.platoon.into(),
                "a platoon of 2 to half the vehicles",
            );
        }
        if self.max_delay > 1000 {
            return bad("--max-delay", self.max_delay as f64, "at most 1000 steps");
        }
        Ok(StandardTest {
            vehicles: self.vehicles,
            platoon: self.platoon,
            speed,
            brake: self.brake,
            brake_time: self.brake_time,
            window: self.window,
            ..StandardTest::default()
        })
    }
}

/// One row: a test's result and Eq. (26)'s prediction for its followers'
/// law, where the paper makes one.
#[derive(Serialize)]
struct Row {
    #[serde(flatten)]
    measured: Measured,
    /// Eq. (26)'s criterion for the followers' law at the test's speed.
    eq26_criterion: Option<f64>,
    /// Whether Eq. (26) predicts string stability.
    eq26_stable: Option<bool>,
}

fn parse_all<T>(
    given: &[String],
    all: Vec<T>,
    parse: impl Fn(&str) -> Option<T>,
    flag: &str,
    names: &str,
) -> anyhow::Result<Vec<T>> {
    if given.is_empty() {
        return Ok(all);
    }
    given
        .iter()
        .map(|name| {
            parse(name).ok_or_else(|| {
                crate::bad_input(format!("{flag} {name} is unknown: expected one of {names}"))
            })
        })
        .collect()
}

pub fn main(args: &MeasureArgs, speed: f64, json: bool, plot: Option<&Path>) -> anyhow::Result<()> {
    if speed.is_nan() || speed <= 0.0 {
        return Err(crate::bad_input(format!(
            "--speed {speed} is invalid with --measure: expected an equilibrium speed in (0, 33.3] \
             m/s (a ring at rest cannot brake)"
        )));
    }
    let test = args.test(speed)?;
    let mut base = Scenario::default();
    for set in &args.sets {
        base.assign(set).map_err(crate::bad_input)?;
    }
    base.validate().map_err(crate::bad_input)?;
    base.check_inline().map_err(crate::bad_input)?;
    let steps = (test.settle + test.window) / base.dt;
    if (steps - steps.round()).abs() > 1e-9 {
        return Err(crate::bad_input(format!(
            "--window {} is invalid: expected a whole number of steps of dt = {} s after the \
             {} s of settling",
            test.window, base.dt, test.settle
        )));
    }
    let strategies = parse_all(
        &args.strategies,
        STRATEGIES
            .iter()
            .map(|s| Strategy::parse(s).expect("listed"))
            .collect(),
        Strategy::parse,
        "--strategy",
        &STRATEGIES.join(", "),
    )?;
    let topology_names: Vec<&str> = Topology::ALL.iter().map(|t| t.name()).collect();
    let topologies = parse_all(
        &args.topologies,
        Topology::ALL.to_vec(),
        Topology::parse,
        "--topology",
        &topology_names.join(", "),
    )?;
    // Human drivers first, then every strategy under every topology.
    let mut cases: Vec<(Option<Strategy>, Topology)> = vec![(None, base.topology)];
    for &strategy in &strategies {
        cases.extend(topologies.iter().map(|&t| (Some(strategy), t)));
    }
    let started = Instant::now();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows: Vec<Row> = cases
        .par_iter()
        .map(|&(strategy, topology)| {
            let mut scenario = base.clone();
            scenario.topology = topology;
            let measured = test
                .run(&scenario, strategy, args.max_delay)
                .map_err(crate::bad_input)?;
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            eprint!(
                "\rmeasured {n} / {} tests ({:.0} s)",
                cases.len(),
                started.elapsed().as_secs_f64()
            );
            Ok(row(measured, strategy, &scenario, speed))
        })
        .collect::<anyhow::Result<_>>()?;
    eprintln!();
    if let Some(dir) = plot {
        draw(dir, &rows)?;
    }
    if json {
        outln!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    print(&rows, &test, args.max_delay, base.dt);
    Ok(())
}

fn row(measured: Measured, strategy: Option<Strategy>, scenario: &Scenario, speed: f64) -> Row {
    // The paper's Eq. (26) covers laws that read only their predecessor;
    // CS (LPF) and BS (bidirectional) have no prediction there.
    let follower = match strategy {
        None => Some(platoon_model::laws::LawKind::IDM),
        Some(s) => Some(s.follower).filter(|law| !law.uses_leader() && !law.uses_gap_behind()),
    };
    let role = if strategy.is_some() {
        Role::PV
    } else {
        Role::HV
    };
    let prediction = follower.and_then(|law| partials(&scenario.laws.law(law, role), speed));
    Row {
        measured,
        eq26_criterion: prediction.map(|p| p.criterion()),
        eq26_stable: prediction.map(|p| p.is_string_stable()),
    }
}

fn print(rows: &[Row], test: &StandardTest, max_delay: u64, dt: f64) {
    outln!(
        "Standard test: {} vehicles at {} m/s, platoons of {}; the first platoon's leader brakes \
         at {} m/s² for {} s after {} s; peaks over {} s",
        test.vehicles,
        test.speed,
        test.platoon,
        test.brake,
        test.brake_time,
        test.settle,
        test.window
    );
    outln!(
        "Peaks of the first platoon, leader to tail (for humans, places 1 to {}); Eq. 26 for \
         the followers' law with the scenario's law tables",
        test.vehicles / 2
    );
    outln!(
        "{:<10} {:<9} {:>10} {:>10} {:<18} {:>10} {:<7} {:>12}",
        "strategy",
        "topology",
        "peak lead",
        "peak tail",
        "measured",
        "ratio/veh",
        "Eq. 26",
        "delay limit"
    );
    for r in rows {
        let m = &r.measured;
        let headline = m.headline();
        let eq26 = match (r.eq26_criterion, r.eq26_stable) {
            (Some(_), Some(true)) => "stable".to_string(),
            (Some(_), Some(false)) => "unstable".to_string(),
            _ => "—".to_string(),
        };
        let limit = match (m.outcome, m.delay_threshold) {
            (Outcome::Damps, Some(d)) => format!("{d:.1} s"),
            (Outcome::Damps, None) if m.strategy.is_some() && max_delay > 0 => {
                format!("> {:.1} s", max_delay as f64 * dt)
            }
            _ => "—".to_string(),
        };
        outln!(
            "{:<10} {:<9} {:>10.3} {:>10.3} {:<18} {:>10} {:<7} {:>12}",
            m.strategy.as_deref().unwrap_or("IDM (HV)"),
            if m.strategy.is_some() {
                m.topology.as_str()
            } else {
                "—"
            },
            headline.leader_peak,
            headline.tail_peak,
            m.outcome.to_string(),
            headline
                .mean_ratio
                .map_or("—".into(), |r| format!("{r:.5}")),
            eq26,
            limit
        );
    }
}

/// Each test's peak speed deviation by place behind the braking leader,
/// one panel per topology (human drivers in every panel).
fn draw(dir: &Path, rows: &[Row]) -> anyhow::Result<()> {
    use platoon_analysis::plot::{lines, Chart, Series, GREY, PALETTE};
    std::fs::create_dir_all(dir)?;
    let series = |row: &Row, color| {
        let s = &row.measured.stability;
        let places = match s.platoons.first() {
            Some(p) => p.members as usize,
            None => s.string_length as usize + 1,
        };
        Series {
            label: Some(row.measured.strategy.clone().unwrap_or("IDM (HV)".into())),
            color,
            points: s.vehicles[..places]
                .iter()
                .map(|v| (v.place as f64, v.peak_deviation))
                .collect(),
        }
    };
    let humans = rows.iter().find(|r| r.measured.strategy.is_none());
    let mut topologies: Vec<&str> = Vec::new();
    for row in rows.iter().filter(|r| r.measured.strategy.is_some()) {
        if !topologies.contains(&row.measured.topology.as_str()) {
            topologies.push(&row.measured.topology);
        }
    }
    let charts: Vec<Chart> = topologies
        .iter()
        .map(|topology| {
            let mut lines: Vec<Series> = rows
                .iter()
                .filter(|r| r.measured.strategy.is_some() && r.measured.topology == *topology)
                .enumerate()
                .map(|(i, r)| series(r, PALETTE[i % PALETTE.len()]))
                .collect();
            if let Some(h) = humans {
                let mut idm = series(h, GREY);
                // Only as far along as the platoons, to share the axis.
                idm.points
                    .truncate(lines.first().map_or(usize::MAX, |l| l.points.len()));
                lines.push(idm);
            }
            Chart {
                title: format!("peak speed deviation, topology {topology}"),
                x_label: "places behind the braking leader".into(),
                y_label: "peak |v - v_e| (m/s)".into(),
                series: lines,
                legend_left: false,
            }
        })
        .collect();
    for extension in ["png", "svg"] {
        lines(&dir.join(format!("amplification.{extension}")), &charts, 2)?;
    }
    eprintln!("figure: {}/amplification.png (and .svg)", dir.display());
    Ok(())
}
