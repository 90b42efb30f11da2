//! Scenarios: the launch file's `[scenario]` and `[topology]` tables, with
//! `--set key=value` overrides, resolved and validated into one value.
//!
//! Unknown keys are errors, never ignored, and every error names the key and
//! what it accepts.

use serde::{Deserialize, Serialize};

use crate::strategy::{Strategy, STRATEGIES};
use crate::topology::Topology;
use crate::VEHICLE_LENGTH;

/// The scenario keys, as the launch file's `[scenario]` table and `--set` name them.
pub const SCENARIO_KEYS: &str = "name, ring_length, density, vehicles, penetration, \
    platoon_size, platoon_intensity, strategy, duration, dt, warmup, seed, lag, delay_steps, loss";

/// Keys of the other tables, set as `table.key`.
pub const TABLE_KEYS: &str =
    "topology.kind, perturbation.vehicle, perturbation.at, perturbation.duration, perturbation.accel";

/// A scenario that is wrong, with the key it concerns.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("unknown scenario key `{0}`; expected one of: {SCENARIO_KEYS} (or {TABLE_KEYS})")]
    UnknownKey(String),
    #[error("unknown table `[{0}]` in the launch file; expected [scenario], [topology] or [perturbation]")]
    UnknownTable(String),
    #[error("`{key}` = {value} is invalid: expected {expected}")]
    BadValue {
        key: String,
        value: String,
        expected: String,
    },
    #[error("malformed --set `{0}`: expected key=value, e.g. --set penetration=0.4")]
    MalformedSet(String),
    #[error("launch file is not valid TOML: {0}")]
    Toml(String),
}

/// One run's configuration (DESIGN.md, scenario keys). All quantities SI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Ring circumference (m).
    pub ring_length: f64,
    /// Vehicles per km; N = round(density * ring_length / 1000).
    pub density: f64,
    /// Number of vehicles; overrides `density` when given.
    pub vehicles: Option<u32>,
    /// CAV share p in [0, 1].
    pub penetration: f64,
    /// Platoon size limit S >= 1.
    pub platoon_size: u32,
    /// Platoon intensity O in [0, 1]; 1 puts all CAVs in one block.
    pub platoon_intensity: f64,
    pub strategy: Strategy,
    /// Simulated time (s), a whole number of steps.
    pub duration: f64,
    /// Step length (s).
    pub dt: f64,
    /// Samples with t > warmup enter fuel and emissions (s).
    pub warmup: f64,
    pub seed: u64,
    pub topology: Topology,
    /// CAV actuator lag time constant (s); 0 turns it off (MODEL.md 10).
    #[serde(default)]
    pub lag: f64,
    /// Age of V2V values in steps (MODEL.md 10).
    #[serde(default)]
    pub delay_steps: u64,
    /// Probability that a V2V message is lost, in [0, 1) (MODEL.md 10).
    #[serde(default)]
    pub loss: f64,
    /// A command override of one vehicle (MODEL.md 10); off while its duration is 0.
    #[serde(default)]
    pub perturbation: Perturbation,
}

/// For `at <= t_k < at + duration`, vehicle `vehicle`'s command is `accel`
/// (before clamping). A duration of 0 means no perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Perturbation {
    pub vehicle: u32,
    /// Start (s).
    pub at: f64,
    /// Length (s).
    pub duration: f64,
    /// The command while it lasts (m/s²).
    pub accel: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "ring".into(),
            ring_length: 1000.0,
            density: 55.0,
            vehicles: None,
            penetration: 0.6,
            platoon_size: 4,
            platoon_intensity: 1.0,
            strategy: Strategy::parse("VTG1-CS").expect("a listed strategy"),
            duration: 3600.0,
            dt: 0.1,
            warmup: 1800.0,
            seed: 1,
            topology: Topology::Paper,
            lag: 0.0,
            delay_steps: 0,
            loss: 0.0,
            perturbation: Perturbation::default(),
        }
    }
}

impl Scenario {
    /// The scenario of a launch file (defaults for what it leaves out).
    pub fn from_launch_file(text: &str) -> Result<Scenario, ScenarioError> {
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ScenarioError::Toml(e.message().to_string()))?;
        let mut scenario = Scenario::default();
        for (name, value) in &table {
            let entries = match (name.as_str(), value.as_table()) {
                ("scenario" | "topology" | "perturbation", Some(entries)) => entries,
                _ => return Err(ScenarioError::UnknownTable(name.clone())),
            };
            for (key, value) in entries {
                let key = if name == "scenario" {
                    key.clone()
                } else {
                    format!("{name}.{key}")
                };
                scenario.apply(&key, value)?;
            }
        }
        Ok(scenario)
    }

    /// Applies one `--set key=value` assignment.
    pub fn assign(&mut self, assignment: &str) -> Result<(), ScenarioError> {
        let (key, value) = assignment
            .split_once('=')
            .filter(|(key, _)| !key.trim().is_empty())
            .ok_or_else(|| ScenarioError::MalformedSet(assignment.to_string()))?;
        self.set(key.trim(), value.trim())
    }

    /// Sets `key` (a scenario key, `scenario.key` or `table.key`) from its
    /// text: a TOML value (`0.4`, `7`, `"x"`) or, failing that, a bare string.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), ScenarioError> {
        let parsed = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        let key = key.strip_prefix("scenario.").unwrap_or(key);
        self.apply(key, &parsed)
    }

    fn apply(&mut self, key: &str, value: &toml::Value) -> Result<(), ScenarioError> {
        match key {
            "name" => self.name = string(key, value)?,
            "ring_length" => self.ring_length = number(key, value)?,
            "density" => self.density = number(key, value)?,
            "vehicles" => self.vehicles = Some(count(key, value)?),
            "penetration" => self.penetration = number(key, value)?,
            "platoon_size" => self.platoon_size = count(key, value)?,
            "platoon_intensity" => self.platoon_intensity = number(key, value)?,
            "strategy" => {
                let name = string(key, value)?;
                self.strategy = Strategy::parse(&name)
                    .ok_or_else(|| bad(key, value, format!("one of {}", STRATEGIES.join(", "))))?;
            }
            "duration" => self.duration = number(key, value)?,
            "dt" => self.dt = number(key, value)?,
            "warmup" => self.warmup = number(key, value)?,
            "seed" => {
                self.seed = value
                    .as_integer()
                    .and_then(|i| u64::try_from(i).ok())
                    .ok_or_else(|| bad(key, value, "a whole number >= 0"))?
            }
            "topology.kind" => {
                let name = string(key, value)?;
                self.topology = Topology::parse(&name)
                    .ok_or_else(|| bad(key, value, "one of paper, pf, plf, bd, bdl"))?;
            }
            "lag" => self.lag = number(key, value)?,
            "delay_steps" => self.delay_steps = count(key, value)? as u64,
            "loss" => self.loss = number(key, value)?,
            "perturbation.vehicle" => self.perturbation.vehicle = count(key, value)?,
            "perturbation.at" => self.perturbation.at = number(key, value)?,
            "perturbation.duration" => self.perturbation.duration = number(key, value)?,
            "perturbation.accel" => self.perturbation.accel = number(key, value)?,
            _ => return Err(ScenarioError::UnknownKey(key.to_string())),
        }
        Ok(())
    }

    /// Checks every key's range (MODEL.md sections 1-3).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let check = |ok: bool, key: &str, value: f64, expected: &str| {
            if ok {
                Ok(())
            } else {
                Err(ScenarioError::BadValue {
                    key: key.into(),
                    value: value.to_string(),
                    expected: expected.into(),
                })
            }
        };
        let finite_positive = |x: f64| x.is_finite() && x > 0.0;
        check(
            finite_positive(self.ring_length),
            "ring_length",
            self.ring_length,
            "a length > 0 (m)",
        )?;
        check(
            finite_positive(self.density),
            "density",
            self.density,
            "a density > 0 (veh/km)",
        )?;
        check(
            (0.0..=1.0).contains(&self.penetration),
            "penetration",
            self.penetration,
            "a share in [0, 1]",
        )?;
        check(
            (0.0..=1.0).contains(&self.platoon_intensity),
            "platoon_intensity",
            self.platoon_intensity,
            "an intensity in [0, 1]",
        )?;
        check(
            self.platoon_size >= 1,
            "platoon_size",
            self.platoon_size as f64,
            "a size >= 1",
        )?;
        check(finite_positive(self.dt), "dt", self.dt, "a step > 0 (s)")?;
        check(
            finite_positive(self.duration),
            "duration",
            self.duration,
            "a duration > 0 (s)",
        )?;
        let steps = (self.duration / self.dt).round();
        check(
            (steps * self.dt - self.duration).abs() <= 1e-9 && steps >= 1.0,
            "duration",
            self.duration,
            &format!("a whole number of steps of dt = {} s", self.dt),
        )?;
        check(
            self.warmup.is_finite() && self.warmup >= 0.0 && self.warmup < self.duration,
            "warmup",
            self.warmup,
            &format!("a time in [0, duration = {}) (s)", self.duration),
        )?;
        let n = self.vehicle_count();
        let key = if self.vehicles.is_some() {
            "vehicles"
        } else {
            "density"
        };
        let value = if self.vehicles.is_some() {
            n as f64
        } else {
            self.density
        };
        check(n >= 2, key, value, "at least 2 vehicles on the ring")?;
        check(
            n as f64 * VEHICLE_LENGTH <= self.ring_length,
            key,
            value,
            &format!(
                "at most {} vehicles of 5 m on a {} m ring",
                (self.ring_length / VEHICLE_LENGTH).floor(),
                self.ring_length
            ),
        )?;
        check(
            self.lag.is_finite() && self.lag >= 0.0,
            "lag",
            self.lag,
            "a time constant >= 0 (s; 0 = off)",
        )?;
        check(
            (0.0..1.0).contains(&self.loss),
            "loss",
            self.loss,
            "a probability in [0, 1)",
        )?;
        let p = &self.perturbation;
        check(
            p.at.is_finite() && p.at >= 0.0,
            "perturbation.at",
            p.at,
            "a time >= 0 (s)",
        )?;
        check(
            p.duration.is_finite() && p.duration >= 0.0,
            "perturbation.duration",
            p.duration,
            "a duration >= 0 (s; 0 = off)",
        )?;
        check(
            p.accel.is_finite(),
            "perturbation.accel",
            p.accel,
            "an acceleration (m/s²)",
        )?;
        check(
            p.duration == 0.0 || p.vehicle < n,
            "perturbation.vehicle",
            p.vehicle as f64,
            &format!("a vehicle id below N = {n}"),
        )?;
        Ok(())
    }

    /// N: `vehicles`, or `round(density * ring_length / 1000)`.
    pub fn vehicle_count(&self) -> u32 {
        self.vehicles.unwrap_or_else(|| {
            (self.density * self.ring_length / 1000.0)
                .round()
                .min(u32::MAX as f64) as u32
        })
    }

    /// K, the number of steps.
    pub fn steps(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    /// `t_k = k dt`, computed so rather than summed.
    pub fn time(&self, step: u64) -> f64 {
        step as f64 * self.dt
    }

    /// The resolved scenario as a launch file (what a recording carries).
    pub fn to_launch_file(&self) -> String {
        let mut scenario = toml::Table::new();
        scenario.insert("name".into(), self.name.clone().into());
        scenario.insert("ring_length".into(), self.ring_length.into());
        scenario.insert("density".into(), self.density.into());
        if let Some(n) = self.vehicles {
            scenario.insert("vehicles".into(), i64::from(n).into());
        }
        scenario.insert("penetration".into(), self.penetration.into());
        scenario.insert("platoon_size".into(), i64::from(self.platoon_size).into());
        scenario.insert("platoon_intensity".into(), self.platoon_intensity.into());
        scenario.insert("strategy".into(), self.strategy.to_string().into());
        scenario.insert("duration".into(), self.duration.into());
        scenario.insert("dt".into(), self.dt.into());
        scenario.insert("warmup".into(), self.warmup.into());
        // TOML integers are i64; seeds above i64::MAX keep their bits.
        scenario.insert("seed".into(), (self.seed as i64).into());
        let mut topology = toml::Table::new();
        topology.insert("kind".into(), self.topology.name().into());
        if self.lag > 0.0 {
            scenario.insert("lag".into(), self.lag.into());
        }
        if self.delay_steps > 0 {
            scenario.insert("delay_steps".into(), (self.delay_steps as i64).into());
        }
        if self.loss > 0.0 {
            scenario.insert("loss".into(), self.loss.into());
        }
        let mut file = toml::Table::new();
        file.insert("scenario".into(), scenario.into());
        file.insert("topology".into(), topology.into());
        if self.perturbation != Perturbation::default() {
            let p = &self.perturbation;
            let mut perturbation = toml::Table::new();
            perturbation.insert("vehicle".into(), i64::from(p.vehicle).into());
            perturbation.insert("at".into(), p.at.into());
            perturbation.insert("duration".into(), p.duration.into());
            perturbation.insert("accel".into(), p.accel.into());
            file.insert("perturbation".into(), perturbation.into());
        }
        file.to_string()
    }
}

fn bad(key: &str, value: &toml::Value, expected: impl Into<String>) -> ScenarioError {
    ScenarioError::BadValue {
        key: key.into(),
        value: value.to_string(),
        expected: expected.into(),
    }
}

fn number(key: &str, value: &toml::Value) -> Result<f64, ScenarioError> {
    match value {
        toml::Value::Float(x) => Ok(*x),
        toml::Value::Integer(i) => Ok(*i as f64),
        _ => Err(bad(key, value, "a number")),
    }
}

fn count(key: &str, value: &toml::Value) -> Result<u32, ScenarioError> {
    value
        .as_integer()
        .and_then(|i| u32::try_from(i).ok())
        .ok_or_else(|| bad(key, value, "a whole number >= 0"))
}

fn string(key: &str, value: &toml::Value) -> Result<String, ScenarioError> {
    value
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| bad(key, value, "a string"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(sets: &[&str]) -> Result<Scenario, ScenarioError> {
        let mut scenario = Scenario::default();
        for set in sets {
            scenario.assign(set)?;
        }
        scenario.validate()?;
        Ok(scenario)
    }

    fn rejected_key(sets: &[&str]) -> String {
        match with(sets).unwrap_err() {
            ScenarioError::BadValue { key, .. } => key,
            other => panic!("expected a bad value, got {other}"),
        }
    }

    #[test]
    fn launch_file_and_sets_resolve_into_one_scenario() {
        let mut s = Scenario::from_launch_file(
            "[scenario]\nname = \"t\"\ndensity = 30\npenetration = 0.2\nstrategy = \"BS-CS\"\n\
             [topology]\nkind = \"bd\"\n",
        )
        .unwrap();
        assert_eq!(s.density, 30.0);
        assert_eq!(s.vehicle_count(), 30);
        assert_eq!(s.strategy.to_string(), "BS-CS");
        assert_eq!(s.topology, Topology::Bd);
        s.assign("penetration=0.4").unwrap();
        s.assign("strategy=CTG-CS").unwrap();
        s.assign("topology.kind=pf").unwrap();
        s.assign("scenario.vehicles=12").unwrap();
        s.assign("lag=0.3").unwrap();
        s.assign("delay_steps=3").unwrap();
        s.assign("loss=0.1").unwrap();
        s.assign("perturbation.vehicle=3").unwrap();
        s.assign("perturbation.duration=2").unwrap();
        s.assign("perturbation.accel=-3").unwrap();
        assert_eq!((s.penetration, s.vehicle_count()), (0.4, 12));
        assert_eq!(s.topology, Topology::Pf);
        // The resolved file reads back as the same scenario.
        assert_eq!(Scenario::from_launch_file(&s.to_launch_file()).unwrap(), s);
    }

    #[test]
    fn vehicle_count_rounds_half_away_from_zero_and_steps_are_exact() {
        let s = with(&["density=2.5", "ring_length=1000"]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.vehicle_count(), 3);
        assert_eq!(Scenario::default().steps(), 36_000);
        assert_eq!(Scenario::default().time(36_000), 3600.0);
        assert_eq!(Scenario::default().time(3), 3.0 * 0.1);
    }

    #[test]
    fn unknown_keys_and_tables_are_errors() {
        assert_eq!(
            with(&["penetraton=0.4"]).unwrap_err(),
            ScenarioError::UnknownKey("penetraton".into())
        );
        assert_eq!(
            with(&["topology.knd=pf"]).unwrap_err(),
            ScenarioError::UnknownKey("topology.knd".into())
        );
        assert_eq!(
            Scenario::from_launch_file("[scenery]\nx = 1\n").unwrap_err(),
            ScenarioError::UnknownTable("scenery".into())
        );
        assert!(matches!(
            Scenario::from_launch_file("[scenario]\nfoo = 1\n").unwrap_err(),
            ScenarioError::UnknownKey(k) if k == "foo"
        ));
        assert!(matches!(
            Scenario::from_launch_file("[scenario\n").unwrap_err(),
            ScenarioError::Toml(_)
        ));
        assert_eq!(
            with(&["penetration"]).unwrap_err(),
            ScenarioError::MalformedSet("penetration".into())
        );
        assert_eq!(
            with(&["=3"]).unwrap_err(),
            ScenarioError::MalformedSet("=3".into())
        );
    }

    #[test]
    fn every_range_is_checked() {
        assert_eq!(rejected_key(&["strategy=CS-CS"]), "strategy");
        assert_eq!(rejected_key(&["topology.kind=mesh"]), "topology.kind");
        assert_eq!(rejected_key(&["penetration=1.5"]), "penetration");
        assert_eq!(rejected_key(&["penetration=-0.1"]), "penetration");
        assert_eq!(rejected_key(&["platoon_intensity=2"]), "platoon_intensity");
        assert_eq!(rejected_key(&["platoon_size=0"]), "platoon_size");
        assert_eq!(rejected_key(&["platoon_size=-2"]), "platoon_size");
        assert_eq!(rejected_key(&["vehicles=1"]), "vehicles");
        assert_eq!(rejected_key(&["density=1"]), "density"); // N = 1
        assert_eq!(rejected_key(&["density=250"]), "density"); // 250 x 5 m > 1000 m
        assert_eq!(rejected_key(&["dt=0"]), "dt");
        assert_eq!(rejected_key(&["dt=-0.1"]), "dt");
        assert_eq!(rejected_key(&["duration=10.05"]), "duration");
        assert_eq!(rejected_key(&["warmup=3600"]), "warmup");
        assert_eq!(rejected_key(&["warmup=-1"]), "warmup");
        assert_eq!(rejected_key(&["ring_length=0"]), "ring_length");
        assert_eq!(rejected_key(&["dt=fast"]), "dt");
        assert_eq!(rejected_key(&["seed=-3"]), "seed");
        assert_eq!(rejected_key(&["lag=-0.3"]), "lag");
        assert_eq!(rejected_key(&["loss=1"]), "loss");
        assert_eq!(rejected_key(&["delay_steps=-1"]), "delay_steps");
        assert_eq!(
            rejected_key(&["perturbation.duration=-1"]),
            "perturbation.duration"
        );
        assert_eq!(
            rejected_key(&["perturbation.vehicle=55", "perturbation.duration=1"]),
            "perturbation.vehicle"
        );
        // A duration within 1e-9 of whole steps is fine: 0.3 / 0.1 is 2.9999...
        assert!(with(&["duration=0.3", "warmup=0"]).is_ok());
    }

    #[test]
    fn errors_name_the_key_and_what_it_accepts() {
        let message = with(&["penetration=1.5"]).unwrap_err().to_string();
        assert_eq!(
            message,
            "`penetration` = 1.5 is invalid: expected a share in [0, 1]"
        );
        let message = with(&["strategy=XX"]).unwrap_err().to_string();
        assert!(
            message.contains("`strategy` = \"XX\"") && message.contains("VTG1-CS"),
            "{message}"
        );
    }
}
