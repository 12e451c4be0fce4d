//! Ego policies. A policy sees only the controller's belief (built from the sensor's
//! observations, without other cars' routes), never the ground truth, and returns the index of
//! one of the discrete ego accelerations.

pub mod rl;
pub mod safe;

pub use rl::DecomposedQ;
pub use safe::SafeRuleBased;

use std::sync::Arc;

use crate::rl::model::QNet;

use crate::behavior::{Agent, SceneIndex, driver_accel};
use crate::belief::{Belief, Qmdp};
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
    /// argmax of the decomposed Q over A_safe (the safe-RL network).
    SafeRl,
    /// argmax of the decomposed Q, no mask (the plain-RL network).
    Rl,
}

/// What policies are built from: the loaded offline artefacts they need.
#[derive(Clone, Default)]
pub struct PolicyContext {
    pub table: Option<SharedTable>,
    /// The masked-trained Q-network (`models/safe-rl.json`).
    pub safe_rl: Option<Arc<QNet>>,
    /// The plain-RL Q-network (`models/rl.json`).
    pub rl: Option<Arc<QNet>>,
    /// How the belief-based policies weigh the belief's hypotheses.
    pub qmdp: Qmdp,
}

impl PolicyKind {
    pub const VALID: &'static str = "rule-based, safe-rule-based, safe-rl, rl";
    pub const ALL: [PolicyKind; 4] = [
        PolicyKind::SafeRl,
        PolicyKind::Rl,
        PolicyKind::SafeRuleBased,
        PolicyKind::RuleBased,
    ];

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "rule-based" => Ok(PolicyKind::RuleBased),
            "safe-rule-based" => Ok(PolicyKind::SafeRuleBased),
            "safe-rl" => Ok(PolicyKind::SafeRl),
            "rl" => Ok(PolicyKind::Rl),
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
            PolicyKind::SafeRl => "safe-rl",
            PolicyKind::Rl => "rl",
        }
    }

    /// The Q-network file stem the policy loads from the models directory, if any.
    pub fn model_name(self) -> Option<&'static str> {
        match self {
            PolicyKind::SafeRl => Some("safe-rl"),
            PolicyKind::Rl => Some("rl"),
            _ => None,
        }
    }

    /// Whether the policy needs the model checker's P_S table.
    pub fn needs_table(self) -> bool {
        matches!(self, PolicyKind::SafeRuleBased | PolicyKind::SafeRl)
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
        let net = |n: &Option<Arc<QNet>>| {
            n.clone().ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "policy {} needs its Q-network (models/{}.json; safeturn train)",
                    self.name(),
                    self.model_name().unwrap_or_default()
                ))
            })
        };
        Ok(match self {
            PolicyKind::RuleBased => Box::new(RuleBased),
            PolicyKind::SafeRuleBased => Box::new(SafeRuleBased::new(table()?, ctx.qmdp)),
            PolicyKind::SafeRl => {
                Box::new(DecomposedQ::safe(net(&ctx.safe_rl)?, table()?).with_qmdp(ctx.qmdp))
            }
            PolicyKind::Rl => Box::new(DecomposedQ::plain(net(&ctx.rl)?).with_qmdp(ctx.qmdp)),
        })
    }
}
