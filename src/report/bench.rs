//! The benchmark figures the report reads (Fig. 6): the JSON that `safeturn bench decision`
//! and `safeturn bench updater` are to write with `--json FILE` (docs/report.md, "Bench
//! JSON"). Fields beyond these are ignored, so a bench may add more.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// `safeturn bench decision --json FILE`: one policy call, per policy and number of cars.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionBench {
    /// Must be "decision".
    pub bench: String,
    /// Calls per (policy, number of cars).
    #[serde(default)]
    pub calls: Option<u64>,
    /// Free text: the command line and the machine.
    #[serde(default)]
    pub note: Option<String>,
    pub rows: Vec<DecisionRow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRow {
    pub policy: String,
    pub n_cars: u32,
    pub n_pedestrians: u32,
    /// (car, pedestrian) pairs the decomposition evaluates.
    #[serde(default)]
    pub pairs: Option<u32>,
    /// Mean wall time of one call (µs).
    pub decision_us: f64,
    #[serde(default)]
    pub median_us: Option<f64>,
    #[serde(default)]
    pub p99_us: Option<f64>,
}

/// `safeturn bench updater --json FILE`: one belief update, per updater and number of cars.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdaterBench {
    /// Must be "updater".
    pub bench: String,
    #[serde(default)]
    pub steps: Option<u32>,
    #[serde(default)]
    pub episodes: Option<u32>,
    #[serde(default)]
    pub note: Option<String>,
    pub rows: Vec<UpdaterRow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdaterRow {
    pub updater: String,
    pub n_cars: u32,
    pub n_pedestrians: u32,
    /// Mean wall time of one update (µs).
    pub update_us: f64,
    /// Mean CPU time of one update (µs), when the platform reports it.
    #[serde(default)]
    pub update_cpu_us: Option<f64>,
    /// Mean number of car and pedestrian tracks in the belief.
    #[serde(default)]
    pub tracks_per_step: Option<f64>,
}

/// Reads a bench file of `kind` ("decision" or "updater", read by `flag`).
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, kind: &str, flag: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let not = |e: &dyn std::fmt::Display| {
        Error::Other(format!(
            "{} is not a `safeturn bench {kind}` file (docs/report.md, \"Bench JSON\"): {e}",
            path.display()
        ))
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| not(&e))?;
    match value.get("bench").and_then(|b| b.as_str()) {
        Some(b) if b == kind => {}
        Some(b) => {
            return Err(Error::Other(format!(
                "{}: \"bench\" is \"{b}\"; {flag} reads a \"{kind}\" file",
                path.display()
            )));
        }
        None => return Err(not(&"no \"bench\" field")),
    }
    serde_json::from_value(value).map_err(|e| not(&e))
}

fn check_times(path: &Path, rows: usize, times: impl Iterator<Item = f64>) -> Result<()> {
    if rows == 0 {
        return Err(Error::Other(format!(
            "{}: no rows (\"rows\" is empty)",
            path.display()
        )));
    }
    if let Some((i, t)) = times.enumerate().find(|(_, t)| !t.is_finite() || *t < 0.0) {
        return Err(Error::Other(format!(
            "{}: row {i} has the time {t}; times are non-negative microseconds",
            path.display()
        )));
    }
    Ok(())
}

impl DecisionBench {
    pub fn load(path: &Path) -> Result<Self> {
        let b: Self = read_json(path, "decision", "--bench-decision")?;
        check_times(path, b.rows.len(), b.rows.iter().map(|r| r.decision_us))?;
        Ok(b)
    }
}

impl UpdaterBench {
    pub fn load(path: &Path) -> Result<Self> {
        let b: Self = read_json(path, "updater", "--bench-updater")?;
        check_times(path, b.rows.len(), b.rows.iter().map(|r| r.update_us))?;
        Ok(b)
    }
}
