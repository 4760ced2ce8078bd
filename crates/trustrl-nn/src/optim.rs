//! Optimizers and parameter utilities over flat slices: Adam (Kingma & Ba 2015), global-norm
//! gradient clipping, hard and Polyak target updates.

use crate::Float;

/// Adam with bias correction, as PyTorch's `torch.optim.Adam` (eps added to the corrected √v̂).
#[derive(Debug, Clone, PartialEq)]
pub struct Adam<T: Float> {
    /// Learning rate, default 3e-4.
    pub lr: f64,
    /// First-moment decay, default 0.9.
    pub beta1: f64,
    /// Second-moment decay, default 0.999.
    pub beta2: f64,
    /// Added to √v̂, default 1e-8 (SB3's PPO uses 1e-5).
    pub eps: f64,
    /// First and second moment estimates.
    pub m: Vec<T>,
    pub v: Vec<T>,
    /// Steps taken.
    pub t: u64,
}

impl<T: Float> Adam<T> {
    pub fn new(num_params: usize, lr: f64) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![T::ZERO; num_params],
            v: vec![T::ZERO; num_params],
            t: 0,
        }
    }
    /// One update `params -= lr · m̂ / (√v̂ + eps)`. Allocates nothing.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        self.t += 1;
        let (b1, b2) = (T::from_f64(self.beta1), T::from_f64(self.beta2));
        let (one_b1, one_b2) = (T::ONE - b1, T::ONE - b2);
        let bc1 = 1.0 - self.beta1.powi(self.t.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t.min(i32::MAX as u64) as i32);
        // PyTorch's formulation: step = lr/bc1 · m / (√v/√bc2 + eps).
        let step = T::from_f64(self.lr / bc1);
        let inv_sqrt_bc2 = T::from_f64(1.0 / bc2.sqrt());
        let eps = T::from_f64(self.eps);
        // Moments below 1e-30 are flushed to zero: parameters whose gradients vanish (dead ReLUs)
        // would otherwise decay into subnormal numbers, on which sqrt and division run an order of
        // magnitude slower. The update such a moment would make is below 1e-22.
        let tiny = T::from_f64(1e-30);
        let (m, v) = (&mut self.m, &mut self.v);
        crate::float::wide(
            #[inline(always)]
            || {
                for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
                    let m1 = b1 * *m + one_b1 * g;
                    let v1 = b2 * *v + one_b2 * g * g;
                    *m = if m1 < tiny && -m1 < tiny { T::ZERO } else { m1 };
                    *v = if v1 < tiny { T::ZERO } else { v1 };
                    *p -= step * *m / (v.sqrt() * inv_sqrt_bc2 + eps);
                }
            },
        )
    }
}

/// Global L2 norm of `grads`.
pub fn grad_norm<T: Float>(grads: &[T]) -> f64 {
    // Eight partial sums, added in a fixed order: the loop vectorizes and the result does not
    // depend on anything but the values (one serial sum is bound by the add latency).
    crate::float::wide(
        #[inline(always)]
        || {
            let mut acc = [0.0f64; 8];
            let chunks = grads.chunks_exact(8);
            let rest = chunks.remainder();
            for ch in chunks {
                for (a, g) in acc.iter_mut().zip(ch) {
                    *a += g.to_f64() * g.to_f64();
                }
            }
            for (a, g) in acc.iter_mut().zip(rest) {
                *a += g.to_f64() * g.to_f64();
            }
            let s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
            s.sqrt()
        },
    )
}

/// Scales `grads` so that their global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_grad_norm<T: Float>(grads: &mut [T], max_norm: f64) -> f64 {
    let norm = grad_norm(grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let c = T::from_f64(coef);
        crate::float::wide(
            #[inline(always)]
            || grads.iter_mut().for_each(|g| *g *= c),
        );
    }
    norm
}

/// `target ← source` (hard target-network update).
pub fn hard_update<T: Float>(target: &mut [T], source: &[T]) {
    target.copy_from_slice(source);
}

/// `target ← tau·source + (1 − tau)·target` (Polyak averaging).
pub fn polyak_update<T: Float>(target: &mut [T], source: &[T], tau: f64) {
    let (a, b) = (T::from_f64(tau), T::from_f64(1.0 - tau));
    crate::float::wide(
        #[inline(always)]
        || target.iter_mut().zip(source).for_each(|(t, &s)| *t = a * s + b * *t),
    );
}

/// RMSprop as PyTorch's `torch.optim.RMSprop` (no momentum, not centered): `v ← α·v + (1 − α)·g²`,
/// `p ← p − lr · g / (√v + eps)`. Stable-Baselines3's A2C uses it with α = 0.99, eps = 1e-5.
#[derive(Debug, Clone, PartialEq)]
pub struct RmsProp<T: Float> {
    /// Learning rate; default 1e-2 (PyTorch's).
    pub lr: f64,
    /// Smoothing constant α; default 0.99.
    pub alpha: f64,
    /// Added to √v; default 1e-8.
    pub eps: f64,
    pub v: Vec<T>,
}

impl<T: Float> RmsProp<T> {
    pub fn new(num_params: usize, lr: f64) -> Self {
        RmsProp { lr, alpha: 0.99, eps: 1e-8, v: vec![T::ZERO; num_params] }
    }
    /// One update. Allocates nothing.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        let (a, one_a) = (T::from_f64(self.alpha), T::from_f64(1.0 - self.alpha));
        let (lr, eps, tiny) = (T::from_f64(self.lr), T::from_f64(self.eps), T::from_f64(1e-30));
        let v = &mut self.v;
        crate::float::wide(
            #[inline(always)]
            || {
                for ((p, &g), v) in params.iter_mut().zip(grads).zip(v.iter_mut()) {
                    let v1 = a * *v + one_a * g * g;
                    *v = if v1 < tiny { T::ZERO } else { v1 }; // no subnormals, as in Adam
                    *p -= lr * g / (v.sqrt() + eps);
                }
            },
        )
    }
}

/// The optimizers an algorithm can be configured with.
#[derive(Debug, Clone, PartialEq)]
pub enum Optimizer<T: Float> {
    Adam(Adam<T>),
    RmsProp(RmsProp<T>),
}

impl<T: Float> Optimizer<T> {
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        match self {
            Optimizer::Adam(o) => o.step(params, grads),
            Optimizer::RmsProp(o) => o.step(params, grads),
        }
    }
    pub fn set_lr(&mut self, lr: f64) {
        match self {
            Optimizer::Adam(o) => o.lr = lr,
            Optimizer::RmsProp(o) => o.lr = lr,
        }
    }
}
