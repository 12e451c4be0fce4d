//! Adam (Kingma & Ba) on flat f32 parameter slices, shared by the Q-network and the LSTMs.

#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// Global-norm gradient clipping (none when infinite).
    pub clip: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    pub fn new(n: usize, lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            clip: f32::INFINITY,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    pub fn with_clip(mut self, clip: f32) -> Self {
        self.clip = clip;
        self
    }

    /// One update of `params` with `grad`, clipped to norm `clip` first; a non-finite
    /// gradient is skipped.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        let k = if self.clip.is_finite() {
            let norm = grad.iter().map(|g| g * g).sum::<f32>().sqrt();
            if !norm.is_finite() {
                return;
            }
            if norm > self.clip {
                self.clip / norm
            } else {
                1.0
            }
        } else {
            1.0
        };
        self.t += 1;
        let b1t = 1.0 - self.beta1.powi(self.t);
        let b2t = 1.0 - self.beta2.powi(self.t);
        for ((p, g), (m, v)) in params
            .iter_mut()
            .zip(grad)
            .zip(self.m.iter_mut().zip(self.v.iter_mut()))
        {
            let g = g * k;
            *m = self.beta1 * *m + (1.0 - self.beta1) * g;
            *v = self.beta2 * *v + (1.0 - self.beta2) * g * g;
            *p -= self.lr * (*m / b1t) / ((*v / b2t).sqrt() + self.eps);
        }
    }
}
