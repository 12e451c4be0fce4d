//! The learned policies on the decomposed belief (paper eq. 4, §III-D, eq. 8–9): the belief is
//! split into canonical scenes, one per (car track or absent) × (pedestrian track or absent),
//! the one with both absent included; Q (from the network on the pair's 12-D features) and P_S
//! (from the table) are averaged over the tracks' hypotheses (QMDP) and fused with an
//! element-wise min over the pairs ([`Belief::qmdp_min`]). The masked policies leave out the
//! pairs of a pedestrian held at its kerb with a car that does not hold it
//! ([`crate::behavior::KerbHolds`], for Q as for P_S); plain RL keeps the paper's pairs.
//!
//! - safe RL: argmax of the fused Q over the actions the shield allows
//!   (`checker::shield`: the remaining risk budget by default);
//! - RL: argmax of the fused Q, no mask.
//!
//! Both hold each decision for the table's model step / the training's action repeat.

use std::sync::Arc;

use super::recall::{Recall, SecondLook};
use super::{Hold, HoldMode, Policy};
use crate::belief::{Belief, Qmdp};
use crate::checker::shield::{Shield, ShieldKind};
use crate::checker::{Safety, SharedTable};
use crate::map::Map;
use crate::params::Params;
use crate::rl::features::features;
use crate::rl::model::QNet;
use crate::scene::{Car, Pedestrian, Scene};

/// The canonical (car or absent, pedestrian or absent) pairs of a scene.
pub fn pairs(scene: &Scene) -> impl Iterator<Item = (Option<&Car>, Option<&Pedestrian>)> {
    std::iter::once(None)
        .chain(scene.cars.iter().map(Some))
        .flat_map(move |c| {
            std::iter::once(None)
                .chain(scene.pedestrians.iter().map(Some))
                .map(move |p| (c, p))
        })
}

/// The decomposed Q: element-wise min of the network's Q over the pairs.
pub fn fused_q(net: &QNet, map: &Map, scene: &Scene) -> [f32; 4] {
    let mut q = [f32::INFINITY; 4];
    for (c, p) in pairs(scene) {
        let qp = net.q(&features(map, &scene.ego, c, p));
        for a in 0..4 {
            q[a] = q[a].min(qp[a]);
        }
    }
    q
}

/// Fused Q and fused P_S of the masked policies in one pass over
/// [`crate::checker::shield_pairs`].
pub fn fused_q_ps(
    net: &QNet,
    table: &SharedTable,
    map: &Map,
    scene: &Scene,
) -> ([f32; 4], [f64; 4]) {
    let mut q = [f32::INFINITY; 4];
    let mut ps = [1.0f64; 4];
    for (c, p) in crate::checker::shield_pairs(map, scene) {
        let qp = net.q(&features(map, &scene.ego, c, p));
        let pp = table.ps_pair(map, scene, c, p);
        for a in 0..4 {
            q[a] = q[a].min(qp[a]);
            ps[a] = ps[a].min(pp[a]);
        }
    }
    (q, ps)
}

/// argmax of `q` over the allowed actions (the slowest action among exact ties).
pub fn masked_argmax(q: &[f32; 4], mask: &[bool; 4]) -> usize {
    let mut best: Option<usize> = None;
    for a in 0..4 {
        if mask[a] && best.is_none_or(|b| q[a] > q[b]) {
            best = Some(a);
        }
    }
    best.unwrap_or(0)
}

/// Safe RL (with a table) or RL (without).
pub struct DecomposedQ {
    pub net: Arc<QNet>,
    pub table: Option<SharedTable>,
    pub qmdp: Qmdp,
    pub shield: Option<Shield>,
    hold: Hold,
    hold_mode: HoldMode,
    /// The masked policy's memory of road users just missed (`None` for plain RL).
    recall: Option<Recall>,
    second_look: SecondLook,
}

impl DecomposedQ {
    pub fn safe(net: Arc<QNet>, table: SharedTable, shield: ShieldKind) -> Self {
        let threshold = table.meta.checker.threshold;
        let steps = Hold::of_table(&table);
        DecomposedQ {
            net,
            hold: Hold::new(steps),
            hold_mode: HoldMode::default(),
            table: Some(table),
            qmdp: Qmdp::default(),
            shield: Some(Shield::new(shield, threshold)),
            recall: Some(Recall::new(steps)),
            second_look: SecondLook::default(),
        }
    }

    pub fn plain(net: Arc<QNet>) -> Self {
        DecomposedQ {
            hold: Hold::new(net.action_repeat()),
            hold_mode: HoldMode::Fixed,
            net,
            table: None,
            qmdp: Qmdp::default(),
            shield: None,
            recall: None,
            second_look: SecondLook::default(),
        }
    }

    pub fn with_qmdp(mut self, qmdp: Qmdp) -> Self {
        self.qmdp = qmdp;
        self
    }

    pub fn with_hold(mut self, steps: u32) -> Self {
        self.hold = Hold::new(steps);
        if let Some(r) = &mut self.recall {
            *r = Recall::new(steps);
        }
        self
    }

    /// How a masked policy treats its held decision (plain RL always holds it).
    pub fn with_hold_mode(mut self, mode: HoldMode) -> Self {
        self.hold_mode = mode;
        self
    }

    /// One decision on a certain scene: the chosen action with the fused Q, the fused P_S
    /// (all 1 without a table) and the allowed set (charged to the shield).
    pub fn decide(&mut self, map: &Map, scene: &Scene) -> (usize, [f32; 4], [f64; 4], [bool; 4]) {
        self.decide_belief(map, &Belief::new(scene.clone()))
    }

    /// Fused Q and P_S over a belief: QMDP over each track's hypotheses, min over the pairs
    /// (P_S with its decisive part, [`Safety`]). A grounded belief is evaluated on its view
    /// ([`Belief::grounding`]): the detected road users as the sensor reports them, the
    /// updater's tracks of the others, so that Q and the shield judge the same scene.
    pub fn values(&self, map: &Map, belief: &Belief) -> ([f32; 4], Safety) {
        self.fused(map, belief.grounding().unwrap_or(belief))
    }

    /// Fused Q and (with a table) P_S over the pairs of `belief`, which must carry no grounding
    /// of its own ([`DecomposedQ::values`] passes the view).
    fn fused(&self, map: &Map, belief: &Belief) -> ([f32; 4], Safety) {
        let scene = belief.most_likely();
        let ego = &scene.ego;
        let mut q = [f64::INFINITY; 4];
        let mut safety = Safety::default();
        let idx = self
            .table
            .as_ref()
            .map(|_| crate::behavior::SceneIndex::new(map, scene));
        let holds = idx.as_ref().map(|idx| belief.kerb_holds(map, idx));
        belief.qmdp_pairs(
            self.qmdp,
            holds.as_ref(),
            |c, p| {
                let qa = self.net.q(&features(map, ego, c, p));
                let (worst, nominal) = match (&self.table, &idx) {
                    (Some(t), Some(idx)) => t.ps_pair_belief(map, belief, idx, c, p),
                    _ => ([1.0; 4], [1.0; 4]),
                };
                let mut v = [0.0; 12];
                for a in 0..4 {
                    v[a] = f64::from(qa[a]);
                    v[4 + a] = worst[a];
                    v[8 + a] = nominal[a];
                }
                v
            },
            |v| {
                for a in 0..4 {
                    q[a] = q[a].min(v[a]);
                }
                safety.fold(&v[4..8], &v[8..]);
            },
        );
        (std::array::from_fn(|a| q[a] as f32), safety)
    }

    /// One decision over a belief (see [`DecomposedQ::decide`]).
    pub fn decide_belief(
        &mut self,
        map: &Map,
        belief: &Belief,
    ) -> (usize, [f32; 4], [f64; 4], [bool; 4]) {
        self.decide_looked(map, belief, None)
    }

    /// [`DecomposedQ::decide_belief`] with the shield at its worst over `belief` and the
    /// previous step's (a standing ego's second look, [`SecondLook`]).
    pub fn decide_looked(
        &mut self,
        map: &Map,
        belief: &Belief,
        previous: Option<&Belief>,
    ) -> (usize, [f32; 4], [f64; 4], [bool; 4]) {
        let (q, mut safety) = self.values(map, belief);
        if let (Some(p), Some(t)) = (previous, &self.table) {
            safety = safety.worst(&t.safety_belief(map, p, self.qmdp));
        }
        let ps = safety.ps;
        let mask = match &mut self.shield {
            Some(s) => s.allowed_lex(&safety),
            None => [true; 4],
        };
        let a = masked_argmax(&q, &mask);
        if let Some(s) = &mut self.shield {
            s.commit(&ps, a);
        }
        (a, q, ps, mask)
    }
}

impl Policy for DecomposedQ {
    fn name(&self) -> &'static str {
        if self.table.is_some() {
            "safe-rl"
        } else {
            "rl"
        }
    }

    fn reset(&mut self, _seed: u64) {
        if let Some(s) = &mut self.shield {
            s.reset();
        }
        if let Some(r) = &mut self.recall {
            r.reset();
        }
        self.second_look.reset();
        self.hold.reset();
    }

    fn act(&mut self, map: &Map, params: &Params, belief: &Belief) -> usize {
        // What the masked policy's shield sees: the belief with the road users just missed,
        // needed at a decision, for a held action's check, and for a standing ego's second look.
        let needed = self.hold.held().is_none()
            || self.hold_mode == HoldMode::Interruptible
            || belief.most_likely().ego.speed == 0.0;
        let recalled = self.recall.as_mut().and_then(|r| {
            r.update(map, params, belief);
            needed.then(|| r.augment(map, params.dt, belief)).flatten()
        });
        let seen = recalled.as_ref().unwrap_or(belief);
        let masked = self.recall.is_some();
        if let Some(a) = self
            .recall
            .as_ref()
            .and_then(|r| r.warm_up_action(params, belief))
        {
            self.second_look.record(seen);
            return a;
        }
        let mut hold = self.hold;
        if let (Some(a), HoldMode::Interruptible, Some(table)) =
            (hold.held(), self.hold_mode, &self.table)
        {
            let safety = table.safety_belief(map, seen, self.qmdp);
            let bad = self
                .shield
                .as_mut()
                .is_some_and(|s| !s.allowed_lex(&safety)[a]);
            if hold.strike(bad, super::INTERRUPT_STRIKES) {
                hold.interrupt();
            }
        }
        let previous = self.second_look.take_previous(seen);
        let a = hold.next(|| self.decide_looked(map, seen, previous.as_ref()).0);
        self.hold = hold;
        if masked {
            self.second_look.record(seen);
        }
        a
    }

    fn decided(&self) -> bool {
        self.hold.decided()
    }
}
