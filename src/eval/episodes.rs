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

/// The episodes file that goes with an evaluation output `FILE.json`: `FILE.episodes.jsonl`.
pub fn episodes_path(out: &Path) -> PathBuf {
    let stem = out.with_extension("");
    PathBuf::from(format!("{}.episodes.jsonl", stem.display()))
}
