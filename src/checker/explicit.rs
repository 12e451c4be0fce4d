//! Explicit MDPs: a plain reach-avoid solver (the oracle for small models), and the export of
//! the factorized model to Storm's explicit format (`.tra` + `.lab`) for an independent check.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use super::model::{Model, Scratch};
use super::sound::{self, Act, Bellman, Solution};
use crate::error::{Error, Result};

/// An MDP with explicit transition lists: `choices[s][a]` is a list of (successor, probability).
#[derive(Debug, Clone, Default)]
pub struct ExplicitMdp {
    pub choices: Vec<Vec<Vec<(usize, f64)>>>,
    pub goal: Vec<bool>,
    pub collision: Vec<bool>,
    /// The factorized model's state of each explicit state (for exports); `SINK` for the
    /// absorbing state that collisions during a step lead to.
    pub origin: Vec<usize>,
}

/// `origin` of the collision sink of an export.
pub const SINK: usize = usize::MAX;

impl ExplicitMdp {
    pub fn n_states(&self) -> usize {
        self.choices.len()
    }

    pub fn n_transitions(&self) -> usize {
        self.choices.iter().flatten().map(Vec::len).sum()
    }

    /// Pmax [ !collision U goal ] by Gauss–Seidel value iteration from below (in place, last
    /// state first), until no value changes by more than `eps`. Returns the values and the
    /// number of sweeps.
    pub fn reach_avoid(&self, eps: f64, max_sweeps: usize) -> (Vec<f64>, usize) {
        let n = self.n_states();
        let mut v: Vec<f64> = (0..n)
            .map(|s| {
                if self.goal[s] && !self.collision[s] {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        for sweep in 1..=max_sweeps {
            let mut delta = 0.0f64;
            for s in (0..n).rev() {
                if self.goal[s] || self.collision[s] {
                    continue;
                }
                // Each action's self-loop solved exactly: Q = p·V + r ⇒ r / (1 - p).
                let best = self.choices[s]
                    .iter()
                    .map(|succ| {
                        let (mut r, mut stay) = (0.0, 0.0);
                        for &(t, p) in succ {
                            if t == s { stay += p } else { r += p * v[t] }
                        }
                        if stay < 1.0 - 1e-12 {
                            r / (1.0 - stay)
                        } else {
                            0.0
                        }
                    })
                    .fold(0.0, f64::max);
                delta = delta.max((best - v[s]).abs());
                v[s] = best;
            }
            if delta <= eps {
                return (v, sweep);
            }
        }
        (v, max_sweeps)
    }

    /// Certified bounds [L, U] on Pmax [ !collision U goal ] (`checker::sound`, the whole MDP
    /// as one block): lower iteration to `residual` (refined as needed), upper bound verified
    /// by Park induction, targeted gap `gap_target`.
    pub fn reach_avoid_certified(&self, residual: f64, gap_target: f64) -> Solution {
        assert!(
            self.choices.iter().all(|c| c.len() <= 32),
            "at most 32 actions"
        );
        let cfg = sound::Config {
            residual,
            gap_target,
        };
        let all = std::iter::once(0..self.n_states()).collect::<Vec<_>>();
        sound::solve_blocks(self, &all, &cfg, &indicatif::ProgressBar::hidden())
    }

    /// Writes Storm's explicit format: `model.tra` (first line `mdp`, then `src choice dst prob`
    /// with ascending destinations) and `model.lab` (labels init, goal, collision).
    pub fn write_storm(&self, dir: &Path, initial: &[usize]) -> Result<()> {
        let werr = |p: &Path, e| Error::Write {
            path: p.to_path_buf(),
            source: e,
        };
        std::fs::create_dir_all(dir).map_err(|e| werr(dir, e))?;
        let tra = dir.join("model.tra");
        let mut f =
            std::io::BufWriter::new(std::fs::File::create(&tra).map_err(|e| werr(&tra, e))?);
        writeln!(f, "mdp").map_err(|e| werr(&tra, e))?;
        for (s, acts) in self.choices.iter().enumerate() {
            for (a, succ) in acts.iter().enumerate() {
                for &(t, p) in succ {
                    // Sums of weights can exceed 1 by an ulp; Storm rejects that.
                    let p = p.min(1.0);
                    writeln!(f, "{s} {a} {t} {p:.17e}").map_err(|e| werr(&tra, e))?;
                }
            }
        }
        f.flush().map_err(|e| werr(&tra, e))?;
        let lab = dir.join("model.lab");
        let mut f =
            std::io::BufWriter::new(std::fs::File::create(&lab).map_err(|e| werr(&lab, e))?);
        writeln!(f, "#DECLARATION\ninit goal collision\n#END").map_err(|e| werr(&lab, e))?;
        for s in 0..self.n_states() {
            let mut labels = Vec::new();
            if initial.contains(&s) {
                labels.push("init");
            }
            if self.goal[s] && !self.collision[s] {
                labels.push("goal");
            }
            if self.collision[s] {
                labels.push("collision");
            }
            if !labels.is_empty() {
                writeln!(f, "{s} {}", labels.join(" ")).map_err(|e| werr(&lab, e))?;
            }
        }
        f.flush().map_err(|e| werr(&lab, e))
    }
}

impl Bellman for ExplicitMdp {
    type Scratch = ();

    fn n_states(&self) -> usize {
        self.choices.len()
    }

    fn terminal(&self, st: usize) -> Option<f64> {
        if self.collision[st] {
            Some(0.0)
        } else if self.goal[st] {
            Some(1.0)
        } else {
            None
        }
    }

    fn acts(&self, st: usize, v: &[f64], _: &mut (), out: &mut Vec<Act>) {
        out.clear();
        for succ in &self.choices[st] {
            let mut a = Act {
                uniform: true,
                terms: succ.len() as u32,
                ..Act::default()
            };
            for &(t, p) in succ {
                if t == st {
                    a.p += p;
                } else {
                    a.r += p * v[t];
                    a.m += p;
                    a.uniform &= v[t] == v[st];
                }
            }
            out.push(a);
        }
    }

    fn transitions(&self, st: usize, _: &mut (), out: &mut sound::Transitions) {
        out.clear();
        for succ in &self.choices[st] {
            out.succ.extend_from_slice(succ);
            out.end_action(0.0, succ.len() as u32);
        }
    }

    fn stay_groups(
        &self,
        st: usize,
        block: &std::ops::Range<usize>,
        _: &mut (),
        out: &mut Vec<(u32, Vec<usize>)>,
    ) {
        out.clear();
        if self.terminal(st).is_some() {
            return;
        }
        for (a, succ) in self.choices[st].iter().enumerate() {
            if succ.iter().all(|&(t, _)| block.contains(&t)) {
                let mut s: Vec<usize> = succ.iter().map(|x| x.0).collect();
                s.sort_unstable();
                s.dedup();
                out.push((1 << a, s));
            }
        }
    }
}

/// The part of the factorized model reachable from `initial` (model state indices), as an
/// explicit MDP. Terminal states become absorbing with a single self-loop. Returns the MDP and
/// the explicit indices of the initial states.
pub fn export_reachable(model: &Model, initial: &[usize]) -> (ExplicitMdp, Vec<usize>) {
    let g = &model.grid;
    let mut index: HashMap<usize, usize> = HashMap::new();
    let mut mdp = ExplicitMdp::default();
    let mut queue: Vec<usize> = Vec::new();
    let id_of = |st: usize,
                 index: &mut HashMap<usize, usize>,
                 mdp: &mut ExplicitMdp,
                 queue: &mut Vec<usize>|
     -> usize {
        *index.entry(st).or_insert_with(|| {
            mdp.choices.push(Vec::new());
            if st == SINK {
                mdp.collision.push(true);
                mdp.goal.push(false);
            } else {
                let (e, c, p) = g.split(st);
                mdp.collision.push(model.is_collision(e, c, p));
                mdp.goal.push(model.is_goal(e));
            }
            mdp.origin.push(st);
            queue.push(mdp.choices.len() - 1);
            mdp.choices.len() - 1
        })
    };
    let init: Vec<usize> = initial
        .iter()
        .map(|&st| id_of(st, &mut index, &mut mdp, &mut queue))
        .collect();
    let mut sc = Scratch::default();
    let mut head = 0;
    while head < queue.len() {
        let s = queue[head];
        head += 1;
        let st = mdp.origin[s];
        if st == SINK || model.terminal_value(st).is_some() {
            mdp.choices[s] = vec![vec![(s, 1.0)]];
            continue;
        }
        model.successors(st, &mut sc);
        let mut acts = Vec::with_capacity(4);
        for a in 0..4 {
            let mask = (sc.swept >> (3 * a)) & 0b111;
            let mut dist: HashMap<usize, f64> = HashMap::new();
            for k in 0..sc.car_split.len() - 1 {
                let outcome = &sc.car[sc.car_split[k]..sc.car_split[k + 1]];
                if mask & (1 << k) != 0 {
                    *dist.entry(SINK).or_insert(0.0) += outcome.iter().map(|x| x.1).sum::<f64>();
                    continue;
                }
                for &(e, we) in &sc.ego[a] {
                    for &(c, wc) in outcome {
                        for &(p, wp) in sc.ped_of(a) {
                            *dist.entry(g.state(e, c, p)).or_insert(0.0) += we * wc * wp;
                        }
                    }
                }
            }
            let mut by_state: Vec<(usize, f64)> = dist.into_iter().collect();
            by_state.sort_by_key(|&(t, _)| t); // deterministic numbering of new states
            let mut succ: Vec<(usize, f64)> = by_state
                .into_iter()
                .map(|(t, w)| (id_of(t, &mut index, &mut mdp, &mut queue), w))
                .collect();
            succ.sort_by_key(|&(t, _)| t);
            acts.push(succ);
        }
        mdp.choices[s] = acts;
    }
    (mdp, init)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mdp(
        choices: Vec<Vec<Vec<(usize, f64)>>>,
        goal: &[usize],
        collision: &[usize],
    ) -> ExplicitMdp {
        let n = choices.len();
        ExplicitMdp {
            goal: (0..n).map(|s| goal.contains(&s)).collect(),
            collision: (0..n).map(|s| collision.contains(&s)).collect(),
            origin: (0..n).collect(),
            choices,
        }
    }

    #[test]
    fn hand_checked_reach_avoid() {
        // s0: a0 → s1 (0.9) or collision (0.1); a1 → s2. s1 → goal 0.8 / collision 0.2;
        // s2 → goal 0.5 / sink 0.5. Pmax(s0) = max(0.9·0.8, 0.5) = 0.72.
        let m = mdp(
            vec![
                vec![vec![(1, 0.9), (3, 0.1)], vec![(2, 1.0)]],
                vec![vec![(4, 0.8), (3, 0.2)]],
                vec![vec![(4, 0.5), (5, 0.5)]],
                vec![vec![(3, 1.0)]],
                vec![vec![(4, 1.0)]],
                vec![vec![(5, 1.0)]],
            ],
            &[4],
            &[3],
        );
        let (v, _) = m.reach_avoid(1e-12, 1000);
        let expect = [0.72, 0.8, 0.5, 0.0, 1.0, 0.0];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{v:?}");
        }
    }

    #[test]
    fn waiting_loops_converge_to_their_closed_form() {
        // s0: wait (0.9 stay, 0.1 → s1 where going succeeds with 0.95) or go now (0.6 goal,
        // 0.4 collision). Waiting eventually reaches s1: value 0.95 > 0.6.
        let m = mdp(
            vec![
                vec![vec![(0, 0.9), (1, 0.1)], vec![(2, 0.6), (3, 0.4)]],
                vec![vec![(2, 0.95), (3, 0.05)]],
                vec![vec![(2, 1.0)]],
                vec![vec![(3, 1.0)]],
            ],
            &[2],
            &[3],
        );
        let (v, sweeps) = m.reach_avoid(1e-12, 10_000);
        assert!((v[0] - 0.95).abs() < 1e-10, "{v:?} after {sweeps} sweeps");
        // A state that can only loop forever never reaches the goal.
        let stuck = mdp(vec![vec![vec![(0, 1.0)]], vec![vec![(1, 1.0)]]], &[1], &[]);
        assert_eq!(stuck.reach_avoid(1e-12, 100).0[0], 0.0);
    }
}
