//! `platoon sweep chart`: any column of a sweep's CSV against a scenario key,
//! a line per value of a second key and a panel per value of a third; rows
//! that share a point combine by a statistic. The figures of a study whose
//! axes are not the paper's (docs/topologies.md) are drawn with it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use platoon_analysis::plot::{self, Chart, Series, GREY, PALETTE};
use platoon_model::strategy::STRATEGIES;
use platoon_model::topology::Topology;

/// The line of the runs without CAVs when lines are strategies.
const HUMANS: &str = "all HV";

use crate::bad_input;

#[derive(clap::Args)]
pub struct Args {
    /// A sweep's results.csv or stability.csv.
    csv: PathBuf,
    /// The x axis: a numeric column, e.g. delay_steps.
    #[arg(long)]
    x: String,
    /// The values drawn: a numeric column, e.g. fuel_g_per_km or mean_ratio.
    #[arg(long)]
    y: String,
    /// A line per value of this column, e.g. strategy.
    #[arg(long)]
    by: Option<String>,
    /// A panel per value of this column, e.g. topology.kind.
    #[arg(long)]
    panel: Option<String>,
    /// Keep only the rows whose COLUMN has VALUE; also COLUMN!=VALUE, and
    /// <, <=, >, >= a number (repeat the flag for more).
    #[arg(long = "where", value_name = "COLUMN=VALUE")]
    filters: Vec<String>,
    /// How rows that fall on one point (same panel, line and x) combine.
    #[arg(long, value_enum, default_value_t = Stat::Mean)]
    stat: Stat,
    /// Multiply x by this, e.g. 0.1 to turn delay_steps into seconds.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    x_scale: f64,
    /// The x axis label (default: the column's name).
    #[arg(long)]
    x_label: Option<String>,
    /// The y axis label (default: the column's name, and the statistic
    /// where a point combines rows).
    #[arg(long)]
    y_label: Option<String>,
    /// Words before each panel's title.
    #[arg(long)]
    title: Option<String>,
    /// Panels per row.
    #[arg(long, default_value_t = 3)]
    columns: usize,
    /// The figure, written as OUT.png and OUT.svg.
    #[arg(long)]
    out: PathBuf,
}

/// How the rows on one point combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Stat {
    Mean,
    Min,
    Max,
}

impl Stat {
    fn combine(self, values: &[f64]) -> f64 {
        match self {
            Stat::Mean => values.iter().sum::<f64>() / values.len() as f64,
            Stat::Min => values.iter().copied().fold(f64::INFINITY, f64::min),
            Stat::Max => values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Stat::Mean => "mean",
            Stat::Min => "min",
            Stat::Max => "max",
        }
    }
}

/// A column's values in the order a reader expects: the ten strategies in
/// the paper's order, topologies as docs/model.md lists them, numbers by
/// size, other text alphabetically.
fn ordered<'a>(column: &str, values: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut values: Vec<String> = values.map(str::to_string).collect();
    values.sort();
    values.dedup();
    if column == "strategy" {
        // The humans last, as in the paper's figures.
        values.sort_by_key(|v| {
            STRATEGIES
                .iter()
                .position(|s| s == v)
                .unwrap_or(STRATEGIES.len())
        });
    } else if column == "topology.kind" {
        values.sort_by_key(|v| Topology::ALL.iter().position(|t| t.name() == v));
    } else if values.iter().all(|v| v.parse::<f64>().is_ok()) {
        values.sort_by(|a, b| {
            a.parse::<f64>()
                .unwrap_or(0.0)
                .total_cmp(&b.parse().unwrap_or(0.0))
        });
    }
    values
}

/// Whether a cell holds `wanted`: the same text, or the same number.
fn matches(cell: &str, wanted: &str) -> bool {
    cell == wanted
        || matches!((cell.parse::<f64>(), wanted.parse::<f64>()), (Ok(a), Ok(b)) if a == b)
}

/// How a `--where` condition compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Op {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

/// A `--where` condition on one column.
#[derive(Debug, Clone, PartialEq)]
struct Filter {
    column: String,
    op: Op,
    value: String,
}

impl Filter {
    fn parse(text: &str) -> Result<Filter, String> {
        let invalid = || {
            format!(
                "--where {text} is invalid: expected COLUMN=VALUE, COLUMN!=VALUE, or COLUMN \
                 compared with <, <=, >, >= to a number"
            )
        };
        let at = text.find(['=', '!', '<', '>']).ok_or_else(invalid)?;
        let (column, rest) = text.split_at(at);
        let operators = [
            ("!=", Op::Ne),
            ("<=", Op::Le),
            (">=", Op::Ge),
            ("=", Op::Eq),
            ("<", Op::Lt),
            (">", Op::Gt),
        ];
        let (op, value) = operators
            .iter()
            .find_map(|(sign, op)| rest.strip_prefix(sign).map(|value| (*op, value.trim())))
            .ok_or_else(invalid)?;
        let ordered = !matches!(op, Op::Eq | Op::Ne);
        if column.trim().is_empty() || (ordered && value.parse::<f64>().is_err()) {
            return Err(invalid());
        }
        Ok(Filter {
            column: column.trim().to_string(),
            op,
            value: value.to_string(),
        })
    }

    /// Whether a row whose column holds `cell` is kept; an order compares
    /// numbers, and a cell that is not one is left out.
    fn keeps(&self, cell: &str) -> bool {
        let number = || cell.parse::<f64>().ok();
        let bound = self.value.parse::<f64>().unwrap_or(f64::NAN);
        match self.op {
            Op::Eq => matches(cell, &self.value),
            Op::Ne => !matches(cell, &self.value),
            Op::Lt => number().is_some_and(|v| v < bound),
            Op::Le => number().is_some_and(|v| v <= bound),
            Op::Gt => number().is_some_and(|v| v > bound),
            Op::Ge => number().is_some_and(|v| v >= bound),
        }
    }
}

/// The columns a chart reads, by their place in the header.
struct Columns<'a> {
    header: Vec<&'a str>,
    x: usize,
    y: usize,
    by: Option<usize>,
    panel: Option<usize>,
    penetration: Option<usize>,
}

/// The kept rows as points: panel -> line -> x (by its bits, so points
/// group exactly) -> the values on it; and each x's value.
#[derive(Default)]
struct Points {
    panels: BTreeMap<String, BTreeMap<String, BTreeMap<u64, Vec<f64>>>>,
    x_values: BTreeMap<u64, f64>,
}

impl Points {
    /// The most rows that fall on one point.
    fn most(&self) -> usize {
        self.panels
            .values()
            .flat_map(|lines| lines.values())
            .flat_map(|line| line.values())
            .map(Vec::len)
            .max()
            .unwrap_or(1)
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if !(args.x_scale.is_finite() && args.x_scale != 0.0) {
        return Err(bad_input(format!(
            "--x-scale {} is invalid: expected a finite factor other than 0",
            args.x_scale
        )));
    }
    let (job, records) = super::read_results(&args.csv)?;
    let file = args.csv.display().to_string();
    let header = job.header();
    let column = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            bad_input(format!(
                "{file} has no column `{name}`: its columns are {}",
                header.join(", ")
            ))
        })
    };
    let columns = Columns {
        x: column(&args.x)?,
        y: column(&args.y)?,
        by: args.by.as_deref().map(column).transpose()?,
        panel: args.panel.as_deref().map(column).transpose()?,
        penetration: header.iter().position(|h| *h == "penetration"),
        header: header.clone(),
    };
    let filters = args
        .filters
        .iter()
        .map(|f| {
            let filter = Filter::parse(f).map_err(bad_input)?;
            Ok((column(&filter.column)?, filter))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let kept: Vec<&csv::StringRecord> = records
        .iter()
        .filter(|r| filters.iter().all(|(c, filter)| filter.keeps(&r[*c])))
        .collect();
    if kept.is_empty() {
        return Err(bad_input(format!(
            "no row of {file} has {}",
            if args.filters.is_empty() {
                "any value (the file is empty)".to_string()
            } else {
                args.filters.join(" and ")
            }
        )));
    }
    let points = gather(&args, &columns, &kept, &file)?;
    let most = points.most();
    let (charts, lines) = charts(&args, &points, most);
    draw(&args.out, &charts, args.columns)?;
    eprintln!(
        "figure: {}.png (and .svg): {} rows, {} panels, {lines} lines{}",
        args.out.display(),
        kept.len(),
        charts.len(),
        match most {
            1 => String::new(),
            _ => format!(", each point the {} of up to {most} rows", args.stat.name()),
        }
    );
    Ok(())
}

/// The points of the `kept` rows of `file`; a row without x or y is left
/// out.
fn gather(
    args: &Args,
    columns: &Columns,
    kept: &[&csv::StringRecord],
    file: &str,
) -> anyhow::Result<Points> {
    let header = &columns.header;
    let number = |r: &csv::StringRecord, c: usize| -> anyhow::Result<Option<f64>> {
        match &r[c] {
            "" => Ok(None),
            cell => cell.parse::<f64>().map(Some).map_err(|_| {
                bad_input(format!(
                    "column `{}` of {file} must be numeric to be drawn: it holds `{cell}`",
                    header[c]
                ))
            }),
        }
    };
    let mut points = Points::default();
    for r in kept {
        let (Some(xv), Some(yv)) = (number(r, columns.x)?, number(r, columns.y)?) else {
            continue;
        };
        let xv = xv * args.x_scale;
        points.x_values.insert(xv.to_bits(), xv);
        let text = |c: Option<usize>| c.map_or(String::new(), |c| r[c].to_string());
        // A run without CAVs has no strategy: its line is the humans', as
        // in the paper's figures.
        let line = match columns.by {
            Some(c)
                if header[c] == "strategy"
                    && columns
                        .penetration
                        .is_some_and(|p| r[p].parse::<f64>() == Ok(0.0)) =>
            {
                HUMANS.to_string()
            }
            _ => text(columns.by),
        };
        points
            .panels
            .entry(text(columns.panel))
            .or_default()
            .entry(line)
            .or_default()
            .entry(xv.to_bits())
            .or_default()
            .push(yv);
    }
    if points.panels.is_empty() {
        return Err(bad_input(format!(
            "no kept row of {file} has a value in `{}`",
            args.y
        )));
    }
    Ok(points)
}

/// A chart per panel, a line per value of `--by` (with its colour); and how
/// many lines there are. `most` rows at most fall on one point.
fn charts(args: &Args, points: &Points, most: usize) -> (Vec<Chart>, usize) {
    let y_label = args.y_label.clone().unwrap_or_else(|| match most {
        1 => args.y.clone(),
        _ => format!("{} ({} of up to {most} rows)", args.y, args.stat.name()),
    });
    let x_label = args.x_label.clone().unwrap_or_else(|| match args.x_scale {
        1.0 => args.x.clone(),
        scale => format!("{} x {scale}", args.x),
    });
    let panels = ordered(
        args.panel.as_deref().unwrap_or(""),
        points.panels.keys().map(String::as_str),
    );
    let line_names = ordered(
        args.by.as_deref().unwrap_or(""),
        points
            .panels
            .values()
            .flat_map(|lines| lines.keys())
            .map(String::as_str),
    );
    let series = |lines: &BTreeMap<String, BTreeMap<u64, Vec<f64>>>| -> Vec<Series> {
        line_names
            .iter()
            .enumerate()
            .filter_map(|(i, line)| {
                let values = lines.get(line)?;
                let mut drawn: Vec<(f64, f64)> = values
                    .iter()
                    .map(|(bits, ys)| (points.x_values[bits], args.stat.combine(ys)))
                    .collect();
                drawn.sort_by(|a, b| a.0.total_cmp(&b.0));
                let color = match args.by.as_deref() {
                    _ if line == HUMANS => GREY,
                    Some("strategy") => {
                        PALETTE[STRATEGIES.iter().position(|s| s == line).unwrap_or(i) % 10]
                    }
                    _ => PALETTE[i % PALETTE.len()],
                };
                Some(Series {
                    label: args.by.as_ref().map(|_| line.clone()),
                    color,
                    points: drawn,
                })
            })
            .collect()
    };
    let charts = panels
        .iter()
        .map(|name| Chart {
            title: match (&args.panel, &args.title) {
                (Some(p), Some(t)) => format!("{t}, {p} = {name}"),
                (Some(p), None) => format!("{p} = {name}"),
                (None, Some(t)) => t.clone(),
                (None, None) => args.y.clone(),
            },
            x_label: x_label.clone(),
            y_label: y_label.clone(),
            series: series(&points.panels[name]),
            legend_left: false,
        })
        .collect();
    (charts, line_names.len())
}

fn draw(out: &Path, charts: &[Chart], columns: usize) -> anyhow::Result<()> {
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    for extension in ["png", "svg"] {
        let mut path = out.as_os_str().to_owned();
        path.push(format!(".{extension}"));
        plot::lines(Path::new(&path), charts, columns)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strategies_keep_the_papers_order_and_numbers_their_size() {
        let strategies = ordered(
            "strategy",
            ["VTG1-CS", "BS-CS", "CTG-CTG", "VTG1-CS"].into_iter(),
        );
        assert_eq!(strategies, ["CTG-CTG", "VTG1-CS", "BS-CS"]);
        assert_eq!(
            ordered("loss", ["0.3", "0", "0.1"].into_iter()),
            ["0", "0.1", "0.3"]
        );
        assert_eq!(
            ordered("delay_steps", ["10", "2", "5"].into_iter()),
            ["2", "5", "10"]
        );
        assert_eq!(
            ordered("topology.kind", ["pf", "bd", "paper"].into_iter()),
            ["paper", "pf", "bd"]
        );
        assert_eq!(
            ordered("outcome", ["damps", "amplifies"].into_iter()),
            ["amplifies", "damps"]
        );
    }

    #[test]
    fn cells_match_as_text_or_as_numbers() {
        assert!(matches("0.3", "0.30"));
        assert!(matches("55", "55.0"));
        assert!(matches("bd", "bd"));
        assert!(!matches("bdl", "bd"));
        assert!(!matches("0.1", "0.10001"));
    }

    #[test]
    fn conditions_compare_text_and_numbers() {
        let filter = |text: &str| Filter::parse(text).unwrap();
        assert_eq!(filter("loss = 0.3").op, Op::Eq);
        assert_eq!(filter("loss = 0.3").column, "loss");
        assert!(filter("loss=0.3").keeps("0.30") && !filter("loss=0.3").keeps("0.1"));
        assert!(filter("outcome!=broke_down").keeps("damps"));
        assert!(!filter("outcome!=broke_down").keeps("broke_down"));
        let settled = filter("speed_spread<0.5");
        assert!(settled.keeps("0.49") && !settled.keeps("0.5") && !settled.keeps(""));
        assert!(filter("speed_spread<=0.5").keeps("0.5"));
        assert!(filter("density>55").keeps("95") && !filter("density>55").keeps("55"));
        assert!(filter("density>=55").keeps("55"));
        for bad in ["loss", "=0.3", "loss<abc", "loss!0.3"] {
            assert!(Filter::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn statistics_combine_the_rows_of_a_point() {
        let values = [3.0, 1.0, 2.0, 6.0];
        assert_eq!(Stat::Mean.combine(&values), 3.0);
        assert_eq!(Stat::Min.combine(&values), 1.0);
        assert_eq!(Stat::Max.combine(&values), 6.0);
    }
}
