//! `platoon composition`: the paper's Section 3.5 experiment. Simulated
//! shares of LV1, LV2 and PV against Eqs. (1)-(6) over p = 0.01 .. 0.99.

use platoon_model::composition::{self, r_squared, rmse, Shares};
use serde::Serialize;

#[derive(clap::Args)]
pub struct Args {
    /// Vehicles per sample.
    #[arg(long, default_value_t = 100)]
    vehicles: u32,
    /// Platoon size limit S.
    #[arg(long, default_value_t = 4)]
    platoon_size: u32,
    /// Samples averaged per p (the paper used one).
    #[arg(long, default_value_t = 100)]
    samples: u32,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Draw the shares against p (Figs. 3-4) into this folder, PNG and SVG.
    #[arg(long, value_name = "DIR")]
    plot: Option<std::path::PathBuf>,
}

/// Fit of one role's share: R² where the theory varies, RMSE where it is constant.
#[derive(Serialize)]
struct Fit {
    role: &'static str,
    r_squared: Option<f64>,
    rmse: f64,
}

#[derive(Serialize)]
struct Experiment {
    intensity: f64,
    samples: u32,
    fits: Vec<Fit>,
    #[serde(skip)]
    simulated: Vec<Shares>,
    #[serde(skip)]
    theory: Vec<Shares>,
}

/// A role's share out of [`Shares`].
type Pick = fn(&Shares) -> f64;

const PICKS: [(&str, Pick); 3] = [("LV1", |s| s.lv1), ("LV2", |s| s.lv2), ("PV", |s| s.pv)];

fn experiment(args: &Args, intensity: f64, samples: u32) -> Experiment {
    let ps: Vec<f64> = (1..=99).map(|i| i as f64 / 100.0).collect();
    let mut simulated = Vec::new();
    let mut theory = Vec::new();
    for &p in &ps {
        let mut mean = Shares::default();
        for s in 0..samples {
            let types = if intensity >= 1.0 {
                composition::block_types(args.vehicles, p)
            } else {
                composition::markov_types(args.vehicles, p, intensity, args.seed + s as u64)
            };
            let shares = Shares::of(&composition::place(&types, args.platoon_size));
            mean.lv1 += shares.lv1 / samples as f64;
            mean.lv2 += shares.lv2 / samples as f64;
            mean.pv += shares.pv / samples as f64;
        }
        simulated.push(mean);
        theory.push(composition::theory(p, args.platoon_size, intensity));
    }
    let fits = PICKS
        .iter()
        .map(|&(role, pick)| {
            let sim: Vec<f64> = simulated.iter().map(pick).collect();
            let th: Vec<f64> = theory.iter().map(pick).collect();
            Fit {
                role,
                r_squared: r_squared(&sim, &th),
                rmse: rmse(&sim, &th),
            }
        })
        .collect();
    Experiment {
        intensity,
        samples,
        fits,
        simulated,
        theory,
    }
}

/// Figs. 3-4: simulated shares (each sample count) and theory against p.
fn draw(dir: &std::path::Path, experiments: &[Experiment]) -> anyhow::Result<()> {
    use platoon_analysis::plot::{lines, Chart, Series, GREY, PALETTE};
    std::fs::create_dir_all(dir)?;
    let ps: Vec<f64> = (1..=99).map(|i| i as f64 / 100.0).collect();
    for intensity in [0.0, 1.0] {
        let runs: Vec<&Experiment> = experiments
            .iter()
            .filter(|e| e.intensity == intensity)
            .collect();
        let charts: Vec<Chart> = PICKS
            .iter()
            .map(|&(role, pick)| {
                let mut series: Vec<Series> = runs
                    .iter()
                    .enumerate()
                    .map(|(i, e)| Series {
                        label: Some(format!("simulated, {} sample(s)", e.samples)),
                        color: PALETTE[i],
                        points: ps
                            .iter()
                            .copied()
                            .zip(e.simulated.iter().map(pick))
                            .collect(),
                    })
                    .collect();
                series.push(Series {
                    label: Some("theory (Eqs. 1-6)".into()),
                    color: GREY,
                    points: ps
                        .iter()
                        .copied()
                        .zip(runs[0].theory.iter().map(pick))
                        .collect(),
                });
                Chart {
                    title: format!("P_{role}, O = {intensity}"),
                    x_label: "CAV penetration p".into(),
                    y_label: format!("share of {role}"),
                    series,
                    legend_left: true,
                }
            })
            .collect();
        for extension in ["png", "svg"] {
            lines(
                &dir.join(format!("composition_O{intensity}.{extension}")),
                &charts,
                3,
            )?;
        }
    }
    eprintln!(
        "figures: {}/composition_O0.png, composition_O1.png (and .svg)",
        dir.display()
    );
    Ok(())
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if args.vehicles < 2 || args.platoon_size < 1 || args.samples < 1 {
        return Err(crate::bad_input(
            "--vehicles must be >= 2, --platoon-size >= 1 and --samples >= 1",
        ));
    }
    let mut experiments = Vec::new();
    for intensity in [0.0, 1.0] {
        experiments.push(experiment(&args, intensity, 1));
        if intensity < 1.0 && args.samples > 1 {
            experiments.push(experiment(&args, intensity, args.samples));
        }
    }
    if let Some(dir) = &args.plot {
        draw(dir, &experiments)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&experiments)?);
        return Ok(());
    }
    outln!(
        "Composition, N = {}, S = {}, p = 0.01 .. 0.99 (Table 1; RMSE where the theory is constant)",
        args.vehicles, args.platoon_size
    );
    outln!(
        "{:>4} {:>8} {:>5} {:>12} {:>12}",
        "O",
        "samples",
        "role",
        "R^2",
        "RMSE"
    );
    for e in &experiments {
        for f in &e.fits {
            let r2 = f.r_squared.map_or("-".to_string(), |r| format!("{r:.4}"));
            outln!(
                "{:>4} {:>8} {:>5} {:>12} {:>12.5}",
                e.intensity,
                e.samples,
                f.role,
                r2,
                f.rmse
            );
        }
    }
    Ok(())
}
