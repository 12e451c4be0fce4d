//! The safe rule-based policy (paper §IV-B): the rule-based action when the model checker
//! deems it safe, otherwise the safest action. P_S is taken over the belief (QMDP over its
//! hypotheses, then the min over the decomposed scenes: `PsTable::ps_belief`).

use super::{Policy, RuleBased};
use crate::belief::{Belief, Qmdp};
use crate::checker::{SharedTable, safe_actions, safest_action};
use crate::map::Map;
use crate::params::Params;

pub struct SafeRuleBased {
    pub table: SharedTable,
    pub qmdp: Qmdp,
    rule: RuleBased,
}

impl SafeRuleBased {
    pub fn new(table: SharedTable, qmdp: Qmdp) -> Self {
        SafeRuleBased {
            table,
            qmdp,
            rule: RuleBased,
        }
    }
}

impl Policy for SafeRuleBased {
    fn name(&self) -> &'static str {
        "safe-rule-based"
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        let a = self.rule.act(map, params, belief);
        let ps = self.table.ps_belief(map, belief, self.qmdp);
        if safe_actions(&ps, self.table.meta.checker.threshold)[a] {
            a
        } else {
            safest_action(&ps)
        }
    }
}
