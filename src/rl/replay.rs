//! Experience replay: a ring buffer with uniform sampling, or proportional prioritized replay
//! (Schaul et al. 2016) on a sum tree.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::features::N_FEATURES;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub s: [f32; N_FEATURES],
    pub a: u8,
    pub r: f32,
    pub s2: [f32; N_FEATURES],
    /// Terminal (goal or collision); a timeout is a truncation and bootstraps.
    pub done: bool,
    /// Actions allowed in s2 (all for plain RL, A_safe for masked training).
    pub mask2: [bool; 4],
}

/// Prioritized-replay settings (the original's buffer defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PerParams {
    pub alpha: f64,
    pub beta: f64,
    pub eps: f64,
}

impl Default for PerParams {
    fn default() -> Self {
        PerParams {
            alpha: 0.6,
            beta: 0.4,
            eps: 1e-3,
        }
    }
}

pub struct Replay {
    cap: usize,
    data: Vec<Transition>,
    next: usize,
    per: Option<(PerParams, SumTree)>,
    max_prio: f64,
}

impl Replay {
    pub fn new(cap: usize, per: Option<PerParams>) -> Self {
        let cap = cap.max(1);
        Replay {
            cap,
            data: Vec::with_capacity(cap.min(1 << 20)),
            next: 0,
            per: per.map(|p| (p, SumTree::new(cap))),
            max_prio: 1.0,
        }
    }

    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn push(&mut self, t: Transition) {
        let i = self.next;
        if self.data.len() < self.cap {
            self.data.push(t);
        } else {
            self.data[i] = t;
        }
        if let Some((_, tree)) = &mut self.per {
            tree.set(i, self.max_prio);
        }
        self.next = (i + 1) % self.cap;
    }

    /// Samples `n` indices into `idx` and their importance weights into `w` (all 1 when
    /// uniform; (N·P(i))^(−β) / max_j (N·P(j))^(−β) when prioritized).
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng, idx: &mut Vec<usize>, w: &mut Vec<f32>) {
        idx.clear();
        w.clear();
        let len = self.data.len();
        match &self.per {
            None => {
                for _ in 0..n {
                    idx.push(rng.random_range(0..len));
                    w.push(1.0);
                }
            }
            Some((pp, tree)) => {
                let total = tree.total();
                let seg = total / n as f64;
                let mut raw = Vec::with_capacity(n);
                for k in 0..n {
                    let u = (k as f64 + rng.random::<f64>()) * seg;
                    let i = tree.find(u.min(total * (1.0 - 1e-12))).min(len - 1);
                    idx.push(i);
                    let p = tree.get(i) / total;
                    raw.push((len as f64 * p).powf(-pp.beta));
                }
                let mx = raw.iter().cloned().fold(f64::MIN, f64::max);
                w.extend(raw.iter().map(|x| (x / mx) as f32));
            }
        }
    }

    pub fn get(&self, i: usize) -> &Transition {
        &self.data[i]
    }

    /// New priorities from the absolute TD errors (prioritized replay only).
    pub fn update(&mut self, idx: &[usize], td_abs: &[f32]) {
        if let Some((pp, tree)) = &mut self.per {
            for (&i, &e) in idx.iter().zip(td_abs) {
                let p = (f64::from(e) + pp.eps).powf(pp.alpha);
                self.max_prio = self.max_prio.max(p);
                tree.set(i, p);
            }
        }
    }
}

/// A binary sum tree over `cap` leaves.
struct SumTree {
    size: usize,
    tree: Vec<f64>,
}

impl SumTree {
    fn new(cap: usize) -> Self {
        let size = cap.next_power_of_two();
        SumTree {
            size,
            tree: vec![0.0; 2 * size],
        }
    }

    fn total(&self) -> f64 {
        self.tree[1]
    }

    fn get(&self, i: usize) -> f64 {
        self.tree[self.size + i]
    }

    fn set(&mut self, i: usize, p: f64) {
        let mut k = self.size + i;
        self.tree[k] = p;
        while k > 1 {
            k /= 2;
            self.tree[k] = self.tree[2 * k] + self.tree[2 * k + 1];
        }
    }

    /// The leaf whose cumulative range contains `u`.
    fn find(&self, mut u: f64) -> usize {
        let mut k = 1;
        while k < self.size {
            let l = 2 * k;
            if u < self.tree[l] {
                k = l;
            } else {
                u -= self.tree[l];
                k = l + 1;
            }
        }
        k - self.size
    }
}
