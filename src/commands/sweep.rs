//! `platoon sweep`: a grid of scenarios on the inline engine on every core,
//! results written row by row as runs finish (so an interrupted sweep
//! resumes), shards for several machines, merge, and the paper's figures.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use platoon_model::engine::{self, Summary};
use platoon_model::keys::KEYS;
use platoon_model::metrics::{emission, nfr, vsp, Pollutant};
use platoon_model::strategy::STRATEGIES;
use platoon_model::sweep::{self, scenario_columns, scenario_values, Shard};
use platoon_recordings::plot::{self, Chart, Series, GREY, PALETTE};
use rayon::prelude::*;

use crate::bad_input;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    /// Grid file (TOML: [scenario] fixed values, [[grid]] blocks of axes).
    #[arg(required = true)]
    grid: Option<PathBuf>,
    /// Output folder: results.csv and figures/.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Change a fixed value of every row: `--set duration=600` (an axis of
    /// the same key still varies).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Run only shard I of N (every N-th row), e.g. 1/2.
    #[arg(long, value_parser = clap::value_parser!(Shard))]
    shard: Option<Shard>,
    /// Worker threads (default: every core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Do not draw the figures at the end.
    #[arg(long)]
    no_plot: bool,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Join results CSVs (shards) into one, without duplicate rows.
    Merge {
        /// The merged CSV.
        #[arg(long)]
        out: PathBuf,
        /// The CSVs to join.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// Draw the paper's figures from DIR/results.csv into DIR/figures.
    Plot { dir: PathBuf },
}

/// Summary columns of a results file, after [`scenario_columns`].
const SUMMARY_COLUMNS: [&str; 13] = [
    "cavs",
    "HV",
    "LV1",
    "LV2",
    "PV",
    "mean_speed",
    "fuel_g_per_km",
    "co2_g_per_km",
    "nox_g_per_km",
    "voc_g_per_km",
    "pm_g_per_km",
    "collisions",
    "min_gap",
];

fn header() -> Vec<&'static str> {
    scenario_columns()
        .chain(SUMMARY_COLUMNS.iter().copied())
        .collect()
}

fn summary_columns(s: &Summary) -> [String; 13] {
    let f = &s.figures;
    let opt = |x: Option<f64>| x.map_or(String::new(), |x| x.to_string());
    [
        s.cavs.to_string(),
        s.roles.hv.to_string(),
        s.roles.lv1.to_string(),
        s.roles.lv2.to_string(),
        s.roles.pv.to_string(),
        f.mean_speed.to_string(),
        opt(f.fuel_g_per_km),
        opt(f.co2_g_per_km),
        opt(f.nox_g_per_km),
        opt(f.voc_g_per_km),
        opt(f.pm_g_per_km),
        f.collisions.to_string(),
        f.min_gap.to_string(),
    ]
}

/// The rows of a results CSV (header checked), keyed by their scenario columns.
fn read_results(path: &Path) -> anyhow::Result<Vec<csv::StringRecord>> {
    let mut reader = csv::Reader::from_path(path)
        .map_err(|e| bad_input(format!("cannot read results CSV {}: {e}", path.display())))?;
    let found: Vec<String> = reader
        .headers()
        .map_err(|e| bad_input(format!("unreadable results CSV {}: {e}", path.display())))?
        .iter()
        .map(str::to_string)
        .collect();
    if found != header() {
        return Err(bad_input(format!(
            "{} is not a platoon results CSV: expected the columns {}",
            path.display(),
            header().join(",")
        )));
    }
    reader
        .records()
        .map(|r| {
            r.map_err(|e| bad_input(format!("unreadable results CSV {}: {e}", path.display())))
        })
        .collect()
}

fn key(record: &csv::StringRecord) -> String {
    record.iter().take(KEYS.len()).collect::<Vec<_>>().join(",")
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.action {
        Some(Action::Merge { out, inputs }) => merge(&out, &inputs),
        Some(Action::Plot { dir }) => figures(&dir),
        None => run(args),
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let grid = args.grid.expect("clap requires it");
    let out = args.out.expect("clap requires it");
    let text = std::fs::read_to_string(&grid)
        .map_err(|e| bad_input(format!("cannot read grid file {}: {e}", grid.display())))?;
    let rows = sweep::rows(&text, &args.sets)
        .map_err(|e| bad_input(format!("{}: {e}", grid.display())))?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let results = out.join("results.csv");
    let done: HashSet<String> = if results.exists() {
        read_results(&results)?.iter().map(key).collect()
    } else {
        HashSet::new()
    };
    let todo: Vec<_> = rows
        .iter()
        .enumerate()
        .filter(|(i, _)| args.shard.is_none_or(|s| s.contains(*i)))
        .map(|(_, row)| row)
        .filter(|row| !done.contains(&scenario_values(&row.scenario).join(",")))
        .collect();
    let skipped = rows.len() - todo.len();
    eprintln!(
        "{} rows in the grid; {} to run, {skipped} done already or in other shards",
        rows.len(),
        todo.len()
    );
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&results)?;
    if done.is_empty() && file.metadata()?.len() == 0 {
        writeln!(file, "{}", header().join(","))?;
    }
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(file);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{bar:30} {pos}/{len} runs  {per_sec}  eta {eta}  {msg}",
    )?);
    crate::signals::install()?;
    let started = Instant::now();
    let (sender, receiver) = mpsc::channel::<(Vec<String>, u64)>();
    let vehicle_steps = std::thread::scope(|scope| -> anyhow::Result<u64> {
        scope.spawn(|| {
            pool.install(|| {
                todo.par_iter().for_each_with(sender, |sender, row| {
                    // After a signal the rows under way finish; no new one starts.
                    if crate::signals::caught().is_some() {
                        return;
                    }
                    let summary = engine::run(&row.scenario);
                    let steps = (summary.steps + 1) * summary.vehicles as u64;
                    let mut record = scenario_values(&row.scenario);
                    record.extend(summary_columns(&summary));
                    let _ = sender.send((record, steps));
                })
            })
        });
        let mut total = 0;
        for (record, steps) in receiver {
            writer.write_record(&record)?;
            writer.flush()?;
            total += steps;
            bar.inc(1);
            bar.set_message(format!("{} {} p={}", record[1], record[4], record[3]));
        }
        Ok(total)
    })?;
    bar.finish_and_clear();
    if let Some(signal) = crate::signals::caught() {
        anyhow::bail!(
            "interrupted by {signal} after {} of {} rows; {} holds them, and the same \
             command goes on from there",
            bar.position(),
            todo.len(),
            results.display()
        );
    }
    let seconds = started.elapsed().as_secs_f64();
    eprintln!(
        "{} runs in {seconds:.1} s: {:.1} M vehicle-steps/s on {} threads; results in {}",
        todo.len(),
        vehicle_steps as f64 / seconds.max(1e-9) / 1e6,
        pool.current_num_threads(),
        results.display()
    );
    if !args.no_plot {
        figures(&out)?;
    }
    Ok(())
}

fn merge(out: &Path, inputs: &[PathBuf]) -> anyhow::Result<()> {
    let mut seen = HashSet::new();
    let mut writer =
        csv::Writer::from_path(out).with_context(|| format!("writing {}", out.display()))?;
    writer.write_record(header())?;
    let mut rows = 0;
    for input in inputs {
        for record in read_results(input)? {
            if seen.insert(key(&record)) {
                writer.write_record(&record)?;
                rows += 1;
            }
        }
    }
    writer.flush()?;
    eprintln!(
        "{rows} rows from {} files in {}",
        inputs.len(),
        out.display()
    );
    Ok(())
}

/// One result: the values the figures need.
struct Point {
    strategy: String,
    penetration: f64,
    density: f64,
    values: [Option<f64>; 5],
}

const METRICS: [(&str, &str); 5] = [
    ("fuel", "fuel (g/km)"),
    ("co2", "CO2 (g/km)"),
    ("nox", "NOx (g/km)"),
    ("voc", "VOC (g/km)"),
    ("pm", "PM (g/km)"),
];

fn figures(dir: &Path) -> anyhow::Result<()> {
    let points = read_points(&dir.join("results.csv"))?;
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures)?;
    let mut drawn = 0;
    for (metric, (name, label)) in METRICS.iter().enumerate() {
        let charts = against_density(&points, metric, label);
        drawn += draw_both(&figures, &format!("{name}_vs_density"), &charts, 3)?;
        let charts = against_penetration(&points, metric, label);
        drawn += draw_both(&figures, &format!("{name}_vs_penetration"), &charts, 3)?;
    }
    drawn += equilibrium(&figures)?;
    eprintln!("{drawn} figures in {}", figures.display());
    Ok(())
}

/// The rows of a results CSV as points of the figures.
fn read_points(results: &Path) -> anyhow::Result<Vec<Point>> {
    let records = read_results(results)?;
    let column = |name: &str| {
        header()
            .iter()
            .position(|h| *h == name)
            .expect("a known column")
    };
    let number =
        |r: &csv::StringRecord, name: &str| r.get(column(name)).and_then(|v| v.parse::<f64>().ok());
    Ok(records
        .iter()
        .map(|r| Point {
            strategy: r[column("strategy")].to_string(),
            penetration: number(r, "penetration").unwrap_or(f64::NAN),
            density: number(r, "density").unwrap_or(f64::NAN),
            values: [
                number(r, "fuel_g_per_km"),
                number(r, "co2_g_per_km"),
                number(r, "nox_g_per_km"),
                number(r, "voc_g_per_km"),
                number(r, "pm_g_per_km"),
            ],
        })
        .collect())
}

/// `metric` against density, a panel per p, with the pure-HV runs in each
/// (Figs. 11, 13, 15, 17, 19).
fn against_density(points: &[Point], metric: usize, label: &str) -> Vec<Chart> {
    let penetrations: BTreeSet<u64> = points
        .iter()
        .filter(|p| p.penetration > 0.0)
        .map(|p| (p.penetration * 100.0).round() as u64)
        .collect();
    let pure_hv: Vec<(f64, f64)> = sorted(
        points
            .iter()
            .filter(|p| p.penetration == 0.0)
            .filter_map(|p| Some((p.density, p.values[metric]?))),
    );
    penetrations
        .iter()
        .map(|&pct| {
            let p = pct as f64 / 100.0;
            let mut series = strategy_series(
                points,
                |pt| (pt.penetration - p).abs() < 1e-9,
                |pt| pt.density,
                metric,
            );
            if !pure_hv.is_empty() {
                series.push(Series {
                    label: Some("all HV".into()),
                    color: GREY,
                    points: pure_hv.clone(),
                });
            }
            Chart {
                title: format!("p = {p}"),
                x_label: "density (veh/km)".into(),
                y_label: label.to_string(),
                series,
                legend_left: true,
            }
        })
        .collect()
}

/// `metric` against p at 15, 55 and 95 veh/km, p = 0 being the pure-HV run
/// (Figs. 12, 14, 16, 18, 20).
fn against_penetration(points: &[Point], metric: usize, label: &str) -> Vec<Chart> {
    [15.0, 55.0, 95.0]
        .iter()
        .filter(|&&d| points.iter().any(|p| p.density == d))
        .map(|&d| {
            let hv = points
                .iter()
                .find(|p| p.penetration == 0.0 && p.density == d)
                .and_then(|p| p.values[metric]);
            let mut series = strategy_series(
                points,
                |pt| pt.density == d && pt.penetration > 0.0,
                |pt| pt.penetration,
                metric,
            );
            if let Some(hv) = hv {
                for s in &mut series {
                    s.points.insert(0, (0.0, hv));
                }
            }
            Chart {
                title: format!("{d} veh/km"),
                x_label: "CAV penetration p".into(),
                y_label: label.to_string(),
                series,
                legend_left: false,
            }
        })
        .collect()
}

fn sorted(points: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = points.collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

/// A line per strategy through the points `select` keeps, x from `x`.
fn strategy_series(
    points: &[Point],
    select: impl Fn(&Point) -> bool,
    x: impl Fn(&Point) -> f64,
    metric: usize,
) -> Vec<Series> {
    let mut by_strategy: BTreeMap<usize, Vec<(f64, f64)>> = BTreeMap::new();
    for p in points.iter().filter(|p| select(p)) {
        if let (Some(i), Some(v)) = (
            STRATEGIES.iter().position(|s| *s == p.strategy),
            p.values[metric],
        ) {
            by_strategy.entry(i).or_default().push((x(p), v));
        }
    }
    by_strategy
        .into_iter()
        .map(|(i, pts)| Series {
            label: Some(STRATEGIES[i].to_string()),
            color: PALETTE[i],
            points: sorted(pts.into_iter()),
        })
        .collect()
}

fn draw_both(dir: &Path, name: &str, charts: &[Chart], columns: usize) -> anyhow::Result<usize> {
    if charts.is_empty() {
        return Ok(0);
    }
    for extension in ["png", "svg"] {
        plot::lines(&dir.join(format!("{name}.{extension}")), charts, columns)?;
    }
    Ok(2)
}

/// Figs. 9-10: fuel and emissions per km of a vehicle at constant speed.
fn equilibrium(dir: &Path) -> anyhow::Result<usize> {
    let speeds: Vec<f64> = (1..=333).map(|i| i as f64 * 0.1).collect();
    let per_km = |rate: &dyn Fn(f64) -> f64| {
        speeds
            .iter()
            .map(|&v| (v, 1000.0 * rate(v) / v))
            .collect::<Vec<_>>()
    };
    let curves: [(&str, Vec<(f64, f64)>); 5] = [
        ("fuel (g/km)", per_km(&|v| nfr(vsp(v, 0.0)))),
        ("CO2 (g/km)", per_km(&|v| emission(Pollutant::Co2, v, 0.0))),
        ("NOx (g/km)", per_km(&|v| emission(Pollutant::Nox, v, 0.0))),
        ("VOC (g/km)", per_km(&|v| emission(Pollutant::Voc, v, 0.0))),
        ("PM (g/km)", per_km(&|v| emission(Pollutant::Pm, v, 0.0))),
    ];
    let charts: Vec<Chart> = curves
        .into_iter()
        .map(|(label, points)| Chart {
            title: format!(
                "{} at equilibrium",
                label.split(' ').next().unwrap_or(label)
            ),
            x_label: "equilibrium speed (m/s)".into(),
            y_label: label.into(),
            series: vec![Series {
                label: None,
                color: PALETTE[0],
                points,
            }],
            legend_left: false,
        })
        .collect();
    draw_both(dir, "equilibrium", &charts, 3)
}
