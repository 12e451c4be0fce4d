//! The safe rule-based policy (paper §IV-B): the rule-based action when the model checker
//! deems it safe, otherwise the safest action.

use super::{Policy, RuleBased};
use crate::checker::{SharedTable, safe_actions, safest_action};
use crate::map::Map;
use crate::params::Params;
use crate::scene::Scene;

pub struct SafeRuleBased {
    pub table: SharedTable,
    rule: RuleBased,
}

impl SafeRuleBased {
    pub fn new(table: SharedTable) -> Self {
        SafeRuleBased {
            table,
            rule: RuleBased,
        }
    }
}

impl Policy for SafeRuleBased {
    fn name(&self) -> &'static str {
        "safe-rule-based"
    }

    fn act(&mut self, map: &Map, params: &Params, perceived: &Scene) -> usize {
        let a = self.rule.act(map, params, perceived);
        let ps = self.table.ps_scene(map, perceived);
        if safe_actions(&ps, self.table.meta.checker.threshold)[a] {
            a
        } else {
            safest_action(&ps)
        }
    }
}
