//! CAV classes: heterogeneous automation. Each class takes a share of the
//! CAVs and may give them its own actuator lag and its own values of any
//! CAV law's parameters, over the scenario's law tables.
//!
//! ```toml
//! [[classes]]
//! name = "early"      # letters, digits, `-` and `_`
//! share = 0.3         # of the CAVs; the shares sum to 1
//! lag = 0.6           # s; the scenario's `lag` when left out
//! ctg.follower_time_gap = 0.9
//! [[classes]]
//! name = "late"
//! share = 0.7
//! ```
//!
//! Which CAV is in which class is a pure function of the seed and the ids
//! (docs/model.md section 10.8), so every mode builds the same roster.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::keys;
use crate::laws::{LawKind, Laws};
use crate::random::uniform_hash;
use crate::scenario::Scenario;

/// The first word of every class draw, keeping them apart from the other
/// draws of the same seed: "class".
pub const CLASS_STREAM: u64 = 0x0063_6C61_7373;

/// The longest class name.
pub const MAX_NAME: usize = 64;

/// One class of CAVs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CavClass {
    /// Its name, as the roster records it.
    pub name: String,
    /// Its share of the CAVs, in (0, 1].
    pub share: f64,
    /// Its actuator lag time constant (s); the scenario's `lag` when `None`.
    #[serde(default)]
    pub lag: Option<f64>,
    /// Law keys (`ctg.follower_time_gap`) and the values it gives them.
    #[serde(default)]
    pub laws: BTreeMap<String, f64>,
}

impl CavClass {
    /// The class's law parameters: `base` (the scenario's law tables) with
    /// its own values over them.
    pub fn laws(&self, base: Laws) -> Laws {
        let mut scratch = Scenario {
            laws: base,
            ..Scenario::default()
        };
        for (name, &value) in &self.laws {
            if let Some(key) = keys::find(name) {
                // Checked when the scenario was validated; a number always reads.
                let _ = key.read(&mut scratch, &toml::Value::Float(value));
            }
        }
        scratch.laws
    }

    /// The class's lag given the scenario's.
    pub fn lag(&self, scenario_lag: f64) -> f64 {
        self.lag.unwrap_or(scenario_lag)
    }
}

/// The CAV laws, whose tables a class may set (not the human drivers' IDM).
fn cav_laws() -> impl Iterator<Item = LawKind> {
    LawKind::ALL
        .into_iter()
        .filter(|kind| *kind != LawKind::IDM)
}

fn cav_tables() -> String {
    cav_laws()
        .map(LawKind::table)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Reads the `classes` key: an array of tables (`[[classes]]`).
pub(crate) fn read(value: &toml::Value) -> Result<Vec<CavClass>, String> {
    let expected = "an array of classes, each a table: `[[classes]]` with name, share, lag \
                    and CAV law tables";
    let toml::Value::Array(items) = value else {
        return Err(expected.into());
    };
    items
        .iter()
        .enumerate()
        .map(|(index, item)| {
            let toml::Value::Table(table) = item else {
                return Err(expected.into());
            };
            read_class(index, table)
        })
        .collect()
}

fn read_class(index: usize, table: &toml::Table) -> Result<CavClass, String> {
    let label = match table.get("name").and_then(toml::Value::as_str) {
        Some(name) => format!("class `{name}`"),
        None => format!("class {}", index + 1),
    };
    let number = |key: &str, value: &toml::Value| match value {
        toml::Value::Float(x) => Ok(*x),
        toml::Value::Integer(i) => Ok(*i as f64),
        _ => Err(format!("{label}: `{key}` must be a number")),
    };
    let mut class = CavClass {
        name: String::new(),
        share: f64::NAN,
        lag: None,
        laws: BTreeMap::new(),
    };
    for (key, value) in table {
        match key.as_str() {
            "name" => {
                class.name = value
                    .as_str()
                    .ok_or_else(|| format!("{label}: `name` must be a string"))?
                    .to_string()
            }
            "share" => class.share = number(key, value)?,
            "lag" => class.lag = Some(number(key, value)?),
            law if LawKind::ALL.iter().any(|kind| kind.table() == law) => {
                if law == LawKind::IDM.table() {
                    return Err(format!(
                        "{label}: `idm` is the human drivers' law; a CAV class may set {}",
                        cav_tables()
                    ));
                }
                let toml::Value::Table(parameters) = value else {
                    return Err(format!("{label}: `{law}` must be a table of parameters"));
                };
                for (parameter, value) in parameters {
                    let name = format!("{law}.{parameter}");
                    if keys::find(&name).is_none() {
                        return Err(format!(
                            "{label}: unknown parameter `{name}`; {law} has {}",
                            keys::names(|k| k.table() == law)
                        ));
                    }
                    class.laws.insert(name.clone(), number(&name, value)?);
                }
            }
            other => {
                return Err(format!(
                    "{label}: unknown entry `{other}`; expected name, share, lag or a CAV \
                     law's table ({})",
                    cav_tables()
                ))
            }
        }
    }
    if class.name.is_empty() {
        return Err(format!("{label}: a `name` is required"));
    }
    if class.share.is_nan() {
        return Err(format!("{label}: a `share` is required"));
    }
    Ok(class)
}

/// The classes as `read` reads them back: an inline TOML array.
pub(crate) fn show(classes: &[CavClass]) -> String {
    let items = classes
        .iter()
        .map(|class| {
            let mut table = toml::Table::new();
            table.insert("name".into(), class.name.clone().into());
            table.insert("share".into(), class.share.into());
            if let Some(lag) = class.lag {
                table.insert("lag".into(), lag.into());
            }
            for (name, &value) in &class.laws {
                // A key without a law (only from a damaged file) shows as it
                // is, for the error that names it.
                let Some((law, parameter)) = name.split_once('.') else {
                    table.insert(name.clone(), value.into());
                    continue;
                };
                let entry = table
                    .entry(law)
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                if let toml::Value::Table(parameters) = entry {
                    parameters.insert(parameter.into(), value.into());
                }
            }
            toml::Value::Table(table)
        })
        .collect();
    toml::Value::Array(items).to_string()
}

/// Checks the classes within the scenario: names, shares that sum to 1,
/// lags, and each value against its law key's range.
pub(crate) fn check(scenario: &Scenario) -> Result<(), String> {
    let classes = &scenario.classes;
    let mut total = 0.0;
    for (index, class) in classes.iter().enumerate() {
        let name = &class.name;
        let label = format!("class `{name}`");
        let safe = name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !safe || name.is_empty() || name.len() > MAX_NAME {
            return Err(format!(
                "{label}: a name of 1 to {MAX_NAME} letters, digits, `-` and `_`"
            ));
        }
        if classes[..index].iter().any(|other| other.name == *name) {
            return Err(format!("{label}: each class name once"));
        }
        if !(class.share > 0.0 && class.share <= 1.0) {
            return Err(format!("{label}: a `share` of the CAVs in (0, 1]"));
        }
        total += class.share;
        if let Some(lag) = class.lag {
            if !(lag.is_finite() && lag >= 0.0) {
                return Err(format!("{label}: a `lag` >= 0 (s; 0 = off)"));
            }
        }
        let scratch = Scenario {
            laws: class.laws(scenario.laws),
            ..Scenario::default()
        };
        for name in class.laws.keys() {
            let key = keys::find(name).filter(|key| cav_laws().any(|k| k.table() == key.table()));
            let key =
                key.ok_or_else(|| format!("{label}: `{name}` is not a CAV law's parameter"))?;
            key.check(&scratch)
                .map_err(|expected| format!("{label}: `{name}` must be {expected}"))?;
        }
    }
    if !classes.is_empty() && (total - 1.0).abs() > 1e-9 {
        return Err(format!("shares that sum to 1 (these sum to {total})"));
    }
    Ok(())
}

/// How many of `cavs` CAVs each class gets: its share of them, rounded by
/// largest remainder (ties to the earlier class), so the counts sum to `cavs`.
pub fn counts(classes: &[CavClass], cavs: u32) -> Vec<u32> {
    let quotas: Vec<f64> = classes.iter().map(|c| c.share * f64::from(cavs)).collect();
    let mut counts: Vec<u32> = quotas.iter().map(|q| q.floor() as u32).collect();
    let mut order: Vec<usize> = (0..classes.len()).collect();
    // Largest fractional part first; the sort is stable, so ties keep class order.
    order.sort_by(|&a, &b| {
        let fraction = |i: usize| quotas[i] - quotas[i].floor();
        fraction(b).total_cmp(&fraction(a))
    });
    let assigned: u32 = counts.iter().sum();
    for &i in order
        .iter()
        .cycle()
        .take(cavs.saturating_sub(assigned) as usize)
    {
        counts[i] += 1;
    }
    counts
}

/// The class of each CAV: `cavs` are the CAVs' ids; the result gives each
/// its class index, in the same order. The CAVs are ordered by a draw of
/// (seed, id) and dealt to the classes in that order, [`counts`] each, so
/// which CAV is in which class is random but reproducible.
pub fn assign(classes: &[CavClass], cavs: &[u32], seed: u64) -> Vec<usize> {
    if classes.is_empty() {
        return Vec::new();
    }
    let mut order: Vec<(f64, usize)> = cavs
        .iter()
        .enumerate()
        .map(|(place, &id)| (uniform_hash(seed, &[CLASS_STREAM, u64::from(id)]), place))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut class_of = vec![0; cavs.len()];
    let mut dealt = order.iter().map(|&(_, place)| place);
    for (class, &count) in counts(classes, cavs.len() as u32).iter().enumerate() {
        for place in dealt.by_ref().take(count as usize) {
            class_of[place] = class;
        }
    }
    class_of
}

#[cfg(test)]
mod tests {
    use super::*;

    fn class(name: &str, share: f64) -> CavClass {
        CavClass {
            name: name.into(),
            share,
            lag: None,
            laws: BTreeMap::new(),
        }
    }

    #[test]
    fn counts_are_shares_by_largest_remainder() {
        // 10 CAVs at 0.25 / 0.25 / 0.5: quotas 2.5, 2.5, 5 -> 3, 2, 5
        // (the tie between the first two goes to the earlier class).
        let classes = [class("a", 0.25), class("b", 0.25), class("c", 0.5)];
        assert_eq!(counts(&classes, 10), vec![3, 2, 5]);
        // 7 CAVs at 1/3 each: quotas 2.333 -> 2, 2, 2 plus one to the first.
        let thirds = [
            class("a", 1.0 / 3.0),
            class("b", 1.0 / 3.0),
            class("c", 1.0 / 3.0),
        ];
        assert_eq!(counts(&thirds, 7), vec![3, 2, 2]);
        assert_eq!(counts(&thirds, 0), vec![0, 0, 0]);
        // 33 CAVs at 0.7 / 0.3: 23.1 and 9.9 -> 23 and 10.
        assert_eq!(
            counts(&[class("a", 0.7), class("b", 0.3)], 33),
            vec![23, 10]
        );
    }

    #[test]
    fn assignment_deals_the_counts_in_a_seeded_order() {
        let classes = [class("a", 0.7), class("b", 0.3)];
        let cavs: Vec<u32> = (10..43).collect();
        let first = assign(&classes, &cavs, 1);
        assert_eq!(first.len(), 33);
        assert_eq!(first.iter().filter(|&&c| c == 1).count(), 10);
        assert_eq!(assign(&classes, &cavs, 1), first);
        assert_ne!(assign(&classes, &cavs, 2), first);
        // The CAV with the smallest draw is in the first class.
        let smallest = (0..cavs.len())
            .min_by(|&a, &b| {
                let draw = |p: usize| uniform_hash(1, &[CLASS_STREAM, u64::from(cavs[p])]);
                draw(a).total_cmp(&draw(b))
            })
            .unwrap();
        assert_eq!(first[smallest], 0);
        assert!(assign(&[], &cavs, 1).is_empty());
    }

    #[test]
    fn a_damaged_class_is_an_error_not_a_panic() {
        // As a recording's scenario could carry it: a law key without a law.
        let mut scenario = Scenario::default();
        let mut damaged = class("a", 1.0);
        damaged.laws.insert("gap_gain".into(), 0.2);
        scenario.classes = vec![damaged];
        let message = scenario.validate().unwrap_err().to_string();
        assert!(
            message.contains("class `a`: `gap_gain` is not a CAV law's parameter"),
            "{message}"
        );
    }

    #[test]
    fn classes_read_back_what_they_show() {
        let text = "[{ name = \"slow\", share = 0.25, lag = 0.5, ctg = { follower_time_gap = 0.9, \
                    gap_gain = 0.2 } }, { name = \"fast\", share = 0.75 }]";
        let value: toml::Table = format!("v = {text}").parse().unwrap();
        let classes = read(&value["v"]).unwrap();
        assert_eq!(classes[0].lag, Some(0.5));
        assert_eq!(classes[0].laws["ctg.follower_time_gap"], 0.9);
        assert_eq!(classes[1].lag, None);
        let again: toml::Table = format!("v = {}", show(&classes)).parse().unwrap();
        assert_eq!(read(&again["v"]).unwrap(), classes);
        let laws = classes[0].laws(Laws::default());
        assert_eq!(
            (
                laws.ctg.follower_time_gap,
                laws.ctg.gap_gain,
                laws.ctg.leader_time_gap
            ),
            (0.9, 0.2, 1.1)
        );
        assert_eq!(classes[0].lag(0.3), 0.5);
        assert_eq!(classes[1].lag(0.3), 0.3);
    }
}
