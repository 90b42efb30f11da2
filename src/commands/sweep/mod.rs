//! `platoon sweep`: a grid of scenarios on the inline engine on every core,
//! results written row by row as runs finish (so an interrupted sweep
//! resumes), shards for several machines, merge, the paper's figures, and
//! charts of any column. With `--measure`, each row is the standard test of
//! string stability under the row's keys instead.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use platoon_analysis::plot::{self, Chart, Series, GREY, PALETTE};
use platoon_model::amplification::StandardTest;
use platoon_model::engine::{self, Summary};
use platoon_model::keys::KEYS;
use platoon_model::metrics::{emission, nfr, vsp, Pollutant};
use platoon_model::scenario::Scenario;
use platoon_model::strategy::STRATEGIES;
use platoon_model::sweep::{self, scenario_columns, scenario_values, Shard};
use rayon::prelude::*;

use crate::bad_input;

mod chart;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    /// Grid file (TOML: [scenario] fixed values, [[grid]] blocks of axes).
    #[arg(required = true)]
    grid: Option<PathBuf>,
    /// Output folder: results.csv and figures/ (stability.csv with --measure).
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
    /// Run the standard test of string stability (as `stability --measure`)
    /// under each row's keys instead of the row: its strategy (human drivers
    /// when penetration = 0), topology, laws, delay, loss, lag and classes,
    /// into DIR/stability.csv. The test sets its own ring, vehicles,
    /// penetration, platoons, duration, warmup and perturbation, and the
    /// file's scenario columns show the test's.
    #[arg(long)]
    measure: bool,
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
    /// Draw any numeric column of a results or stability CSV against
    /// another, a line per value of one column and a panel per value of a
    /// third.
    Chart(Box<chart::Args>),
}

/// Columns of a stability file, after [`scenario_columns`]: the standard
/// test's outcome and its [`Headline`](platoon_model::amplification::Headline).
const MEASURE_COLUMNS: [&str; 5] = [
    "outcome",
    "leader_peak",
    "tail_peak",
    "mean_ratio",
    "speed_spread",
];

/// What a sweep does with each row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Job {
    /// Runs the row's scenario.
    Run,
    /// The standard test of string stability under the row's keys.
    Measure,
}

impl Job {
    const ALL: [Job; 2] = [Job::Run, Job::Measure];

    fn file(self) -> &'static str {
        match self {
            Job::Run => "results.csv",
            Job::Measure => "stability.csv",
        }
    }

    fn header(self) -> Vec<&'static str> {
        let results: &[&str] = match self {
            Job::Run => &Summary::COLUMNS,
            Job::Measure => &MEASURE_COLUMNS,
        };
        scenario_columns().chain(results.iter().copied()).collect()
    }

    /// Human drivers alone where the row has no CAV, else its strategy.
    fn tested(scenario: &Scenario) -> Option<platoon_model::strategy::Strategy> {
        (scenario.penetration > 0.0).then_some(scenario.strategy)
    }

    /// What the row runs, as its results file shows it: the row's scenario,
    /// or the standard test's under the row's keys. Computed for every row
    /// before any runs, so a row that cannot be done fails the sweep at once.
    fn scenario(self, row: &Scenario) -> Result<Scenario, String> {
        match self {
            Job::Run => Ok(row.clone()),
            Job::Measure => StandardTest::default().scenario(row, Job::tested(row)),
        }
    }

    /// Does the row: its result columns and the vehicle-steps it took.
    fn run(self, scenario: &Scenario) -> Result<(Vec<String>, u64), String> {
        match self {
            Job::Run => {
                let summary = engine::run(scenario);
                let steps = (summary.steps + 1) * summary.vehicles as u64;
                Ok((Summary::row(&summary).to_vec(), steps))
            }
            Job::Measure => {
                let test = StandardTest::default();
                let measured = test.run(scenario, Job::tested(scenario), 0)?;
                let headline = measured.headline();
                let steps = ((test.settle + test.window) / scenario.dt).round() as u64 + 1;
                let opt = |x: Option<f64>| x.map_or(String::new(), |x| x.to_string());
                let columns = vec![
                    measured.outcome.name().to_string(),
                    headline.leader_peak.to_string(),
                    headline.tail_peak.to_string(),
                    opt(headline.mean_ratio),
                    measured.stability.speed_spread.to_string(),
                ];
                Ok((columns, steps * u64::from(test.vehicles)))
            }
        }
    }
}

/// The rows of a results or stability CSV (header checked) and which it is.
fn read_results(path: &Path) -> anyhow::Result<(Job, Vec<csv::StringRecord>)> {
    let unreadable =
        |e: csv::Error| bad_input(format!("unreadable results CSV {}: {e}", path.display()));
    let mut reader = csv::Reader::from_path(path)
        .map_err(|e| bad_input(format!("cannot read results CSV {}: {e}", path.display())))?;
    let found: Vec<String> = reader
        .headers()
        .map_err(unreadable)?
        .iter()
        .map(str::to_string)
        .collect();
    let Some(job) = Job::ALL.into_iter().find(|job| found == job.header()) else {
        return Err(bad_input(format!(
            "{} is not a platoon results CSV: expected a column per scenario key ({}, ...), \
             then {} (results.csv) or {} (stability.csv)",
            path.display(),
            scenario_columns().take(3).collect::<Vec<_>>().join(","),
            Summary::COLUMNS.join(","),
            MEASURE_COLUMNS.join(",")
        )));
    };
    let records = reader
        .records()
        .map(|r| r.map_err(unreadable))
        .collect::<anyhow::Result<_>>()?;
    Ok((job, records))
}

/// The rows of a results CSV of `job`.
fn read_job(path: &Path, job: Job) -> anyhow::Result<Vec<csv::StringRecord>> {
    match read_results(path)? {
        (found, records) if found == job => Ok(records),
        (found, _) => Err(bad_input(format!(
            "{} holds {}, not {}",
            path.display(),
            found.describe(),
            job.describe()
        ))),
    }
}

impl Job {
    fn describe(self) -> &'static str {
        match self {
            Job::Run => "the runs of a sweep (results.csv)",
            Job::Measure => "standard tests (stability.csv, from sweep --measure)",
        }
    }
}

fn key(record: &csv::StringRecord) -> String {
    record.iter().take(KEYS.len()).collect::<Vec<_>>().join(",")
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.action {
        Some(Action::Merge { out, inputs }) => merge(&out, &inputs),
        Some(Action::Plot { dir }) => figures(&dir),
        Some(Action::Chart(args)) => chart::main(*args),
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
    let job = if args.measure { Job::Measure } else { Job::Run };
    let runs: Vec<Scenario> = rows
        .iter()
        .enumerate()
        .map(|(i, row)| {
            job.scenario(&row.scenario)
                .map_err(|e| bad_input(format!("{}: grid row {}: {e}", grid.display(), i + 1)))
        })
        .collect::<anyhow::Result<_>>()?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let results = out.join(job.file());
    let done: HashSet<String> = if results.exists() {
        read_job(&results, job)?.iter().map(key).collect()
    } else {
        HashSet::new()
    };
    // Rows that run the same scenario (tests of rows that differ only in
    // what the test sets) run once.
    let mut seen = done;
    let todo: Vec<_> = rows
        .iter()
        .zip(&runs)
        .enumerate()
        .filter(|(i, _)| args.shard.is_none_or(|s| s.contains(*i)))
        .map(|(_, pair)| pair)
        .filter(|(_, run)| seen.insert(scenario_values(run).join(",")))
        .collect();
    let skipped = rows.len() - todo.len();
    eprintln!(
        "{} rows in the grid; {} to run, {skipped} done already, in other shards or repeating \
         a row",
        rows.len(),
        todo.len()
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    crate::signals::install()?;
    let started = Instant::now();
    let (written, vehicle_steps) = run_rows(&todo, job, &results, &pool)?;
    if let Some(signal) = crate::signals::caught() {
        anyhow::bail!(
            "interrupted by {signal} after {written} of {} rows; {} holds them, and the same \
             command goes on from there",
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
    match (args.no_plot, job) {
        (false, Job::Run) => paper_figures(&rows, &out),
        _ => Ok(()),
    }
}

/// Runs the rows `todo` of `job` on `pool`, appending each to `results` as
/// it finishes (the header first, to a new file), with a progress bar;
/// after a signal the rows under way finish and no new one starts. The rows
/// written and their vehicle-steps.
fn run_rows(
    todo: &[(&sweep::Row, &Scenario)],
    job: Job,
    results: &Path,
    pool: &rayon::ThreadPool,
) -> anyhow::Result<(u64, u64)> {
    let mut file = OpenOptions::new().create(true).append(true).open(results)?;
    if file.metadata()?.len() == 0 {
        writeln!(file, "{}", job.header().join(","))?;
    }
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(file);
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{bar:30} {pos}/{len} runs  {per_sec}  eta {eta}  {msg}",
    )?);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let (sender, receiver) = mpsc::channel::<Result<(Vec<String>, u64), String>>();
    let vehicle_steps = std::thread::scope(|scope| -> anyhow::Result<u64> {
        scope.spawn(|| {
            pool.install(|| {
                todo.par_iter().for_each_with(sender, |sender, (row, run)| {
                    if crate::signals::caught().is_some() || failed.load(Ordering::Relaxed) {
                        return;
                    }
                    let done = job.run(&row.scenario).map(|(columns, steps)| {
                        let mut record = scenario_values(run);
                        record.extend(columns);
                        (record, steps)
                    });
                    failed.fetch_or(done.is_err(), Ordering::Relaxed);
                    let _ = sender.send(done);
                })
            })
        });
        let mut total = 0;
        for done in receiver {
            // Checked before the sweep, so a failure here is the program's.
            let (record, steps) = done.map_err(|e| anyhow::anyhow!("a row failed: {e}"))?;
            writer.write_record(&record)?;
            writer.flush()?;
            total += steps;
            bar.inc(1);
            bar.set_message(format!("{} {} p={}", record[1], record[4], record[3]));
        }
        Ok(total)
    })?;
    bar.finish_and_clear();
    Ok((bar.position(), vehicle_steps))
}

/// The paper's figures of a sweep in `out`, which draw a line per strategy
/// over p and density: a grid that varies other axes would fold its rows
/// into those lines, and gets none.
fn paper_figures(rows: &[sweep::Row], out: &Path) -> anyhow::Result<()> {
    let mut values: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for (key, value) in rows.iter().flat_map(|row| &row.axes) {
        values.entry(key).or_default().insert(value);
    }
    let other = values.iter().find(|(key, values)| {
        values.len() > 1 && !["strategy", "penetration", "density"].contains(key)
    });
    match other {
        None => figures(out),
        Some((axis, _)) => {
            eprintln!(
                "no figures: the paper's figures vary strategy, penetration and density only, \
                 and this grid varies `{axis}`; draw its columns with `platoon sweep chart` \
                 (or the paper's anyway with `platoon sweep plot`)"
            );
            Ok(())
        }
    }
}

fn merge(out: &Path, inputs: &[PathBuf]) -> anyhow::Result<()> {
    let mut seen = HashSet::new();
    let mut writer =
        csv::Writer::from_path(out).with_context(|| format!("writing {}", out.display()))?;
    let mut rows = 0;
    let mut merged = None;
    for input in inputs {
        let (job, records) = read_results(input)?;
        match merged {
            None => {
                writer.write_record(job.header())?;
                merged = Some(job);
            }
            Some(first) if first != job => {
                return Err(bad_input(format!(
                    "{} holds {}, unlike the files before it",
                    input.display(),
                    job.describe()
                )))
            }
            Some(_) => {}
        }
        for record in records {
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
    let records = read_job(results, Job::Run)?;
    let header = Job::Run.header();
    let column = |name: &str| {
        header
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
