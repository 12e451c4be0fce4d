//! The safety shield: which actions the agent may take, given P_S(s, ·) from the table.
//!
//! A threshold applied afresh at every decision ({a : P_S(s, a) > λ}) does not bound the
//! episode's risk: an agent that always takes the least safe allowed action spends up to 1 − λ
//! per decision. The budget shield carries the remaining risk budget instead (a probabilistic
//! shield with state augmentation, Hamel-De le Court et al. 2025; shield-notes §2a). With
//! L(s) = max_a P_S(s, a) and the gap h = L(s) − P_S(s, a) of the action taken,
//!
//!   allowed(a) ⇔ L(s_t) − P_S(s_t, a) ≤ m_t,   m_{t+1} = m_t − h_t,   m_0 = q_0 − (1 − L(s_0)).
//!
//! Since E[L(s_{t+1}) | s_t, a_t] ≥ P_S(s_t, a_t) for the table's sub-fixpoint L, summing the
//! gaps bounds the probability of failing (collision or never reaching the goal) by q_0 for
//! **any** agent, in the discrete model with decisions held for the model step (0.5 s); the
//! argmax always has h = 0, so the allowed set is never empty and no fallback is needed. See
//! `docs/checker.md` ("The shield and its guarantee") for what carries over to the world.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the allowed set is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ShieldKind {
    /// The remaining risk budget (default).
    #[default]
    Budget,
    /// The paper's per-decision threshold {a : P_S > λ}, the safest action when empty.
    Threshold,
}

impl ShieldKind {
    pub const VALID: &'static str = "budget, threshold";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "budget" => Ok(ShieldKind::Budget),
            "threshold" => Ok(ShieldKind::Threshold),
            _ => Err(Error::InvalidArgument(format!(
                "unknown shield '{s}'; valid: {}",
                Self::VALID
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ShieldKind::Budget => "budget",
            ShieldKind::Threshold => "threshold",
        }
    }
}

/// Tolerance on P_S comparisons: below the table's quantum (1/65535), so values that differ
/// only by rounding count as equal.
const TIE: f64 = 1e-5;

/// Online state of one episode's shield.
#[derive(Debug, Clone)]
pub struct Shield {
    pub kind: ShieldKind,
    /// λ: the threshold, and 1 − λ the episode's risk budget q_0.
    pub threshold: f64,
    /// Remaining slack m_t; `None` before the first decision.
    slack: Option<f64>,
    /// Whether the start state was already below the budget (1 − L(s_0) > q_0).
    pub start_violation: bool,
}

impl Shield {
    pub fn new(kind: ShieldKind, threshold: f64) -> Self {
        Shield {
            kind,
            threshold,
            slack: None,
            start_violation: false,
        }
    }

    /// Starts an episode.
    pub fn reset(&mut self) {
        self.slack = None;
        self.start_violation = false;
    }

    /// The remaining slack (budget left beyond the start state's own risk).
    pub fn slack(&self) -> Option<f64> {
        self.slack
    }

    /// The actions the agent may take in a state with these P_S values. Never empty.
    pub fn allowed(&mut self, ps: &[f64; 4]) -> [bool; 4] {
        let best = ps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        match self.kind {
            ShieldKind::Threshold => super::safe_actions(ps, self.threshold),
            ShieldKind::Budget => {
                let m = *self.slack.get_or_insert_with(|| {
                    let m0 = (1.0 - self.threshold) - (1.0 - best);
                    self.start_violation = m0 < 0.0;
                    m0.max(0.0)
                });
                std::array::from_fn(|a| best - ps[a] <= m + TIE)
            }
        }
    }

    /// [`Shield::allowed`] on `safety.ps`, narrowed by the decisive P_S (the pairs the ego's
    /// action influences, [`super::Safety`]): for the budget shield, to the allowed actions
    /// whose decisive P_S is best within the remaining slack. When no action clears λ, both
    /// shields fall back to one action: the safest, ties broken by the decisive pairs, then
    /// by the nominal P_S (the pedestrians at their observed positions), then by the hardest
    /// braking. So a road user that, in the model, hits the ego whatever
    /// it does (every action tied) leaves the choice to the rest and, failing that, to the
    /// brakes, never to the agent's wish to go.
    pub fn allowed_lex(&mut self, safety: &super::Safety) -> [bool; 4] {
        let allowed = self.allowed(&safety.ps);
        let narrow = |among: [bool; 4], tol: f64| {
            let best = (0..4)
                .filter(|&a| among[a])
                .map(|a| safety.decisive[a])
                .fold(f64::NEG_INFINITY, f64::max);
            std::array::from_fn(|a| among[a] && best - safety.decisive[a] <= tol + TIE)
        };
        let best = safety.ps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if best <= self.threshold {
            let tied = narrow(std::array::from_fn(|a| best - safety.ps[a] <= TIE), 0.0);
            let nominal = (0..4)
                .filter(|&a| tied[a])
                .map(|a| safety.nominal[a])
                .fold(f64::NEG_INFINITY, f64::max);
            let tied: [bool; 4] =
                std::array::from_fn(|a| tied[a] && nominal - safety.nominal[a] <= TIE);
            // Actions are ordered by acceleration: the first is the hardest braking.
            let brake = (0..4).find(|&a| tied[a]).unwrap_or(0);
            return std::array::from_fn(|a| a == brake);
        }
        match self.kind {
            ShieldKind::Budget => narrow(allowed, self.slack.unwrap_or(0.0)),
            ShieldKind::Threshold => allowed,
        }
    }

    /// Charges the action taken (one call per decision, after `allowed`).
    pub fn commit(&mut self, ps: &[f64; 4], action: usize) {
        if let (ShieldKind::Budget, Some(m)) = (self.kind, self.slack.as_mut()) {
            let best = ps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            *m = (*m - (best - ps[action]).max(0.0)).max(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pair_the_ego_cannot_influence_does_not_allow_every_action() {
        // One road user hits the ego whatever it does (P_S 0 for every action): the min ties
        // every action; the other pair, where accelerating is unsafe, decides, and of the
        // actions it leaves the fallback takes the hardest braking.
        let mut safety = crate::checker::Safety::default();
        safety.fold(&[0.0; 4], &[0.0; 4]);
        safety.fold(&[1.0, 1.0, 1.0, 0.9], &[1.0, 1.0, 1.0, 0.9]);
        assert_eq!(safety.ps, [0.0; 4]);
        assert_eq!(safety.decisive, [1.0, 1.0, 1.0, 0.9]);
        for kind in [ShieldKind::Budget, ShieldKind::Threshold] {
            let mut s = Shield::new(kind, 0.99);
            if kind == ShieldKind::Budget {
                assert_eq!(s.allowed(&safety.ps), [true; 4]);
            }
            assert_eq!(
                s.allowed_lex(&safety),
                [true, false, false, false],
                "{kind:?}"
            );
        }
        // Nothing else tells them apart: the brakes.
        let mut doomed = crate::checker::Safety::default();
        doomed.fold(&[0.0; 4], &[0.0; 4]);
        assert_eq!(doomed.decisive, [1.0; 4]);
        let mut s = Shield::new(ShieldKind::Budget, 0.99);
        assert_eq!(s.allowed_lex(&doomed), [true, false, false, false]);
        // One action clearly safest: that one.
        let mut one = crate::checker::Safety::default();
        one.fold(&[0.5, 0.6, 0.7, 0.2], &[0.5, 0.6, 0.7, 0.2]);
        assert_eq!(s.allowed_lex(&one), [false, false, true, false]);
        // Tied at their worst, the nominal values decide.
        let mut racing = crate::checker::Safety::default();
        racing.fold(&[0.0; 4], &[0.2, 0.4, 0.6, 0.8]);
        assert_eq!(s.allowed_lex(&racing), [false, false, false, true]);
        let mut s = Shield::new(ShieldKind::Threshold, 0.99);
        let clear = crate::checker::Safety {
            ps: [1.0, 1.0, 0.995, 0.995],
            decisive: [1.0, 1.0, 0.995, 0.995],
            nominal: [1.0, 1.0, 0.995, 0.995],
        };
        assert_eq!(
            s.allowed_lex(&clear),
            [true; 4],
            "above λ the threshold shield is unchanged"
        );
    }

    #[test]
    fn budget_is_spent_and_then_only_the_safest_actions_remain() {
        let mut s = Shield::new(ShieldKind::Budget, 0.99);
        let ps = [1.0, 1.0, 0.996, 0.994];
        assert_eq!(s.allowed(&ps), [true; 4]);
        s.commit(&ps, 3); // spends 0.006 of 0.01
        assert_eq!(s.allowed(&ps), [true, true, true, false]);
        s.commit(&ps, 2); // spends 0.004: nothing left
        assert_eq!(s.allowed(&ps), [true, true, false, false]);
        assert!(!s.start_violation);
    }

    #[test]
    fn the_argmax_is_always_allowed() {
        let mut s = Shield::new(ShieldKind::Budget, 0.99);
        let ps = [0.5, 0.7, 0.9, 0.8];
        assert_eq!(s.allowed(&ps), [false, false, true, false]);
        assert!(s.start_violation);
        let mut t = Shield::new(ShieldKind::Threshold, 0.99);
        assert_eq!(t.allowed(&ps), [false, false, true, false]);
    }

    #[test]
    fn unknown_shield_is_refused_with_the_valid_names() {
        let e = ShieldKind::parse("fixpoint").unwrap_err().to_string();
        assert!(e.contains("budget") && e.contains("threshold"), "{e}");
    }
}
