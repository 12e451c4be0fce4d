//! A hand-written LSTM with a dense head: forward step, full back-propagation through time on
//! one sequence, and Adam, on flat slices (shared/reference/deps-notes.md §A: 3–4× faster than
//! candle here and no heavy dependency). Generic over the float type so that the gradient can be
//! checked in f64 by finite differences; the models are trained and stored in f32.
//!
//! Architecture: `LSTM(inputs, H)` → `Dense(H, D, relu)` → `Dense(D, outputs)`, linear output
//! (the original's: LSTM(128) → Dense 64 relu → linear). Gate order i, f, g, o; the forget-gate
//! bias starts at 1. `tanh` is computed as 2σ(2x) − 1 (libm's tanhf is ~6× slower than expf).
//!
//! Loss ([`masked_loss`]): per step, the mean squared error over the state outputs (all but the
//! last), zeroed when the target entity is absent, plus the binary cross-entropy of the last
//! output read as a presence logit; averaged over the steps of the sequence. A network with
//! several entity slots ([`Sequence::slots`], the joint car + pedestrian model) has one such
//! block of outputs per slot, each masked by its own entity's presence; the step's loss is the
//! sum over the blocks ([`slot_loss`]).

#![allow(clippy::needless_range_loop)] // index loops over parallel arrays read best here

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// The float operations the network needs (f32 for use, f64 for the gradient check).
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Send
    + Sync
    + std::fmt::Debug
    + 'static
{
    fn of(x: f64) -> Self;
    fn f64(self) -> f64;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
}

impl Real for f32 {
    fn of(x: f64) -> Self {
        x as f32
    }
    fn f64(self) -> f64 {
        f64::from(self)
    }
    fn exp(self) -> Self {
        f32::exp(self)
    }
    fn ln(self) -> Self {
        f32::ln(self)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
}

impl Real for f64 {
    fn of(x: f64) -> Self {
        x
    }
    fn f64(self) -> f64 {
        self
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn ln(self) -> Self {
        f64::ln(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

#[inline]
pub fn sigmoid<R: Real>(x: R) -> R {
    R::of(1.0) / (R::of(1.0) + (-x).exp())
}

#[inline]
pub fn tanh<R: Real>(x: R) -> R {
    R::of(2.0) * sigmoid(R::of(2.0) * x) - R::of(1.0)
}

/// Dot product with eight partial sums, so that it vectorises (a single running sum cannot be
/// reordered by the compiler).
#[inline]
fn dot<R: Real>(a: &[R], b: &[R]) -> R {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [R::default(); 8];
    let mut ca = a.chunks_exact(8);
    let mut cb = b.chunks_exact(8);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = R::default();
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += *x * *y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + s
}

#[inline]
fn axpy<R: Real>(alpha: R, x: &[R], y: &mut [R]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * *xi;
    }
}

/// Sizes of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shape {
    pub inputs: usize,
    pub hidden: usize,
    pub dense: usize,
    pub outputs: usize,
}

impl Shape {
    /// Number of parameters.
    pub fn len(&self) -> usize {
        let (i, h, d, o) = (self.inputs, self.hidden, self.dense, self.outputs);
        4 * h * i + 4 * h * h + 4 * h + d * h + d + o * d + o
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn offsets(&self) -> [usize; 8] {
        let (i, h, d, o) = (self.inputs, self.hidden, self.dense, self.outputs);
        let wx = 0;
        let wh = wx + 4 * h * i;
        let b = wh + 4 * h * h;
        let w1 = b + 4 * h;
        let b1 = w1 + d * h;
        let w2 = b1 + d;
        let b2 = w2 + o * d;
        [wx, wh, b, w1, b1, w2, b2, b2 + o]
    }
}

/// The parameters, flat: Wx (4H×I), Wh (4H×H), b (4H), W1 (D×H), b1 (D), W2 (O×D), b2 (O).
#[derive(Debug, Clone, PartialEq)]
pub struct Lstm<R> {
    pub shape: Shape,
    pub params: Vec<R>,
}

/// Views of the parameter blocks.
struct Blocks<'a, R> {
    wx: &'a [R],
    wh: &'a [R],
    b: &'a [R],
    w1: &'a [R],
    b1: &'a [R],
    w2: &'a [R],
    b2: &'a [R],
}

fn blocks<'a, R>(shape: &Shape, p: &'a [R]) -> Blocks<'a, R> {
    let o = shape.offsets();
    Blocks {
        wx: &p[o[0]..o[1]],
        wh: &p[o[1]..o[2]],
        b: &p[o[2]..o[3]],
        w1: &p[o[3]..o[4]],
        b1: &p[o[4]..o[5]],
        w2: &p[o[5]..o[6]],
        b2: &p[o[6]..o[7]],
    }
}

/// Recurrent state of one network: h and c.
#[derive(Debug, Clone, PartialEq)]
pub struct State<R> {
    pub h: Vec<R>,
    pub c: Vec<R>,
}

/// Scratch buffers of a forward step.
#[derive(Debug, Clone, Default)]
pub struct Scratch<R> {
    gates: Vec<R>,
    a1: Vec<R>,
}

impl<R: Real> Lstm<R> {
    /// Uniform(±1/√H) weights, zero biases except the forget gate's (1).
    pub fn init(shape: Shape, rng: &mut ChaCha8Rng) -> Self {
        let mut params = vec![R::default(); shape.len()];
        let o = shape.offsets();
        let h = shape.hidden;
        let k = 1.0 / (h as f64).sqrt();
        for p in &mut params[o[0]..o[2]] {
            *p = R::of(rng.random_range(-k..k));
        }
        for p in &mut params[o[2] + h..o[2] + 2 * h] {
            *p = R::of(1.0);
        }
        let k1 = (2.0 / h as f64).sqrt();
        for p in &mut params[o[3]..o[4]] {
            *p = R::of(rng.random_range(-k1..k1));
        }
        let k2 = 1.0 / (shape.dense as f64).sqrt();
        for p in &mut params[o[5]..o[6]] {
            *p = R::of(rng.random_range(-k2..k2));
        }
        Lstm { shape, params }
    }

    pub fn zero_state(&self) -> State<R> {
        State {
            h: vec![R::default(); self.shape.hidden],
            c: vec![R::default(); self.shape.hidden],
        }
    }

    /// One step: updates `state` with input `x` and writes the outputs to `y`.
    pub fn step(&self, x: &[R], state: &mut State<R>, sc: &mut Scratch<R>, y: &mut [R]) {
        let s = &self.shape;
        let (ni, h) = (s.inputs, s.hidden);
        let bl = blocks(s, &self.params);
        sc.gates.resize(4 * h, R::default());
        for r in 0..4 * h {
            sc.gates[r] = bl.b[r]
                + dot(&bl.wx[r * ni..(r + 1) * ni], x)
                + dot(&bl.wh[r * h..(r + 1) * h], &state.h);
        }
        for j in 0..h {
            let i = sigmoid(sc.gates[j]);
            let f = sigmoid(sc.gates[h + j]);
            let g = tanh(sc.gates[2 * h + j]);
            let o = sigmoid(sc.gates[3 * h + j]);
            state.c[j] = f * state.c[j] + i * g;
            state.h[j] = o * tanh(state.c[j]);
        }
        head(s, &bl, &state.h, &mut sc.a1, y);
    }
}

/// Dense(H, D, relu) → Dense(D, O).
fn head<R: Real>(s: &Shape, bl: &Blocks<'_, R>, h: &[R], a1: &mut Vec<R>, y: &mut [R]) {
    let (nh, d) = (s.hidden, s.dense);
    a1.resize(d, R::default());
    for r in 0..d {
        let z = bl.b1[r] + dot(&bl.w1[r * nh..(r + 1) * nh], h);
        a1[r] = if z > R::default() { z } else { R::default() };
    }
    for r in 0..s.outputs {
        y[r] = bl.b2[r] + dot(&bl.w2[r * d..(r + 1) * d], a1);
    }
}

/// One training sequence: `inputs` and `targets` are T×I and T×O row-major; the outputs are
/// `slots` equal blocks, one per target entity, and `present[t * slots + j]` says whether the
/// entity of slot j exists at step t (its state errors are masked otherwise).
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence<R> {
    pub inputs: Vec<R>,
    pub targets: Vec<R>,
    pub present: Vec<bool>,
    pub slots: usize,
}

impl<R> Sequence<R> {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.present.len() / self.slots.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.present.is_empty()
    }
}

/// The masked loss of one step's outputs and its gradient (added to `dy` if given).
pub fn masked_loss<R: Real>(
    y: &[R],
    target: &[R],
    present: bool,
    scale: R,
    dy: Option<&mut [R]>,
) -> R {
    let n = y.len() - 1;
    let mut loss = R::default();
    let p = sigmoid(y[n]);
    let tp = target[n];
    let eps = R::of(1e-7);
    loss += -(tp * (p + eps).ln() + (R::of(1.0) - tp) * (R::of(1.0) - p + eps).ln());
    let inv_n = R::of(1.0 / n as f64);
    if present {
        for j in 0..n {
            let d = y[j] - target[j];
            loss += d * d * inv_n;
        }
    }
    if let Some(dy) = dy {
        if present {
            for j in 0..n {
                dy[j] = R::of(2.0) * (y[j] - target[j]) * inv_n * scale;
            }
        } else {
            for d in dy.iter_mut().take(n) {
                *d = R::default();
            }
        }
        dy[n] = (p - tp) * scale;
    }
    loss * scale
}

/// The loss of one step's outputs made of `present.len()` equal slot blocks, each a
/// [`masked_loss`] with its own presence; the gradient is written to `dy` if given.
pub fn slot_loss<R: Real>(
    y: &[R],
    target: &[R],
    present: &[bool],
    scale: R,
    mut dy: Option<&mut [R]>,
) -> R {
    let e = present.len().max(1);
    let w = y.len() / e;
    let mut loss = R::default();
    for (j, &p) in present.iter().enumerate() {
        let r = j * w..(j + 1) * w;
        let d = dy.as_deref_mut().map(|d| &mut d[r.clone()]);
        loss += masked_loss(&y[r.clone()], &target[r], p, scale, d);
    }
    loss
}

/// Forward pass over a sequence, storing what back-propagation needs.
#[derive(Debug, Clone, Default)]
pub struct Tape<R> {
    /// Per step: activated gates (i, f, g, o) (4H), c (H), tanh c (H), h (H), relu out (D),
    /// outputs (O).
    gates: Vec<R>,
    c: Vec<R>,
    tc: Vec<R>,
    h: Vec<R>,
    a1: Vec<R>,
    y: Vec<R>,
    dgates: Vec<R>,
    dh: Vec<R>,
    dc: Vec<R>,
    dh_prev: Vec<R>,
    dy: Vec<R>,
    da1: Vec<R>,
}

impl<R: Real> Lstm<R> {
    /// Loss of the sequence (mean over its steps) and, when `grad` is given, adds the gradient
    /// of that loss to it.
    pub fn loss_and_grad(
        &self,
        seq: &Sequence<R>,
        tape: &mut Tape<R>,
        grad: Option<&mut [R]>,
    ) -> R {
        let s = self.shape;
        let (ni, h, d, no) = (s.inputs, s.hidden, s.dense, s.outputs);
        let t_len = seq.len();
        if t_len == 0 {
            return R::default();
        }
        let ns = seq.slots.max(1);
        assert!(
            no % ns == 0 && seq.present.len() == t_len * ns,
            "{no} outputs in {ns} slots"
        );
        let bl = blocks(&s, &self.params);
        tape.gates.resize(t_len * 4 * h, R::default());
        tape.c.resize(t_len * h, R::default());
        tape.tc.resize(t_len * h, R::default());
        tape.h.resize(t_len * h, R::default());
        tape.a1.resize(t_len * d, R::default());
        tape.y.resize(t_len * no, R::default());
        let zeros = vec![R::default(); h];
        let scale = R::of(1.0 / t_len as f64);
        let mut loss = R::default();
        for t in 0..t_len {
            let x = &seq.inputs[t * ni..(t + 1) * ni];
            let (hp, cp): (&[R], &[R]) = if t == 0 {
                (&zeros, &zeros)
            } else {
                (&tape.h[(t - 1) * h..t * h], &tape.c[(t - 1) * h..t * h])
            };
            let g = &mut tape.gates[t * 4 * h..(t + 1) * 4 * h];
            for r in 0..4 * h {
                g[r] = bl.b[r]
                    + dot(&bl.wx[r * ni..(r + 1) * ni], x)
                    + dot(&bl.wh[r * h..(r + 1) * h], hp);
            }
            let mut cn = vec![R::default(); h];
            let mut hn = vec![R::default(); h];
            let mut tcn = vec![R::default(); h];
            for j in 0..h {
                g[j] = sigmoid(g[j]);
                g[h + j] = sigmoid(g[h + j]);
                g[2 * h + j] = tanh(g[2 * h + j]);
                g[3 * h + j] = sigmoid(g[3 * h + j]);
                cn[j] = g[h + j] * cp[j] + g[j] * g[2 * h + j];
                tcn[j] = tanh(cn[j]);
                hn[j] = g[3 * h + j] * tcn[j];
            }
            tape.c[t * h..(t + 1) * h].copy_from_slice(&cn);
            tape.tc[t * h..(t + 1) * h].copy_from_slice(&tcn);
            tape.h[t * h..(t + 1) * h].copy_from_slice(&hn);
            let mut a1 = Vec::new();
            let y = &mut tape.y[t * no..(t + 1) * no];
            head(&s, &bl, &hn, &mut a1, y);
            tape.a1[t * d..(t + 1) * d].copy_from_slice(&a1);
            loss += slot_loss(
                y,
                &seq.targets[t * no..(t + 1) * no],
                &seq.present[t * ns..(t + 1) * ns],
                scale,
                None,
            );
        }
        let Some(grad) = grad else { return loss };

        let o = s.offsets();
        let (gwx, rest) = grad.split_at_mut(o[1]);
        let (gwh, rest) = rest.split_at_mut(o[2] - o[1]);
        let (gb, rest) = rest.split_at_mut(o[3] - o[2]);
        let (gw1, rest) = rest.split_at_mut(o[4] - o[3]);
        let (gb1, rest) = rest.split_at_mut(o[5] - o[4]);
        let (gw2, gb2) = rest.split_at_mut(o[6] - o[5]);
        tape.dh.clear();
        tape.dh.resize(h, R::default());
        tape.dc.clear();
        tape.dc.resize(h, R::default());
        tape.dgates.resize(4 * h, R::default());
        tape.dh_prev.resize(h, R::default());
        tape.dy.resize(no, R::default());
        tape.da1.resize(d, R::default());
        for t in (0..t_len).rev() {
            let y = &tape.y[t * no..(t + 1) * no];
            slot_loss(
                y,
                &seq.targets[t * no..(t + 1) * no],
                &seq.present[t * ns..(t + 1) * ns],
                scale,
                Some(&mut tape.dy),
            );
            let a1 = &tape.a1[t * d..(t + 1) * d];
            let ht = &tape.h[t * h..(t + 1) * h];
            // Head.
            for v in tape.da1.iter_mut() {
                *v = R::default();
            }
            for r in 0..no {
                let dyr = tape.dy[r];
                gb2[r] += dyr;
                axpy(dyr, a1, &mut gw2[r * d..(r + 1) * d]);
                axpy(dyr, &bl.w2[r * d..(r + 1) * d], &mut tape.da1);
            }
            for r in 0..d {
                if a1[r] > R::default() {
                    let dz = tape.da1[r];
                    gb1[r] += dz;
                    axpy(dz, ht, &mut gw1[r * h..(r + 1) * h]);
                    axpy(dz, &bl.w1[r * h..(r + 1) * h], &mut tape.dh);
                }
            }
            // LSTM cell.
            let g = &tape.gates[t * 4 * h..(t + 1) * 4 * h];
            let tc = &tape.tc[t * h..(t + 1) * h];
            for j in 0..h {
                let (i, f, gg, og) = (g[j], g[h + j], g[2 * h + j], g[3 * h + j]);
                let cprev = if t == 0 {
                    R::default()
                } else {
                    tape.c[(t - 1) * h + j]
                };
                let dh = tape.dh[j];
                let do_ = dh * tc[j];
                let dc = tape.dc[j] + dh * og * (R::of(1.0) - tc[j] * tc[j]);
                let one = R::of(1.0);
                tape.dgates[j] = dc * gg * i * (one - i);
                tape.dgates[h + j] = dc * cprev * f * (one - f);
                tape.dgates[2 * h + j] = dc * i * (one - gg * gg);
                tape.dgates[3 * h + j] = do_ * og * (one - og);
                tape.dc[j] = dc * f;
            }
            let x = &seq.inputs[t * ni..(t + 1) * ni];
            for v in tape.dh_prev.iter_mut() {
                *v = R::default();
            }
            for r in 0..4 * h {
                let dg = tape.dgates[r];
                gb[r] += dg;
                axpy(dg, x, &mut gwx[r * ni..(r + 1) * ni]);
                if t > 0 {
                    let hp = &tape.h[(t - 1) * h..t * h];
                    axpy(dg, hp, &mut gwh[r * h..(r + 1) * h]);
                    axpy(dg, &bl.wh[r * h..(r + 1) * h], &mut tape.dh_prev);
                }
            }
            std::mem::swap(&mut tape.dh, &mut tape.dh_prev);
        }
        loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::{Stream, rng};

    fn random_seq(shape: Shape, t: usize, slots: usize, r: &mut ChaCha8Rng) -> Sequence<f64> {
        let inputs = (0..t * shape.inputs)
            .map(|_| r.random_range(-1.0..1.0))
            .collect();
        let mut targets: Vec<f64> = (0..t * shape.outputs)
            .map(|_| r.random_range(-1.0..1.0))
            .collect();
        let present: Vec<bool> = (0..t * slots).map(|_| r.random_bool(0.6)).collect();
        let w = shape.outputs / slots;
        for (k, p) in present.iter().enumerate() {
            let (step, j) = (k / slots, k % slots);
            targets[step * shape.outputs + j * w + w - 1] = if *p { 1.0 } else { 0.0 };
        }
        Sequence {
            inputs,
            targets,
            present,
            slots,
        }
    }

    /// f64 finite differences against BPTT, every parameter block, 7 steps.
    #[test]
    fn gradient_matches_finite_differences() {
        gradient_check(
            Shape {
                inputs: 5,
                hidden: 6,
                dense: 4,
                outputs: 3,
            },
            1,
        );
    }

    /// The same with two output slots masked separately (the joint car + pedestrian model's
    /// loss).
    #[test]
    fn two_slot_gradient_matches_finite_differences() {
        gradient_check(
            Shape {
                inputs: 7,
                hidden: 6,
                dense: 4,
                outputs: 6,
            },
            2,
        );
    }

    /// The two-slot loss is the sum of each slot's masked loss.
    #[test]
    fn slot_loss_is_the_sum_of_the_blocks() {
        let y: [f64; 6] = [0.3, -0.2, 0.5, 1.0, 0.1, -0.7];
        let t: [f64; 6] = [0.1, 0.4, 1.0, -0.5, 0.2, 0.0];
        let mut dy = [0.0; 6];
        let l = slot_loss(&y, &t, &[true, false], 0.5, Some(&mut dy));
        let mut d1 = [0.0; 3];
        let mut d2 = [0.0; 3];
        let l1 = masked_loss(&y[..3], &t[..3], true, 0.5, Some(&mut d1));
        let l2 = masked_loss(&y[3..], &t[3..], false, 0.5, Some(&mut d2));
        assert!((l - l1 - l2).abs() < 1e-15);
        assert_eq!(&dy[..3], &d1);
        assert_eq!(&dy[3..], &d2);
        assert_eq!(dy[3], 0.0, "absent slot: state error masked");
    }

    fn gradient_check(shape: Shape, slots: usize) {
        let mut r = rng(3, Stream::World);
        let mut net: Lstm<f64> = Lstm::init(shape, &mut r);
        for p in &mut net.params {
            *p += r.random_range(-0.3..0.3); // break the zero biases (relu kinks, symmetry)
        }
        let seq = random_seq(shape, 7, slots, &mut r);
        let mut tape = Tape::default();
        let mut grad = vec![0.0; shape.len()];
        net.loss_and_grad(&seq, &mut tape, Some(&mut grad));
        let mut worst = 0.0f64;
        for k in 0..shape.len() {
            let e = 1e-6;
            let orig = net.params[k];
            net.params[k] = orig + e;
            let lp = net.loss_and_grad(&seq, &mut tape, None);
            net.params[k] = orig - e;
            let lm = net.loss_and_grad(&seq, &mut tape, None);
            net.params[k] = orig;
            let fd = (lp - lm) / (2.0 * e);
            let rel = (fd - grad[k]).abs() / (fd.abs() + grad[k].abs()).max(1e-6);
            // Central differences with step 1e-6 on a loss of order 1 carry a rounding error
            // of about 1e-10, which is relative 1e-4 on the smallest gradients (~1e-6).
            if (fd - grad[k]).abs() > 1e-9 {
                worst = worst.max(rel);
            }
        }
        assert!(worst < 1e-5, "worst relative gradient error {worst:e}");
    }

    /// The step-by-step forward used online gives the same outputs as the training forward.
    #[test]
    fn step_matches_tape() {
        let shape = Shape {
            inputs: 4,
            hidden: 8,
            dense: 5,
            outputs: 3,
        };
        let mut r = rng(4, Stream::World);
        let net: Lstm<f64> = Lstm::init(shape, &mut r);
        let seq = random_seq(shape, 9, 1, &mut r);
        let mut tape = Tape::default();
        net.loss_and_grad(&seq, &mut tape, None);
        let mut st = net.zero_state();
        let mut sc = Scratch::default();
        let mut y = vec![0.0; 3];
        for t in 0..9 {
            net.step(&seq.inputs[t * 4..(t + 1) * 4], &mut st, &mut sc, &mut y);
            for j in 0..3 {
                assert!((y[j] - tape.y[t * 3 + j]).abs() < 1e-12);
            }
        }
    }

    /// Adam learns a memory task: output the input of two steps ago.
    #[test]
    fn learns_a_delay() {
        let shape = Shape {
            inputs: 1,
            hidden: 12,
            dense: 8,
            outputs: 2,
        };
        let mut r = rng(5, Stream::World);
        let mut net: Lstm<f32> = Lstm::init(shape, &mut r);
        let mut adam = crate::optim::Adam::new(shape.len(), 1e-2).with_clip(1.0);
        let mut tape = Tape::default();
        let mut grad = vec![0.0f32; shape.len()];
        let mut last = 0.0;
        let mut first = None;
        for _ in 0..400 {
            let t = 20;
            let xs: Vec<f32> = (0..t).map(|_| r.random_range(-1.0..1.0)).collect();
            let mut targets = vec![0.0f32; t * 2];
            for k in 0..t {
                targets[2 * k] = if k >= 2 { xs[k - 2] } else { 0.0 };
                targets[2 * k + 1] = 1.0;
            }
            let seq = Sequence {
                inputs: xs,
                targets,
                present: vec![true; t],
                slots: 1,
            };
            grad.iter_mut().for_each(|g| *g = 0.0);
            let l = net.loss_and_grad(&seq, &mut tape, Some(&mut grad));
            first.get_or_insert(l);
            last = l;
            adam.step(&mut net.params, &grad);
        }
        assert!(last < 0.3 * first.unwrap(), "{first:?} -> {last}");
    }
}
