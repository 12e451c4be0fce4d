//! The safe rule-based policy (paper §IV-B): the rule-based action when the shield allows it,
//! otherwise the safest allowed action. P_S is taken over the belief (QMDP over its
//! hypotheses, then the min over the decomposed scenes: `PsTable::ps_belief`); decisions are
//! held for the table's model step.

use super::recall::{Recall, SecondLook};
use super::{Hold, HoldMode, Policy, RuleBased};
use crate::belief::{Belief, Qmdp};
use crate::checker::shield::{Shield, ShieldKind};
use crate::checker::{SharedTable, safest_allowed};
use crate::map::Map;
use crate::params::Params;

pub struct SafeRuleBased {
    pub table: SharedTable,
    pub qmdp: Qmdp,
    pub shield: Shield,
    hold: Hold,
    hold_mode: HoldMode,
    recall: Recall,
    second_look: SecondLook,
    rule: RuleBased,
}

impl SafeRuleBased {
    pub fn new(table: SharedTable, qmdp: Qmdp, shield: ShieldKind) -> Self {
        let threshold = table.meta.checker.threshold;
        SafeRuleBased {
            hold: Hold::new(Hold::of_table(&table)),
            hold_mode: HoldMode::default(),
            recall: Recall::new(Hold::of_table(&table)),
            second_look: SecondLook::default(),
            table,
            qmdp,
            shield: Shield::new(shield, threshold),
            rule: RuleBased,
        }
    }

    pub fn with_hold(mut self, steps: u32) -> Self {
        self.hold = Hold::new(steps);
        self.recall = Recall::new(steps);
        self
    }

    pub fn with_hold_mode(mut self, mode: HoldMode) -> Self {
        self.hold_mode = mode;
        self
    }

    /// One decision: (action, P_S, allowed set).
    pub fn decide(
        &mut self,
        map: &Map,
        params: &Params,
        belief: &Belief,
    ) -> (usize, [f64; 4], [bool; 4]) {
        self.decide_looked(map, params, belief, None)
    }

    /// [`SafeRuleBased::decide`] with the shield at its worst over `belief` and the previous
    /// step's (a standing ego's second look, [`SecondLook`]).
    pub fn decide_looked(
        &mut self,
        map: &Map,
        params: &Params,
        belief: &Belief,
        previous: Option<&Belief>,
    ) -> (usize, [f64; 4], [bool; 4]) {
        let a = self.rule.act(map, params, belief);
        let mut safety = self.table.safety_belief(map, belief, self.qmdp);
        if let Some(p) = previous {
            safety = safety.worst(&self.table.safety_belief(map, p, self.qmdp));
        }
        let ps = safety.ps;
        let allowed = self.shield.allowed_lex(&safety);
        let chosen = if allowed[a] {
            a
        } else {
            safest_allowed(&ps, &allowed)
        };
        self.shield.commit(&ps, chosen);
        (chosen, ps, allowed)
    }
}

impl Policy for SafeRuleBased {
    fn name(&self) -> &'static str {
        "safe-rule-based"
    }

    fn reset(&mut self, _seed: u64) {
        self.shield.reset();
        self.hold.reset();
        self.recall.reset();
        self.second_look.reset();
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        self.recall.update(map, params, belief);
        // Needed at a decision, for a held action's check, and for a standing ego's second look.
        let needed = self.hold.held().is_none()
            || self.hold_mode == HoldMode::Interruptible
            || belief.most_likely().ego.speed == 0.0;
        let recalled = needed
            .then(|| self.recall.augment(map, params.dt, belief))
            .flatten();
        let seen = recalled.as_ref().unwrap_or(belief);
        if let Some(a) = self.recall.warm_up_action(params, belief) {
            self.second_look.record(seen);
            return a;
        }
        let mut hold = self.hold;
        if let (Some(a), HoldMode::Interruptible) = (hold.held(), self.hold_mode) {
            let safety = self.table.safety_belief(map, seen, self.qmdp);
            let bad = !self.shield.allowed_lex(&safety)[a];
            if hold.strike(bad, super::INTERRUPT_STRIKES) {
                hold.interrupt();
            }
        }
        let previous = self.second_look.take_previous(seen);
        let a = hold.next(|| self.decide_looked(map, params, seen, previous.as_ref()).0);
        self.hold = hold;
        self.second_look.record(seen);
        a
    }

    fn decided(&self) -> bool {
        self.hold.decided()
    }
}
