//! Ego policies. A policy sees only the controller's belief (built from the sensor's
//! observations, without other cars' routes), never the ground truth, and returns the index of
//! one of the discrete ego accelerations.

pub mod safe;

pub use safe::SafeRuleBased;

use crate::behavior::{Agent, SceneIndex, driver_accel};
use crate::belief::Belief;
use crate::checker::SharedTable;
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;

pub trait Policy: Send {
    fn name(&self) -> &'static str;
    /// Called at the start of every episode.
    fn reset(&mut self, _seed: u64) {}
    /// Index into `params.ego_actions`.
    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize;
}

/// The paper's rule-based baseline: the same time-to-collision, priority and IDM rules the
/// other cars follow (with the ego's driver parameters), evaluated on the belief's most likely
/// scene and mapped to the nearest discrete action.
#[derive(Debug, Default, Clone)]
pub struct RuleBased;

impl Policy for RuleBased {
    fn name(&self) -> &'static str {
        "rule-based"
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        let perceived = belief.most_likely();
        let idx = SceneIndex::new(map, perceived);
        let a = driver_accel(map, params, &params.ego, perceived, &idx, Agent::Ego);
        params.nearest_action(a)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    RuleBased,
    SafeRuleBased,
}

/// What policies are built from: the loaded offline artefacts they need.
#[derive(Clone, Default)]
pub struct PolicyContext {
    pub table: Option<SharedTable>,
}

impl PolicyKind {
    pub const VALID: &'static str = "rule-based, safe-rule-based";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "rule-based" => Ok(PolicyKind::RuleBased),
            "safe-rule-based" => Ok(PolicyKind::SafeRuleBased),
            _ => Err(Error::UnknownPolicy {
                name: s.into(),
                valid: Self::VALID.into(),
            }),
        }
    }

    /// Parses a comma-separated list.
    pub fn parse_list(spec: &str) -> Result<Vec<Self>> {
        spec.split(',').map(|p| Self::parse(p.trim())).collect()
    }

    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::RuleBased => "rule-based",
            PolicyKind::SafeRuleBased => "safe-rule-based",
        }
    }

    /// Whether the policy needs the model checker's P_S table.
    pub fn needs_table(self) -> bool {
        matches!(self, PolicyKind::SafeRuleBased)
    }

    pub fn build(self, ctx: &PolicyContext) -> Result<Box<dyn Policy>> {
        let table = || {
            ctx.table.clone().ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "policy {} needs the P_S table (safeturn check)",
                    self.name()
                ))
            })
        };
        Ok(match self {
            PolicyKind::RuleBased => Box::new(RuleBased),
            PolicyKind::SafeRuleBased => Box::new(SafeRuleBased::new(table()?)),
        })
    }
}
