//! `platoon stability`: Eq. (26) for every law (Table 4) and VTG2 over speed
//! (Fig. 6), from the implemented laws' numerical derivatives.

use platoon_model::composition::Role;
use platoon_model::laws::{LawKind, Laws};
use platoon_model::stability::{checked_laws, partials, Partials};
use serde::Serialize;

mod measure;
pub use measure::MeasureArgs;

#[derive(clap::Args)]
pub struct Args {
    /// Equilibrium speed of the per-law table, and of --measure's ring (m/s).
    #[arg(long, default_value_t = 20.0)]
    speed: f64,
    /// Measure string stability in simulation instead: the standard test
    /// (docs/model.md section 9.1) for every strategy and topology.
    #[arg(long)]
    measure: bool,
    #[command(flatten)]
    test: MeasureArgs,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
    /// Draw Fig. 6 (VTG2's Eq. 26 over speed) and |G(jω)| of every law
    /// (Eq. 25) at --speed into this folder, PNG and SVG.
    #[arg(long, value_name = "DIR")]
    plot: Option<std::path::PathBuf>,
}

/// Fig. 6 and the magnitude of Eq. (25) per law.
fn draw(dir: &std::path::Path, speed: f64) -> anyhow::Result<()> {
    use platoon_analysis::plot::{lines, Chart, Series, PALETTE};
    std::fs::create_dir_all(dir)?;
    let vtg2 = Laws::default().law(LawKind::VTG2, Role::PV);
    let fig6 = Chart {
        title: "VTG2: Eq. (26) over speed".into(),
        x_label: "equilibrium speed (m/s)".into(),
        y_label: "g_v^2 - 2 g_v g_dv - 2(1 - k) g_x".into(),
        series: vec![Series {
            label: None,
            color: PALETTE[0],
            points: (0..=333)
                .filter_map(|i| partials(&vtg2, i as f64 * 0.1).map(|p| (p.speed, p.criterion())))
                .collect(),
        }],
        legend_left: true,
    };
    let omegas: Vec<f64> = (1..=300).map(|i| i as f64 * 0.01).collect();
    let gains = Chart {
        title: format!("|G(jω)| at v_e = {speed} m/s (Eq. 25)"),
        x_label: "ω (rad/s)".into(),
        y_label: "|G(jω)|".into(),
        series: checked_laws(&Laws::default())
            .into_iter()
            .enumerate()
            .filter_map(|(i, (name, law))| {
                let p = partials(&law, speed)?;
                Some(Series {
                    label: Some(name.to_string()),
                    color: PALETTE[i],
                    points: omegas
                        .iter()
                        .map(|&w| (w, p.transfer_magnitude(w)))
                        .collect(),
                })
            })
            .collect(),
        legend_left: false,
    };
    for extension in ["png", "svg"] {
        lines(
            &dir.join(format!("stability.{extension}")),
            &[fig6.clone(), gains.clone()],
            2,
        )?;
    }
    eprintln!("figure: {}/stability.png (and .svg)", dir.display());
    Ok(())
}

#[derive(Serialize)]
struct Row {
    law: &'static str,
    #[serde(flatten)]
    partials: Partials,
    criterion: f64,
    string_stable: bool,
}

#[derive(Serialize)]
struct Report {
    table_4: Vec<Row>,
    vtg2_over_speed: Vec<Row>,
}

fn row(law: &'static str, p: Partials) -> Row {
    Row {
        law,
        criterion: p.criterion(),
        string_stable: p.is_string_stable(),
        partials: p,
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if !(0.0..=33.3).contains(&args.speed) {
        return Err(crate::bad_input(format!(
            "--speed {} is out of range: expected an equilibrium speed in [0, 33.3] m/s",
            args.speed
        )));
    }
    if args.measure {
        return measure::main(&args.test, args.speed, args.json, args.plot.as_deref());
    }
    if let Some(flag) = args.test.given() {
        return Err(crate::bad_input(format!("{flag} needs --measure")));
    }
    let table_4 = checked_laws(&Laws::default())
        .into_iter()
        .filter_map(|(name, law)| partials(&law, args.speed).map(|p| row(name, p)))
        .collect();
    let vtg2 = Laws::default().law(LawKind::VTG2, Role::PV);
    let vtg2_over_speed = (0..=10)
        .filter_map(|i| partials(&vtg2, 3.33 * i as f64).map(|p| row("VTG2", p)))
        .collect();
    let report = Report {
        table_4,
        vtg2_over_speed,
    };
    if let Some(dir) = &args.plot {
        draw(dir, args.speed)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    outln!(
        "Eq. (26) at v_e = {} m/s: g_v^2 - 2 g_v g_dv - 2 (1 - k) g_x >= 0 and 0 <= k <= 1",
        args.speed
    );
    outln!(
        "{:<26} {:>9} {:>9} {:>9} {:>9} {:>6} {:>10}  stable",
        "law",
        "gap (m)",
        "g_v",
        "g_x",
        "g_dv",
        "k",
        "Eq. 26"
    );
    let print = |r: &Row| {
        let p = &r.partials;
        outln!(
            "{:<26} {:>9.3} {:>9.5} {:>9.5} {:>9.5} {:>6.3} {:>10.5}  {}",
            r.law,
            p.gap,
            p.g_v,
            p.g_gap,
            p.g_dv,
            p.k,
            r.criterion,
            if r.string_stable { "yes" } else { "no" }
        )
    };
    report.table_4.iter().for_each(print);
    outln!("\nVTG2 over the speed range (Fig. 6):");
    outln!("{:>8} {:>10}  stable", "v (m/s)", "Eq. 26");
    for r in &report.vtg2_over_speed {
        outln!(
            "{:>8.2} {:>10.5}  {}",
            r.partials.speed,
            r.criterion,
            if r.string_stable { "yes" } else { "no" }
        );
    }
    Ok(())
}
