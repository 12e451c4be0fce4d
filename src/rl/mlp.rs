//! A hand-written multilayer perceptron on flat slices: ReLU hidden layers, a linear output
//! layer, forward for batch 1 and batch N, backward, Adam. Generic over the float type so that
//! the gradient test can run the same code in f64 (`Mlp<f64>`); the Q-network uses `Mlp<f32>`.
//!
//! Parameter layout (one flat vector): for each layer, W (in × out, row-major: the weights from
//! input i to every output are contiguous) then b (out). With this layout the forward pass and
//! the weight gradient are axpy loops over the outputs, which the compiler vectorizes, and
//! inputs that are zero (ReLU) are skipped.

use num_traits::Float;

/// The paper's Q-network shape: 12 inputs, four hidden layers of 32 ReLU units, 4 outputs.
pub const Q_LAYERS: [usize; 6] = [12, 32, 32, 32, 32, 4];

#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<T> {
    /// Layer widths, input first.
    pub sizes: Vec<usize>,
    pub params: Vec<T>,
}

/// Activations of a batched forward pass, kept for the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Tape<T> {
    /// acts[0] = input (n × sizes[0]); acts[l] = output of layer l (after ReLU for hidden
    /// layers, linear for the last).
    pub acts: Vec<Vec<T>>,
    pub n: usize,
}

/// Scratch buffers of the backward pass.
#[derive(Debug, Clone, Default)]
pub struct BackScratch<T> {
    delta: Vec<T>,
    prev: Vec<T>,
}

impl<T: Float> Mlp<T> {
    pub fn n_params(sizes: &[usize]) -> usize {
        sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// He-uniform initialisation of the weights, zero biases, from a uniform(0,1) source.
    pub fn init(sizes: &[usize], mut uniform: impl FnMut() -> f64) -> Self {
        let mut params = Vec::with_capacity(Self::n_params(sizes));
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = (6.0 / fan_in as f64).sqrt();
            for _ in 0..fan_in * fan_out {
                params.push(T::from((2.0 * uniform() - 1.0) * bound).unwrap());
            }
            params.extend(std::iter::repeat_n(T::zero(), fan_out));
        }
        Mlp {
            sizes: sizes.to_vec(),
            params,
        }
    }

    pub fn n_in(&self) -> usize {
        self.sizes[0]
    }

    pub fn n_out(&self) -> usize {
        *self.sizes.last().unwrap()
    }

    /// Offsets of (W, b) for each layer.
    fn layer(&self, l: usize) -> (usize, usize) {
        let mut off = 0;
        for w in self.sizes.windows(2).take(l) {
            off += w[0] * w[1] + w[1];
        }
        (off, off + self.sizes[l] * self.sizes[l + 1])
    }

    /// Forward pass for one input, on the stack (layers up to 64 wide; wider nets take the
    /// batched path).
    pub fn forward1(&self, x: &[T], out: &mut [T]) {
        let widest = *self.sizes.iter().max().unwrap();
        if widest > 64 {
            let mut t = Tape {
                acts: Vec::new(),
                n: 0,
            };
            self.forward(x, 1, &mut t);
            out[..self.n_out()].copy_from_slice(t.acts.last().unwrap());
            return;
        }
        let mut a = [T::zero(); 64];
        let mut b = [T::zero(); 64];
        a[..x.len()].copy_from_slice(x);
        let layers = self.sizes.len() - 1;
        let mut off = 0;
        for l in 0..layers {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let w = &self.params[off..off + ni * no];
            let bias = &self.params[off + ni * no..off + ni * no + no];
            off += ni * no + no;
            let o = &mut b[..no];
            o.copy_from_slice(bias);
            for (i, xi) in a[..ni].iter().enumerate() {
                if *xi == T::zero() {
                    continue;
                }
                for (oj, wj) in o.iter_mut().zip(&w[i * no..(i + 1) * no]) {
                    *oj = *oj + *xi * *wj;
                }
            }
            if l + 1 < layers {
                o.iter_mut().for_each(|v| *v = v.max(T::zero()));
            }
            std::mem::swap(&mut a, &mut b);
        }
        out[..self.n_out()].copy_from_slice(&a[..self.n_out()]);
    }

    /// Batched forward pass of `n` inputs (row-major, n × n_in), recording the activations.
    pub fn forward(&self, x: &[T], n: usize, tape: &mut Tape<T>) {
        let layers = self.sizes.len() - 1;
        tape.n = n;
        tape.acts.resize(layers + 1, Vec::new());
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(&x[..n * self.n_in()]);
        for l in 0..layers {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let (wo, bo) = self.layer(l);
            let w = &self.params[wo..bo];
            let bias = &self.params[bo..bo + no];
            let (lo, hi) = tape.acts.split_at_mut(l + 1);
            let input = &lo[l];
            let out = &mut hi[0];
            out.clear();
            out.resize(n * no, T::zero());
            for r in 0..n {
                let xin = &input[r * ni..(r + 1) * ni];
                let o = &mut out[r * no..(r + 1) * no];
                o.copy_from_slice(bias);
                for (i, xi) in xin.iter().enumerate() {
                    if *xi == T::zero() {
                        continue;
                    }
                    for (oj, wj) in o.iter_mut().zip(&w[i * no..(i + 1) * no]) {
                        *oj = *oj + *xi * *wj;
                    }
                }
                if l + 1 < layers {
                    o.iter_mut().for_each(|v| *v = v.max(T::zero()));
                }
            }
        }
    }

    /// Backward pass: given dL/d(output) (n × n_out) for the inputs of the last `forward`,
    /// accumulates dL/dθ into `grad` (same layout as `params`; the caller zeroes it).
    pub fn backward(&self, tape: &Tape<T>, dout: &[T], grad: &mut [T], sc: &mut BackScratch<T>) {
        let layers = self.sizes.len() - 1;
        let n = tape.n;
        sc.delta.clear();
        sc.delta.extend_from_slice(&dout[..n * self.n_out()]);
        for l in (0..layers).rev() {
            let (ni, no) = (self.sizes[l], self.sizes[l + 1]);
            let (wo, bo) = self.layer(l);
            let input = &tape.acts[l];
            // Hidden layers: delta already holds dL/d(post-ReLU); mask by the ReLU derivative.
            if l + 1 < layers {
                let out = &tape.acts[l + 1];
                for (d, o) in sc.delta.iter_mut().zip(out) {
                    if *o <= T::zero() {
                        *d = T::zero();
                    }
                }
            }
            {
                let (gw, gb) = grad[wo..bo + no].split_at_mut(bo - wo);
                for r in 0..n {
                    let d = &sc.delta[r * no..(r + 1) * no];
                    let xin = &input[r * ni..(r + 1) * ni];
                    for (g, dj) in gb.iter_mut().zip(d) {
                        *g = *g + *dj;
                    }
                    for (i, xi) in xin.iter().enumerate() {
                        if *xi == T::zero() {
                            continue;
                        }
                        for (g, dj) in gw[i * no..(i + 1) * no].iter_mut().zip(d) {
                            *g = *g + *xi * *dj;
                        }
                    }
                }
            }
            if l > 0 {
                let w = &self.params[wo..bo];
                sc.prev.clear();
                sc.prev.resize(n * ni, T::zero());
                for r in 0..n {
                    let d = &sc.delta[r * no..(r + 1) * no];
                    let p = &mut sc.prev[r * ni..(r + 1) * ni];
                    for (i, pi) in p.iter_mut().enumerate() {
                        *pi = dot(&w[i * no..(i + 1) * no], d);
                    }
                }
                std::mem::swap(&mut sc.delta, &mut sc.prev);
            }
        }
    }
}

/// Dot product with eight independent partial sums (so that it vectorizes).
fn dot<T: Float>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::zero(); 8];
    let mut ca = a.chunks_exact(8);
    let mut cb = b.chunks_exact(8);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..8 {
            acc[k] = acc[k] + x[k] * y[k];
        }
    }
    let mut s = T::zero();
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s = s + *x * *y;
    }
    acc.iter().fold(s, |s, v| s + *v)
}

impl Mlp<f32> {
    /// An f64 copy (for the gradient test).
    pub fn to_f64(&self) -> Mlp<f64> {
        Mlp {
            sizes: self.sizes.clone(),
            params: self.params.iter().map(|&p| f64::from(p)).collect(),
        }
    }
}
