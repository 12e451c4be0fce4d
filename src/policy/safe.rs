//! The safe rule-based policy (paper §IV-B): the rule-based action when the shield allows it,
//! otherwise the safest allowed action. P_S is taken over the belief (QMDP over its
//! hypotheses, then the min over the decomposed scenes: `PsTable::ps_belief`); decisions are
//! held for the table's model step.

use super::recall::Recall;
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
    rule: RuleBased,
}

impl SafeRuleBased {
    pub fn new(table: SharedTable, qmdp: Qmdp, shield: ShieldKind) -> Self {
        let threshold = table.meta.checker.threshold;
        SafeRuleBased {
            hold: Hold::new(Hold::of_table(&table)),
            hold_mode: HoldMode::default(),
            recall: Recall::new(Hold::of_table(&table)),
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
        let a = self.rule.act(map, params, belief);
        let safety = self.table.safety_belief(map, belief, self.qmdp);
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
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        self.recall.update(map, params, belief);
        if let Some(a) = self.recall.warm_up_action(params, belief) {
            return a;
        }
        let mut hold = self.hold;
        let mut recalled = None;
        if let (Some(a), HoldMode::Interruptible) = (hold.held(), self.hold_mode) {
            let b = self.recall.augment(map, params.dt, belief);
            let safety = self
                .table
                .safety_belief(map, b.as_ref().unwrap_or(belief), self.qmdp);
            let bad = !self.shield.allowed_lex(&safety)[a];
            if hold.strike(bad, super::INTERRUPT_STRIKES) {
                hold.interrupt();
            }
            recalled = Some(b);
        }
        let a = hold.next(|| {
            let b = recalled.unwrap_or_else(|| self.recall.augment(map, params.dt, belief));
            self.decide(map, params, b.as_ref().unwrap_or(belief)).0
        });
        self.hold = hold;
        a
    }

    fn decided(&self) -> bool {
        self.hold.decided()
    }
}
