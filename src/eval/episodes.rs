//! The episodes file (`FILE.episodes.jsonl` beside an evaluation's `FILE.json`): one JSON line
//! per episode, in the same format for the mirror and SUMO (whose batch also resumes from it).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::belief::UpdaterKind;
use crate::scene::Outcome;

use super::{EpisodeResult, EvalRecord};

/// How an episode ended, including a worker that died twice on it.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum BatchOutcome {
    Goal,
    Collision,
    Timeout,
    Failed,
}

impl From<Outcome> for BatchOutcome {
    fn from(o: Outcome) -> Self {
        match o {
            Outcome::Goal => BatchOutcome::Goal,
            Outcome::Collision => BatchOutcome::Collision,
            Outcome::Timeout | Outcome::Running => BatchOutcome::Timeout,
        }
    }
}

/// One line of the episodes file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeRecord {
    pub scenario: String,
    pub policy: String,
    #[serde(default = "default_updater")]
    pub updater: String,
    pub world: String,
    pub seed: u64,
    pub episode: u64,
    pub outcome: BatchOutcome,
    pub steps: u32,
    pub attempts: u32,
    pub disagreements: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision: Option<String>,
}

impl EpisodeRecord {
    /// The line of a mirror episode (one attempt, no SUMO report).
    pub fn mirror(record: &EvalRecord, r: &EpisodeResult) -> Self {
        EpisodeRecord {
            scenario: record.scenario.clone(),
            policy: record.policy.clone(),
            updater: record.updater.clone(),
            world: record.world.clone(),
            seed: record.seed,
            episode: r.episode,
            outcome: r.outcome.into(),
            steps: r.steps,
            attempts: 1,
            disagreements: 0,
            error: None,
            collision: None,
        }
    }
}

fn default_updater() -> String {
    UpdaterKind::Previous.name().to_string()
}

/// The evaluation record of a SUMO batch: the mirror's fields plus the failed episodes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SumoEvalRecord {
    #[serde(flatten)]
    pub record: EvalRecord,
    /// Episodes whose worker died twice (excluded from the rates).
    pub failed: u64,
    /// Steps where SUMO's collision report and the oriented-box test disagreed.
    pub collision_disagreements: u64,
}

/// A record of either world as it stands in an evaluation file (a SUMO record carries the
/// failed episodes and the collision-report disagreements beside the common fields).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum AnyRecord {
    Sumo(SumoEvalRecord),
    Mirror(EvalRecord),
}

impl AnyRecord {
    pub fn record(&self) -> &EvalRecord {
        match self {
            AnyRecord::Sumo(r) => &r.record,
            AnyRecord::Mirror(r) => r,
        }
    }

    pub fn record_mut(&mut self) -> &mut EvalRecord {
        match self {
            AnyRecord::Sumo(r) => &mut r.record,
            AnyRecord::Mirror(r) => r,
        }
    }
}

/// The rates of a batch from its episode lines, failed episodes counted but not rated:
/// (summary, failed episodes, collision-report disagreements).
pub fn summarize_lines(lines: &[EpisodeRecord]) -> (super::Summary, u64, u64) {
    let results: Vec<EpisodeResult> = lines
        .iter()
        .filter_map(|r| {
            let outcome = match r.outcome {
                BatchOutcome::Goal => Outcome::Goal,
                BatchOutcome::Collision => Outcome::Collision,
                BatchOutcome::Timeout => Outcome::Timeout,
                BatchOutcome::Failed => return None,
            };
            Some(EpisodeResult {
                episode: r.episode,
                outcome,
                steps: r.steps,
            })
        })
        .collect();
    let failed = lines
        .iter()
        .filter(|r| r.outcome == BatchOutcome::Failed)
        .count() as u64;
    (
        super::summarize(&results),
        failed,
        lines.iter().map(|r| r.disagreements).sum(),
    )
}

/// Reads an episodes file (every line; a torn last line of an interrupted run is skipped).
pub fn read_lines(path: &Path) -> crate::error::Result<Vec<EpisodeRecord>> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::error::Error::io(path, e))?;
    let n = text.lines().count();
    let mut out = Vec::with_capacity(n);
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<EpisodeRecord>(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == n && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(crate::error::Error::InvalidArgument(format!(
                    "{} line {}: not an episode line: {e}",
                    path.display(),
                    i + 1
                )));
            }
        }
    }
    Ok(out)
}

/// The episodes file that goes with an evaluation output `FILE.json`: `FILE.episodes.jsonl`.
pub fn episodes_path(out: &Path) -> PathBuf {
    let stem = out.with_extension("");
    PathBuf::from(format!("{}.episodes.jsonl", stem.display()))
}
