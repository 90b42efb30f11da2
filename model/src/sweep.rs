//! Grids of scenarios for sweeps: a grid file names fixed values and axes;
//! its rows are the product of the axes, each a full scenario.
//!
//! ```toml
//! [scenario]              # fixed values, any scenario key
//! duration = 3600
//! [[grid]]                # one block of rows: the product of its axes
//! strategy = ["CTG-CTG", "VTG1-CS"]
//! penetration = [0.2, 0.4]
//! density = [15, 55, 95]
//! [[grid]]                # another block, e.g. the pure-HV runs
//! penetration = [0.0]
//! density = [15, 55, 95]
//! ```
//!
//! Axis names are any scenario key (dotted for the other tables:
//! `topology.kind`, `perturbation.at`); fixed values sit in the tables of a
//! launch file.

use crate::keys::KEYS;
use crate::scenario::{Scenario, ScenarioError};

/// One run of a sweep: its scenario and the axis values that made it.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The row's scenario, validated.
    pub scenario: Scenario,
    /// `(key, value)` as written in the grid, in axis order.
    pub axes: Vec<(String, String)>,
}

/// A grid file that is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("grid file is not valid TOML: {0}")]
    /// The file is not TOML.
    Toml(String),
    #[error("`grid` must be an array of [[grid]] blocks of axes")]
    /// `grid` is not an array of tables.
    NotBlocks,
    #[error("grid axis `{0}` is empty: give it at least one value")]
    /// An axis without values.
    EmptyAxis(String),
    #[error("grid axis `{0}` must be an array of values")]
    /// An axis that is not an array.
    NotAnArray(String),
    #[error("the grid file has no [[grid]] block")]
    /// No `[[grid]]` block.
    NoGrid,
    #[error("grid row {row}: {source}")]
    /// A row (1-based) whose scenario is wrong.
    Row {
        /// The row, from 1.
        row: usize,
        /// What is wrong with its scenario.
        source: ScenarioError,
    },
    #[error(transparent)]
    /// The fixed values are wrong.
    Scenario(#[from] ScenarioError),
}

/// The rows of a grid file, validated. `sets` change the fixed values, so
/// they reach every row; an axis of the same key still varies.
pub fn rows(text: &str, sets: &[String]) -> Result<Vec<Row>, GridError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| GridError::Toml(e.message().to_string()))?;
    let blocks = match table.remove("grid") {
        Some(toml::Value::Array(blocks)) if !blocks.is_empty() => blocks,
        Some(_) => return Err(GridError::NotBlocks),
        None => return Err(GridError::NoGrid),
    };
    let mut base = Scenario::from_tables(&table)?;
    for set in sets {
        base.assign(set)?;
    }
    let mut rows = Vec::new();
    for block in blocks {
        let toml::Value::Table(block) = block else {
            return Err(GridError::NotBlocks);
        };
        let mut axes: Vec<(String, Vec<String>)> = Vec::new();
        for (key, values) in flatten(block) {
            let toml::Value::Array(values) = values else {
                return Err(GridError::NotAnArray(key));
            };
            if values.is_empty() {
                return Err(GridError::EmptyAxis(key));
            }
            let texts = values
                .iter()
                .map(|v| match v {
                    toml::Value::String(s) => s.clone(),
                    other => other.to_string(),
                })
                .collect();
            axes.push((key, texts));
        }
        // The product of the axes, the last axis varying fastest.
        let mut combos: Vec<Vec<(String, String)>> = vec![Vec::new()];
        for (key, values) in &axes {
            combos = combos
                .into_iter()
                .flat_map(|combo| {
                    values.iter().map(move |v| {
                        let mut c = combo.clone();
                        c.push((key.clone(), v.clone()));
                        c
                    })
                })
                .collect();
        }
        for combo in combos {
            let mut scenario = base.clone();
            for (key, value) in &combo {
                scenario.set(key, value).map_err(|source| GridError::Row {
                    row: rows.len() + 1,
                    source,
                })?;
            }
            let inline = scenario.validate().and_then(|()| scenario.check_inline());
            inline.map_err(|source| GridError::Row {
                row: rows.len() + 1,
                source,
            })?;
            rows.push(Row {
                scenario,
                axes: combo,
            });
        }
    }
    Ok(rows)
}

/// A block's axes with dotted keys (`ctg.gap_gain = [...]`, a table in
/// TOML) written out as their dotted names, in the block's order.
fn flatten(block: toml::Table) -> Vec<(String, toml::Value)> {
    let mut axes = Vec::new();
    for (key, value) in block {
        match value {
            toml::Value::Table(table) => axes.extend(
                flatten(table)
                    .into_iter()
                    .map(|(inner, value)| (format!("{key}.{inner}"), value)),
            ),
            value => axes.push((key, value)),
        }
    }
    axes
}

/// The scenario columns of a results file, in order: every key of [`KEYS`].
pub fn scenario_columns() -> impl Iterator<Item = &'static str> {
    KEYS.iter().map(|key| key.name)
}

/// A scenario's values for [`scenario_columns`]. Joined, they identify a
/// row of a results file, so a resumed sweep skips the rows it has.
pub fn scenario_values(s: &Scenario) -> Vec<String> {
    KEYS.iter().map(|key| (key.show)(s)).collect()
}

/// A shard `I/N` (1 <= I <= N): rows i with i mod N = I - 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// I, from 1.
    pub index: usize,
    /// N, the number of shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(text: &str) -> Result<Shard, String> {
        let bad = || format!("shard `{text}` is invalid: expected I/N with 1 <= I <= N, e.g. 1/2");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.parse::<usize>().map_err(|_| bad())?,
            n.parse::<usize>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    /// Whether row `row` (0-based) belongs to this shard.
    pub fn contains(&self, row: usize) -> bool {
        row % self.count == self.index - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = "[scenario]\nduration = 60\nwarmup = 30\n\
        [[grid]]\nstrategy = [\"CTG-CTG\", \"BS-BS\"]\npenetration = [0.2, 0.4, 1]\n\
        [[grid]]\npenetration = [0.0]\ndensity = [15, 55]\n";

    #[test]
    fn rows_are_the_product_of_each_blocks_axes() {
        let rows = rows(GRID, &[]).unwrap();
        assert_eq!(rows.len(), 2 * 3 + 2);
        assert_eq!(rows[0].scenario.strategy.to_string(), "CTG-CTG");
        assert_eq!(rows[0].scenario.penetration, 0.2);
        assert_eq!(rows[2].scenario.penetration, 1.0);
        assert_eq!(rows[3].scenario.strategy.to_string(), "BS-BS");
        assert_eq!(rows[7].scenario.density, 55.0);
        assert_eq!(rows[7].scenario.penetration, 0.0);
        assert!(rows.iter().all(|r| r.scenario.duration == 60.0));
        assert_eq!(
            rows[1].axes,
            vec![
                ("strategy".into(), "CTG-CTG".into()),
                ("penetration".into(), "0.4".into())
            ]
        );
        let with_set = super::rows(GRID, &["seed=9".to_string()]).unwrap();
        assert!(with_set.iter().all(|r| r.scenario.seed == 9));
        assert_ne!(
            scenario_values(&rows[0].scenario),
            scenario_values(&rows[1].scenario)
        );
        let columns: Vec<_> = scenario_columns().collect();
        let vehicles = columns.iter().position(|&c| c == "vehicles").unwrap();
        assert_eq!(scenario_values(&rows[7].scenario)[vehicles], "55");
        // Fixed values may sit in any table of a launch file, axes name any key.
        let perturbed = super::rows(
            "[perturbation]\nduration = 2\n[[grid]]\n\"perturbation.at\" = [5, 10]\n",
            &[],
        )
        .unwrap();
        assert_eq!(perturbed.len(), 2);
        assert_eq!(perturbed[1].scenario.perturbation.at, 10.0);
        assert_eq!(perturbed[1].scenario.perturbation.duration, 2.0);
    }

    #[test]
    fn bad_grids_name_what_is_wrong() {
        assert_eq!(
            rows("[[grid]]\ndensity = []\n", &[]).unwrap_err(),
            GridError::EmptyAxis("density".into())
        );
        assert_eq!(
            rows("[[grid]]\ndensity = 5\n", &[]).unwrap_err(),
            GridError::NotAnArray("density".into())
        );
        assert_eq!(rows("[scenario]\n", &[]).unwrap_err(), GridError::NoGrid);
        assert_eq!(
            rows("[axes]\n[[grid]]\nseed=[1]\n", &[]).unwrap_err(),
            GridError::Scenario(ScenarioError::UnknownTable("axes".into()))
        );
        assert_eq!(rows("grid = 3\n", &[]).unwrap_err(), GridError::NotBlocks);
        assert!(matches!(
            rows("[[grid]]\ndensty = [5]\n", &[]).unwrap_err(),
            GridError::Row { row: 1, source: ScenarioError::UnknownKey(k) } if k == "densty"
        ));
        assert!(matches!(
            rows("[[grid]]\npenetration = [2]\n", &[]).unwrap_err(),
            GridError::Row { .. }
        ));
    }

    #[test]
    fn shards_split_the_rows() {
        let shard: Shard = "2/3".parse().unwrap();
        assert_eq!(
            (0..9).filter(|&r| shard.contains(r)).collect::<Vec<_>>(),
            vec![1, 4, 7]
        );
        assert!("3/2".parse::<Shard>().is_err());
        assert!("0/2".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
    }
}
