//! Certified bounds L ≤ V* ≤ U on the maximal reach-avoid probability (docs/checker.md,
//! "Certified bounds"). Per block (states whose successors lie in the block or in blocks solved
//! before it):
//!
//! 1. the maximal end components (MECs) of the block are computed from its graph;
//! 2. lower iteration: Jacobi sweeps with every backup rounded down and each MEC lifted to the
//!    largest lower value among its states (all states of an MEC share V*);
//! 3. optimistic guess U = L + δ, constant on each MEC, then sweeps U ← min(U, Ψ(U)) with the
//!    MECs deflated to their best exit, until one sweep verifies Φ(U) ≤ U (Park induction:
//!    then U ≥ V*); if no guess verifies, the lower iteration continues at a tenth of the
//!    residual, and as a last resort U starts from 1.
//!
//! Soundness of U rests on the verification alone (a rounding-aware check of Φ(U) ≤ U), not on
//! the end-component computation, which only makes the check pass.

use std::ops::Range;

use rayon::prelude::*;

use super::SolveStats;
use super::model::{Model, Scratch};

/// 2^-52: twice the unit roundoff of f64.
const EPS: f64 = f64::EPSILON;
/// Chunk size of the parallel sweeps (fixed, so results do not depend on the thread count).
const CHUNK: usize = 2048;
const NONE: u32 = u32::MAX;

/// One action of one state, summed against a value vector v.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Act {
    /// Σ T(s') v(s') over the successors s' other than the state itself (collisions count 0).
    pub r: f64,
    /// Σ T(s') over the successors other than the state itself, collided mass included.
    pub m: f64,
    /// T of the state itself.
    pub p: f64,
    /// Number of products summed into r and m (for the rounding bound).
    pub terms: u32,
    /// Every successor other than the state has exactly the state's value, none collides.
    pub uniform: bool,
}

impl Act {
    /// Relative error bound of the computed r and m: every summand carries at most `terms + 8`
    /// roundings of relative size 2^-53 (products, nested sums); 2^-52 per rounding is generous.
    fn rel(&self) -> f64 {
        (f64::from(self.terms) + 8.0) * EPS
    }

    /// A lower bound of the exact r / m (the action's value with its self-loop solved), or
    /// None for a pure self-loop.
    pub fn ratio_lo(&self) -> Option<f64> {
        (self.m > 0.0).then(|| {
            let e = self.rel();
            (self.r * (1.0 - e) / (self.m * (1.0 + e)) * (1.0 - EPS)).max(0.0)
        })
    }

    /// An upper bound of the exact r / m (subnormal losses covered by `terms` · MIN_POSITIVE).
    pub fn ratio_hi(&self) -> Option<f64> {
        (self.m > 0.0).then(|| {
            let e = self.rel();
            let r = self.r * (1.0 + e) + f64::from(self.terms) * f64::MIN_POSITIVE;
            r / (self.m * (1.0 - e)) * (1.0 + EPS)
        })
    }

    /// A lower bound of Q = (r + p·v(s)) / (m + p), the normalized expectation of v.
    pub fn q_lo(&self, v_self: f64) -> f64 {
        if self.uniform {
            return v_self; // every successor has exactly v(s)
        }
        let e = self.rel();
        let num = (self.r + self.p * v_self) * (1.0 - e);
        (num / ((self.m + self.p) * (1.0 + e)) * (1.0 - EPS)).clamp(0.0, 1.0)
    }
}

/// The transitions of one state: per action, its successors with their probabilities (repeats
/// allowed, the state itself included), the mass that collides on the way (value 0, no
/// successor state) and the number of products summed (for [`Act`]'s rounding bound).
#[derive(Debug, Default)]
pub struct Transitions {
    pub succ: Vec<(usize, f64)>,
    /// Per action: the end of its successors in `succ`, its collided mass, its product count.
    pub acts: Vec<(usize, f64, u32)>,
}

impl Transitions {
    pub fn clear(&mut self) {
        self.succ.clear();
        self.acts.clear();
    }

    /// Closes the current action.
    pub fn end_action(&mut self, collided: f64, terms: u32) {
        self.acts.push((self.succ.len(), collided, terms));
    }
}

/// What the certified solver needs from a model.
pub trait Bellman: Sync {
    type Scratch: Default + Send;
    fn n_states(&self) -> usize;
    /// Value of a terminal state (goal 1, collision 0), or None.
    fn terminal(&self, st: usize) -> Option<f64>;
    /// The actions of a non-terminal state summed against `v`.
    fn acts(&self, st: usize, v: &[f64], sc: &mut Self::Scratch, out: &mut Vec<Act>);
    /// The transitions of a non-terminal state, action by action, as [`Act`] sums them.
    fn transitions(&self, st: usize, sc: &mut Self::Scratch, out: &mut Transitions);
    /// Groups of actions of a non-terminal state that may stay in `block`: (action bit mask,
    /// sorted successors) for every action whose successors all lie in `block` and whose motion
    /// collides with nothing; actions with the same successor distribution share a group.
    fn stay_groups(
        &self,
        st: usize,
        block: &Range<usize>,
        sc: &mut Self::Scratch,
        out: &mut Vec<(u32, Vec<usize>)>,
    );
}

/// The maximal end components of one block: a component id per local state (or none) and, per
/// local state, the bit mask of the actions that keep it in its component.
pub struct EndComponents {
    pub comp: Vec<u32>,
    pub stay: Vec<u32>,
    pub members: Vec<Vec<u32>>,
}

impl EndComponents {
    pub fn states(&self) -> usize {
        self.members.iter().map(Vec::len).sum()
    }
}

/// The MEC decomposition of the sub-MDP of `block` (standard: repeat { SCCs of the graph of the
/// remaining actions; drop every action with a successor outside its state's SCC; drop states
/// without actions } until stable).
pub fn end_components<B: Bellman>(m: &B, block: Range<usize>) -> EndComponents {
    let len = block.len();
    let start = block.start;
    let groups: Vec<Vec<(u32, Vec<u32>)>> = (0..len)
        .into_par_iter()
        .with_min_len(CHUNK)
        .map_init(
            || (B::Scratch::default(), Vec::new()),
            |(sc, out), i| {
                m.stay_groups(start + i, &block, sc, out);
                out.drain(..)
                    .map(|(mask, succ)| {
                        (mask, succ.into_iter().map(|t| (t - start) as u32).collect())
                    })
                    .collect()
            },
        )
        .collect();
    let mut alive: Vec<Vec<bool>> = groups.iter().map(|g| vec![true; g.len()]).collect();
    let mut node: Vec<bool> = groups.iter().map(|g| !g.is_empty()).collect();
    let mut comp = vec![NONE; len];
    loop {
        // SCCs of the graph of the remaining actions.
        let mut offs = Vec::with_capacity(len + 1);
        let mut adj: Vec<u32> = Vec::new();
        offs.push(0);
        for i in 0..len {
            if node[i] {
                for (g, (_, succ)) in groups[i].iter().enumerate() {
                    if alive[i][g] {
                        adj.extend(succ.iter().filter(|&&t| node[t as usize]));
                    }
                }
            }
            offs.push(adj.len());
        }
        comp = tarjan(&offs, &adj, &node);
        let mut changed = false;
        for i in 0..len {
            if !node[i] {
                continue;
            }
            for (g, (_, succ)) in groups[i].iter().enumerate() {
                if alive[i][g]
                    && succ
                        .iter()
                        .any(|&t| !node[t as usize] || comp[t as usize] != comp[i])
                {
                    alive[i][g] = false;
                    changed = true;
                }
            }
            if !alive[i].iter().any(|&a| a) {
                node[i] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // Renumber the surviving components in state order.
    let mut id = vec![NONE; len];
    let mut members: Vec<Vec<u32>> = Vec::new();
    let mut out = vec![NONE; len];
    let mut stay = vec![0u32; len];
    for i in 0..len {
        if !node[i] {
            continue;
        }
        let c = comp[i] as usize;
        if id[c] == NONE {
            id[c] = members.len() as u32;
            members.push(Vec::new());
        }
        out[i] = id[c];
        members[id[c] as usize].push(i as u32);
        for (g, (mask, _)) in groups[i].iter().enumerate() {
            if alive[i][g] {
                stay[i] |= mask;
            }
        }
    }
    EndComponents {
        comp: out,
        stay,
        members,
    }
}

/// Tarjan's strongly connected components (iterative) of the nodes with `node[i]`, edges
/// `adj[offs[i]..offs[i + 1]]`. Returns a component id per node (NONE elsewhere).
fn tarjan(offs: &[usize], adj: &[u32], node: &[bool]) -> Vec<u32> {
    let n = node.len();
    let mut index = vec![NONE; n];
    let mut low = vec![0u32; n];
    let mut comp = vec![NONE; n];
    let mut on_stack = vec![false; n];
    let mut stack: Vec<u32> = Vec::new();
    let mut call: Vec<(u32, usize)> = Vec::new();
    let (mut next, mut n_comp) = (0u32, 0u32);
    for root in 0..n {
        if !node[root] || index[root] != NONE {
            continue;
        }
        index[root] = next;
        low[root] = next;
        next += 1;
        stack.push(root as u32);
        on_stack[root] = true;
        call.push((root as u32, offs[root]));
        while let Some(&(v, pos)) = call.last() {
            let v = v as usize;
            if pos < offs[v + 1] {
                call.last_mut().expect("frame").1 += 1;
                let w = adj[pos] as usize;
                if index[w] == NONE {
                    index[w] = next;
                    low[w] = next;
                    next += 1;
                    stack.push(w as u32);
                    on_stack[w] = true;
                    call.push((w as u32, offs[w]));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
            } else {
                call.pop();
                if let Some(&(u, _)) = call.last() {
                    let u = u as usize;
                    low[u] = low[u].min(low[v]);
                }
                if low[v] == index[v] {
                    loop {
                        let w = stack.pop().expect("on stack") as usize;
                        on_stack[w] = false;
                        comp[w] = n_comp;
                        if w == v {
                            break;
                        }
                    }
                    n_comp += 1;
                }
            }
        }
    }
    comp
}

/// Stopping parameters of the certified solver.
#[derive(Debug, Clone, Copy)]
pub struct Config {
    /// First residual of the lower iteration (divided by 10 after each failed verification).
    pub residual: f64,
    /// Optimistic offset δ of the upper guess U = L + δ, hence the targeted gap.
    pub gap_target: f64,
}

/// Default gap target of `checker::solve`.
pub const GAP_TARGET: f64 = 1e-6;
/// Upper sweeps per guess before the guess is given up (at least; or half the lower sweeps).
const VERIFY_SWEEPS: usize = 8;
/// Verified sweeps that tighten U after the first verified one (at least; at most as many as
/// the lower iteration took), until the gap is below TIGHT · target.
const TIGHTEN_SWEEPS: usize = 8;
const TIGHT: f64 = 0.25;
/// Smallest residual tried before falling back to U = 1.
const MIN_RESIDUAL: f64 = 1e-12;
/// Verified sweeps from U = 1 in the fallback.
const FALLBACK_SWEEPS: usize = 2000;
const MAX_LOWER_SWEEPS: usize = 200_000;

/// Lower and upper bounds of every state, and the figures of the run.
pub struct Solution {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub stats: SolveStats,
}

/// Solves the blocks in the given order (each block's successors lie in itself or in blocks
/// listed before it; states in no block must be terminal). Deterministic for any thread count.
pub fn solve_blocks<B: Bellman>(
    m: &B,
    blocks: &[Range<usize>],
    cfg: &Config,
    progress: &indicatif::ProgressBar,
) -> Solution {
    let n = m.n_states();
    let t0 = std::time::Instant::now();
    let mut lo: Vec<f64> = (0..n).map(|s| m.terminal(s).unwrap_or(0.0)).collect();
    let mut hi: Vec<f64> = (0..n).map(|s| m.terminal(s).unwrap_or(1.0)).collect();
    let mut stats = SolveStats {
        states: n,
        gap_target: cfg.gap_target,
        gap: Some(0.0),
        ..SolveStats::default()
    };
    let debug = std::env::var_os("SAFETURN_DEBUG_VI").is_some();
    for block in blocks {
        let b = solve_block(m, block.clone(), &mut lo, &mut hi, cfg, &mut stats);
        if debug {
            eprintln!(
                "block {block:?}: {} lower + {} upper sweeps, {} EC states, residual {:.1e}, gap {:.2e}{}",
                b.lower,
                b.upper,
                b.ec_states,
                b.residual,
                b.gap,
                if b.fallback { " (fallback)" } else { "" }
            );
        }
        progress.inc(1);
    }
    stats.solve_s = t0.elapsed().as_secs_f64();
    Solution {
        lower: lo,
        upper: hi,
        stats,
    }
}

struct BlockReport {
    lower: usize,
    upper: usize,
    ec_states: usize,
    residual: f64,
    gap: f64,
    fallback: bool,
}

fn solve_block<B: Bellman>(
    m: &B,
    range: Range<usize>,
    lo: &mut [f64],
    hi: &mut [f64],
    cfg: &Config,
    stats: &mut SolveStats,
) -> BlockReport {
    let ecs = end_components(m, range.clone());
    let cb = Compiled::new(m, &range, lo, hi);
    let len = range.len();
    let mut next = vec![0f64; len];
    let mut res = cfg.residual;
    let (mut lower, mut upper) = (0usize, 0usize);
    let mut last_res;
    let mut certified = false;
    loop {
        loop {
            last_res = lower_sweep(m, &cb, &range, lo, &mut next, &ecs);
            lower += 1;
            if last_res <= res || lower >= MAX_LOWER_SWEEPS {
                break;
            }
        }
        // Optimistic guess, constant on each MEC since L is.
        for st in range.clone() {
            if m.terminal(st).is_none() {
                hi[st] = (lo[st] + cfg.gap_target).min(1.0);
            }
        }
        // Verification phase: iterate down until a sweep verifies, the guess crosses below L
        // (then it was too low) or the sweep budget of this round is spent.
        let budget = VERIFY_SWEEPS.max(lower / 2);
        for _ in 0..budget {
            upper += 1;
            if upper_sweep(m, &cb, &range, hi, &mut next, &ecs) {
                certified = true;
                break;
            }
            hi[range.clone()].copy_from_slice(&next);
            if range.clone().any(|st| hi[st] < lo[st]) {
                break;
            }
        }
        if certified || res <= MIN_RESIDUAL || lower >= MAX_LOWER_SWEEPS {
            break;
        }
        res /= 10.0;
    }
    let mut tighten = TIGHTEN_SWEEPS.max(lower);
    if !certified {
        // U = 1 is a fixed point of the clamped operator; every further iterate is verified.
        for st in range.clone() {
            if m.terminal(st).is_none() {
                hi[st] = 1.0;
            }
        }
        upper += 1;
        let ok = upper_sweep(m, &cb, &range, hi, &mut next, &ecs);
        assert!(ok, "U = 1 must verify");
        tighten = FALLBACK_SWEEPS;
        stats.fallback_blocks += 1;
    }
    // `hi` is verified and `next` is its tightened successor; keep tightening while the
    // candidates verify, until the gap is well below the target (which leaves the blocks
    // before this one slack for their guesses) or stops shrinking.
    let mut cert = vec![0f64; len];
    let mut g = gap(m, &range, lo, hi);
    for _ in 0..tighten {
        if g <= TIGHT * cfg.gap_target {
            break;
        }
        cert.copy_from_slice(&hi[range.clone()]);
        hi[range.clone()].copy_from_slice(&next);
        upper += 1;
        if !upper_sweep(m, &cb, &range, hi, &mut next, &ecs) {
            hi[range.clone()].copy_from_slice(&cert);
            break;
        }
        let g1 = gap(m, &range, lo, hi);
        if g1 > 0.99 * g && g1 <= cfg.gap_target {
            break; // no longer shrinking
        }
        g = g1;
    }
    let g = gap(m, &range, lo, hi);
    stats.sweeps += lower;
    stats.max_block_sweeps = stats.max_block_sweeps.max(lower);
    stats.verify_sweeps += upper;
    stats.ec_states += ecs.states();
    stats.ecs += ecs.members.len();
    stats.residual = stats.residual.max(last_res);
    stats.gap = Some(stats.gap.unwrap_or(0.0).max(g));
    BlockReport {
        lower,
        upper,
        ec_states: ecs.states(),
        residual: last_res,
        gap: g,
        fallback: !certified,
    }
}

/// max over the block's non-terminal states of U − L.
fn gap<B: Bellman>(m: &B, range: &Range<usize>, lo: &[f64], hi: &[f64]) -> f64 {
    let mut g = 0.0f64;
    for st in range.clone() {
        if m.terminal(st).is_none() {
            debug_assert!(hi[st] >= lo[st], "state {st}: U {} < L {}", hi[st], lo[st]);
            g = g.max(hi[st] - lo[st]);
        }
    }
    g
}

/// One Jacobi sweep of the lower iteration over the block (backups rounded down, values never
/// decrease), then each MEC lifted to its largest value. Returns the largest change.
fn lower_sweep<B: Bellman>(
    m: &B,
    cb: &Compiled,
    range: &Range<usize>,
    lo: &mut [f64],
    next: &mut [f64],
    ecs: &EndComponents,
) -> f64 {
    let v = &lo[range.clone()];
    next.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(ci, out)| {
            for (j, o) in out.iter_mut().enumerate() {
                let i = ci * CHUNK + j;
                *o = match m.terminal(range.start + i) {
                    Some(t) => t,
                    None => cb
                        .state_acts(i)
                        .filter_map(|a| cb.act(a, v, &cb.r_lo, v[i]).ratio_lo())
                        .fold(v[i], f64::max)
                        .min(1.0),
                };
            }
        });
    for mem in &ecs.members {
        let top = mem.iter().map(|&i| next[i as usize]).fold(0.0, f64::max);
        for &i in mem {
            next[i as usize] = top;
        }
    }
    let mut res = 0.0f64;
    for (o, &x) in lo[range.clone()].iter_mut().zip(next.iter()) {
        res = res.max(x - *o);
        *o = x;
    }
    res
}

/// One upper sweep: checks Φ(U) ≤ U on every state of the block (true if it holds, with the
/// rounding bounds of [`Act`]) and writes the tightened min(U, Ψ(U)) to `next`, MECs deflated
/// to their best exit (their staying actions are left out; U is constant on each MEC).
fn upper_sweep<B: Bellman>(
    m: &B,
    cb: &Compiled,
    range: &Range<usize>,
    hi: &[f64],
    next: &mut [f64],
    ecs: &EndComponents,
) -> bool {
    let v = &hi[range.clone()];
    let ok = next
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(ci, out)| {
            let mut ok = true;
            for (j, o) in out.iter_mut().enumerate() {
                let i = ci * CHUNK + j;
                if let Some(t) = m.terminal(range.start + i) {
                    *o = t;
                    continue;
                }
                let u = v[i];
                let stay = ecs.stay[i];
                let mut y = 0.0f64;
                for (a, j) in cb.state_acts(i).enumerate() {
                    let act = cb.act(j, v, &cb.r_hi, u);
                    let x = act.ratio_hi();
                    ok &= u >= 1.0 || act.uniform || x.is_none_or(|x| x <= u);
                    if stay & (1 << a) == 0
                        && let Some(x) = x
                    {
                        y = y.max(x);
                    }
                }
                *o = u.min(y);
            }
            ok
        })
        .reduce(|| true, |a, b| a && b);
    for mem in &ecs.members {
        let top = mem.iter().map(|&i| next[i as usize]).fold(0.0, f64::max);
        let u = hi[range.start + mem[0] as usize];
        for &i in mem {
            next[i as usize] = u.min(top);
        }
    }
    ok
}

/// One block's transitions, compiled once before its sweeps: the successors outside the
/// block's non-terminal states (terminal states, blocks solved before) have final values, so
/// each action keeps their sums against L and U as constants and lists only the successors
/// whose values still change (local indices). A sweep is then a sparse product over those.
#[derive(Default)]
struct Compiled {
    /// Per local state, its actions `acts[i]..acts[i + 1]` (none for a terminal state).
    acts: Vec<u32>,
    /// Per action: Σ T over the successors other than the state (collided mass included),
    /// the constant parts of Σ T·L and Σ T·U, the number of products summed, and the common U
    /// of the constant successors (+∞: there are none; NaN: they differ or some mass collides).
    m: Vec<f64>,
    r_lo: Vec<f64>,
    r_hi: Vec<f64>,
    terms: Vec<u32>,
    uni_hi: Vec<f64>,
    /// Per action, its changing successors `to[ent[j]..ent[j + 1]]` with probabilities `w`.
    ent: Vec<u32>,
    to: Vec<u32>,
    w: Vec<f64>,
}

impl Compiled {
    fn new<B: Bellman>(m: &B, range: &Range<usize>, lo: &[f64], hi: &[f64]) -> Self {
        let parts: Vec<Compiled> = (0..range.len().div_ceil(CHUNK))
            .into_par_iter()
            .map_init(
                || (B::Scratch::default(), Transitions::default()),
                |(sc, tr), ci| {
                    let mut out = Compiled::default();
                    out.acts.push(0);
                    out.ent.push(0);
                    let end = (range.start + (ci + 1) * CHUNK).min(range.end);
                    for st in range.start + ci * CHUNK..end {
                        if m.terminal(st).is_none() {
                            m.transitions(st, sc, tr);
                            out.push_state(m, st, range, tr, lo, hi);
                        }
                        out.acts.push(out.m.len() as u32);
                    }
                    out
                },
            )
            .collect();
        let mut c = Compiled::default();
        c.acts.push(0);
        c.ent.push(0);
        for p in parts {
            let (a0, e0) = (c.m.len() as u32, c.to.len() as u32);
            c.acts.extend(p.acts[1..].iter().map(|&x| x + a0));
            c.ent.extend(p.ent[1..].iter().map(|&x| x + e0));
            c.m.extend(p.m);
            c.r_lo.extend(p.r_lo);
            c.r_hi.extend(p.r_hi);
            c.terms.extend(p.terms);
            c.uni_hi.extend(p.uni_hi);
            c.to.extend(p.to);
            c.w.extend(p.w);
        }
        c
    }

    fn push_state<B: Bellman>(
        &mut self,
        m: &B,
        st: usize,
        range: &Range<usize>,
        tr: &mut Transitions,
        lo: &[f64],
        hi: &[f64],
    ) {
        let mut from = 0;
        for &(end, collided, terms) in &tr.acts {
            let succ = &mut tr.succ[from..end];
            from = end;
            succ.sort_unstable_by_key(|x| x.0);
            let (mut mass, mut r_lo, mut r_hi) = (collided, 0.0, 0.0);
            let mut uni = if collided > 0.0 {
                f64::NAN
            } else {
                f64::INFINITY
            };
            let mut k = 0;
            while k < succ.len() {
                let t = succ[k].0;
                let mut w = 0.0;
                while k < succ.len() && succ[k].0 == t {
                    w += succ[k].1;
                    k += 1;
                }
                if t == st {
                    continue;
                }
                mass += w;
                if range.contains(&t) && m.terminal(t).is_none() {
                    self.to.push((t - range.start) as u32);
                    self.w.push(w);
                } else {
                    r_lo += w * lo[t];
                    r_hi += w * hi[t];
                    if uni == f64::INFINITY {
                        uni = hi[t];
                    } else if uni != hi[t] {
                        uni = f64::NAN;
                    }
                }
            }
            self.m.push(mass);
            self.r_lo.push(r_lo);
            self.r_hi.push(r_hi);
            self.terms.push(terms);
            self.uni_hi.push(uni);
            self.ent.push(self.to.len() as u32);
        }
    }

    /// Action j summed against the values `v` of the block (local indices), its constant part
    /// from `r_const`; `uniform` when every successor other than the state has value `own`.
    fn act(&self, j: usize, v: &[f64], r_const: &[f64], own: f64) -> Act {
        let (a, b) = (self.ent[j] as usize, self.ent[j + 1] as usize);
        let mut r = r_const[j];
        let mut uniform = self.uni_hi[j] == f64::INFINITY || self.uni_hi[j] == own;
        for (&t, &w) in self.to[a..b].iter().zip(&self.w[a..b]) {
            let x = v[t as usize];
            r += w * x;
            uniform &= x == own;
        }
        Act {
            r,
            m: self.m[j],
            p: 0.0,
            terms: self.terms[j],
            uniform,
        }
    }

    fn state_acts(&self, i: usize) -> Range<usize> {
        self.acts[i] as usize..self.acts[i + 1] as usize
    }
}

/// Per-state scratch of the factorized model: its successor lists and a cache of the car ×
/// pedestrian sums per (ego successor, collision mask).
#[derive(Default)]
pub struct ModelScratch {
    sc: Scratch,
    cache: Vec<(usize, u16, bool, Cell)>,
}

#[derive(Clone, Copy, Default)]
struct Cell {
    r: f64,
    m: f64,
    p: f64,
    terms: u32,
    uniform: bool,
}

impl Bellman for Model {
    type Scratch = ModelScratch;

    fn n_states(&self) -> usize {
        self.grid.n_states()
    }

    fn terminal(&self, st: usize) -> Option<f64> {
        self.terminal_value(st)
    }

    /// The sums of `Model::q_parts` (same order, so r is bit-identical), plus the non-self mass
    /// summed directly (not 1 − p, which cancels when p is close to 1).
    fn acts(&self, st: usize, v: &[f64], ws: &mut ModelScratch, out: &mut Vec<Act>) {
        let sc = &mut ws.sc;
        self.successors(st, sc);
        let g = &self.grid;
        ws.cache.clear();
        out.clear();
        let vs = v[st];
        let n_out = sc.car_split.len() - 1;
        for a in 0..4 {
            let mask = (sc.swept >> (3 * a)) & 0b111;
            let mut act = Act {
                uniform: true,
                ..Act::default()
            };
            let go = sc.go[a];
            for &(e, we) in &sc.ego[a] {
                let cell = match ws
                    .cache
                    .iter()
                    .find(|(k, mk, g, _)| *k == e && *mk == mask && *g == go)
                {
                    Some(&(_, _, _, c)) => c,
                    None => {
                        let mut c = Cell {
                            uniform: true,
                            ..Cell::default()
                        };
                        let base = e * g.n_car;
                        for k in 0..n_out {
                            let outcome = &sc.car[sc.car_split[k]..sc.car_split[k + 1]];
                            if mask & (1 << k) != 0 {
                                // This outcome collides on the way.
                                let pm: f64 = sc.ped_of(a).iter().map(|x| x.1).sum();
                                for &(_, wc) in outcome {
                                    c.m += wc * pm;
                                    c.terms += 1;
                                }
                                c.uniform = false;
                                continue;
                            }
                            for &(cc, wc) in outcome {
                                let row = (base + cc) * g.n_ped;
                                for &(p, wp) in sc.ped_of(a) {
                                    let t = row + p;
                                    if t == st {
                                        c.p += wc * wp;
                                    } else {
                                        let x = v[t];
                                        c.r += wc * wp * x;
                                        c.m += wc * wp;
                                        c.uniform &= x == vs;
                                    }
                                    c.terms += 1;
                                }
                            }
                        }
                        ws.cache.push((e, mask, go, c));
                        c
                    }
                };
                act.r += we * cell.r;
                act.m += we * cell.m;
                act.p += we * cell.p;
                act.terms += cell.terms + 2;
                act.uniform &= cell.uniform;
            }
            out.push(act);
        }
    }

    /// The products of [`Bellman::acts`]: ego weight × (car weight × pedestrian weight).
    fn transitions(&self, st: usize, ws: &mut ModelScratch, out: &mut Transitions) {
        let sc = &mut ws.sc;
        self.successors(st, sc);
        let g = &self.grid;
        out.clear();
        let n_out = sc.car_split.len() - 1;
        for a in 0..4 {
            let mask = (sc.swept >> (3 * a)) & 0b111;
            let (mut collided, mut terms) = (0.0, 0u32);
            for &(e, we) in &sc.ego[a] {
                let base = e * g.n_car;
                for k in 0..n_out {
                    let outcome = &sc.car[sc.car_split[k]..sc.car_split[k + 1]];
                    if mask & (1 << k) != 0 {
                        let pm: f64 = sc.ped_of(a).iter().map(|x| x.1).sum();
                        for &(_, wc) in outcome {
                            collided += we * (wc * pm);
                            terms += 1;
                        }
                        continue;
                    }
                    for &(cc, wc) in outcome {
                        let row = (base + cc) * g.n_ped;
                        for &(p, wp) in sc.ped_of(a) {
                            out.succ.push((row + p, we * (wc * wp)));
                            terms += 1;
                        }
                    }
                }
                terms += 2;
            }
            out.end_action(collided, terms);
        }
    }

    fn stay_groups(
        &self,
        st: usize,
        block: &Range<usize>,
        ws: &mut ModelScratch,
        out: &mut Vec<(u32, Vec<usize>)>,
    ) {
        out.clear();
        if self.terminal_value(st).is_some() {
            return;
        }
        let g = &self.grid;
        let sc = &mut ws.sc;
        let in_block = |e: usize| block.contains(&g.state(e, 0, 0));
        let keeps = |sc: &Scratch, a: usize| sc.ego[a].iter().all(|&(e, _)| in_block(e));
        self.successors(st, sc);
        let n_out = sc.car_split.len() - 1;
        let mut firsts: Vec<usize> = Vec::new();
        for a in 0..4 {
            let mask = (sc.swept >> (3 * a)) & 0b111;
            if (0..n_out).any(|k| mask & (1 << k) != 0) || !keeps(sc, a) {
                continue;
            }
            if let Some(i) = firsts
                .iter()
                .position(|&b| sc.ego[b] == sc.ego[a] && sc.go[b] == sc.go[a])
            {
                out[i].0 |= 1 << a;
                continue;
            }
            let peds = sc.ped_of(a);
            let mut succ = Vec::with_capacity(sc.ego[a].len() * sc.car.len() * peds.len());
            for &(e, _) in &sc.ego[a] {
                for &(c, _) in &sc.car {
                    for &(p, _) in peds {
                        succ.push(g.state(e, c, p));
                    }
                }
            }
            succ.sort_unstable();
            succ.dedup();
            firsts.push(a);
            out.push((1 << a, succ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tarjan_finds_cycles() {
        // 0 → 1 → 2 → 0, 2 → 3, 3 → 3; 4 isolated (not a node).
        let offs = [0, 1, 2, 4, 5, 5];
        let adj = [1, 2, 0, 3, 3];
        let node = [true, true, true, true, false];
        let c = tarjan(&offs, &adj, &node);
        assert_eq!(c[0], c[1]);
        assert_eq!(c[1], c[2]);
        assert_ne!(c[2], c[3]);
        assert_eq!(c[4], NONE);
    }

    #[test]
    fn act_bounds_bracket_the_ratio() {
        let a = Act {
            r: 0.3,
            m: 0.4,
            p: 0.6,
            terms: 10,
            uniform: false,
        };
        let (l, h) = (a.ratio_lo().unwrap(), a.ratio_hi().unwrap());
        assert!(l < 0.75 && 0.75 < h && h - l < 1e-13);
        assert!(a.q_lo(0.75) <= 0.75 && a.q_lo(0.75) > 0.75 - 1e-13);
        let pure = Act { m: 0.0, ..a };
        assert!(pure.ratio_lo().is_none() && pure.ratio_hi().is_none());
    }
}
