//! Ego policies. A policy sees only the controller's belief (built from the sensor's
//! observations, without other cars' routes), never the ground truth, and returns the index of
//! one of the discrete ego accelerations.

pub mod recall;
pub mod rl;
pub mod safe;

pub use rl::DecomposedQ;
pub use safe::SafeRuleBased;

use std::sync::Arc;

use crate::rl::model::QNet;

use crate::behavior::{Agent, SceneIndex, driver_accel};
use crate::belief::{Belief, Qmdp};
use crate::checker::SharedTable;
use crate::checker::shield::ShieldKind;
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;

pub trait Policy: Send {
    fn name(&self) -> &'static str;
    /// Called at the start of every episode.
    fn reset(&mut self, _seed: u64) {}
    /// Index into `params.ego_actions`.
    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize;
    /// Whether the last call to [`Policy::act`] decided (computed an action), rather than
    /// returning a held one; policies that do not hold decide at every call.
    fn decided(&self) -> bool {
        true
    }
}

/// The paper's rule-based baseline: the same time-to-collision, priority and IDM rules the
/// other cars follow (with the ego's driver parameters), evaluated on the belief's most likely
/// scene of detected road users ([`Belief::detected`]) and mapped to the nearest discrete
/// action.
#[derive(Debug, Default, Clone)]
pub struct RuleBased;

impl Policy for RuleBased {
    fn name(&self) -> &'static str {
        "rule-based"
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        let perceived = belief.detected();
        let idx = SceneIndex::new(map, &perceived);
        let a = driver_accel(map, params, &params.ego, &perceived, &idx, Agent::Ego);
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
    /// The masked policies' shield.
    pub shield: ShieldKind,
    /// Steps each decision is held; `None`: the table's model step for the masked policies,
    /// the training's action repeat for plain RL.
    pub decision_steps: Option<u32>,
    /// Whether the masked policies may cut a held decision short.
    pub hold: HoldMode,
}

impl PolicyContext {
    /// Loads the Q-networks `policies` need from `models` (`safe-rl.json`, `rl.json`).
    pub fn with_models(
        mut self,
        models: &std::path::Path,
        params: &Params,
        policies: &[PolicyKind],
    ) -> Result<Self> {
        for p in policies {
            let Some(name) = p.model_name() else { continue };
            let net = Arc::new(QNet::load(
                &models.join(format!("{name}.json")),
                &params.ego_actions,
            )?);
            match p {
                PolicyKind::SafeRl => self.safe_rl = Some(net),
                _ => self.rl = Some(net),
            }
        }
        Ok(self)
    }
}

/// Consecutive steps in which the shield must refuse a held action before an interruptible
/// hold is cut short: one noisy frame is not enough (docs/checker.md, "Interruptible holds").
pub const INTERRUPT_STRIKES: u32 = 2;

/// Whether a masked policy keeps a held decision whatever it observes meanwhile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HoldMode {
    /// Held for the whole period (the shield's guarantee is stated for this controller).
    #[default]
    Fixed,
    /// Re-checked every step: the decision is taken anew once the shield has not allowed the
    /// held action in [`INTERRUPT_STRIKES`] consecutive observed states.
    Interruptible,
}

impl HoldMode {
    pub const VALID: &'static str = "interruptible, fixed";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "interruptible" => Ok(HoldMode::Interruptible),
            "fixed" => Ok(HoldMode::Fixed),
            _ => Err(Error::InvalidArgument(format!(
                "unknown hold mode '{s}'; valid: {}",
                Self::VALID
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            HoldMode::Interruptible => "interruptible",
            HoldMode::Fixed => "fixed",
        }
    }
}

/// Holds a policy's decision for a number of simulation steps: the table's P_S(s, a) means
/// "hold a for one model step (0.5 s)", and the networks were trained with that repeat.
#[derive(Debug, Clone, Copy)]
pub struct Hold {
    pub period: u32,
    left: u32,
    action: usize,
    strikes: u32,
    decided: bool,
}

impl Hold {
    pub fn new(period: u32) -> Self {
        Hold {
            period: period.max(1),
            left: 0,
            action: 0,
            strikes: 0,
            decided: false,
        }
    }

    /// The steps one model step of the table lasts in simulation steps.
    pub fn of_table(table: &SharedTable) -> u32 {
        table
            .meta
            .checker
            .steps_per_model_step(table.meta.params.dt)
    }

    pub fn reset(&mut self) {
        self.left = 0;
    }

    /// The action being held, while a hold runs.
    pub fn held(&self) -> Option<usize> {
        (self.left > 0).then_some(self.action)
    }

    /// Ends the running hold: the next call to [`Hold::next`] decides anew.
    pub fn interrupt(&mut self) {
        self.left = 0;
    }

    /// Counts consecutive checks that found the held action disallowed; true once there are
    /// `needed` in a row.
    pub fn strike(&mut self, bad: bool, needed: u32) -> bool {
        self.strikes = if bad { self.strikes + 1 } else { 0 };
        self.strikes >= needed
    }

    /// Whether the last [`Hold::next`] decided anew (rather than returning the held action).
    pub fn decided(&self) -> bool {
        self.decided
    }

    /// The held action, or a new decision when the hold is over.
    pub fn next(&mut self, decide: impl FnOnce() -> usize) -> usize {
        self.decided = self.left == 0;
        if self.left == 0 {
            self.strikes = 0;
            self.action = decide();
            self.left = self.period;
        }
        self.left -= 1;
        self.action
    }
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
            PolicyKind::SafeRuleBased => {
                let t = table()?;
                let steps = ctx.decision_steps.unwrap_or_else(|| Hold::of_table(&t));
                Box::new(
                    SafeRuleBased::new(t, ctx.qmdp, ctx.shield)
                        .with_hold(steps)
                        .with_hold_mode(ctx.hold),
                )
            }
            PolicyKind::SafeRl => {
                let t = table()?;
                let steps = ctx.decision_steps.unwrap_or_else(|| Hold::of_table(&t));
                Box::new(
                    DecomposedQ::safe(net(&ctx.safe_rl)?, t, ctx.shield)
                        .with_qmdp(ctx.qmdp)
                        .with_hold(steps)
                        .with_hold_mode(ctx.hold),
                )
            }
            PolicyKind::Rl => {
                let n = net(&ctx.rl)?;
                let steps = ctx.decision_steps.unwrap_or_else(|| n.action_repeat());
                Box::new(DecomposedQ::plain(n).with_qmdp(ctx.qmdp).with_hold(steps))
            }
        })
    }
}
