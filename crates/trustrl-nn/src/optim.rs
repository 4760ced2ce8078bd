//! Optimizers and parameter utilities over flat slices: Adam (Kingma & Ba 2015), global-norm
//! gradient clipping, hard and Polyak target updates.

use crate::team::{Shared, Team};
use crate::Float;

/// Most blocks a parameter vector is cut into by the split passes below.
const MAX_BLOCKS: usize = 64;

/// The fixed blocks `(length, count)` that `n` parameters are cut into: at least 4,096 each (a
/// few microseconds of work), at most [`MAX_BLOCKS`]. They depend on `n` alone, so a pass split
/// by blocks over any number of threads computes the same values.
fn blocks(n: usize) -> (usize, usize) {
    let len = n.div_ceil(MAX_BLOCKS).max(4096).next_multiple_of(8);
    (len, n.div_ceil(len).max(1))
}

/// Runs `f(lo, hi)` over the blocks of `n` elements: with a team and several blocks, each thread
/// takes a contiguous run of whole blocks; else all at once here.
fn over_blocks(team: Option<&Team>, n: usize, f: &(dyn Fn(usize, usize) + Sync)) {
    let (len, count) = blocks(n);
    match team.filter(|t| t.threads() > 1 && count > 1) {
        Some(team) => {
            let parts = team.threads().min(count);
            team.run(&|p| {
                if p < parts {
                    let (b0, b1) = (count * p / parts, count * (p + 1) / parts);
                    f(b0 * len, (b1 * len).min(n));
                }
            });
        }
        None => f(0, n),
    }
}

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
        self.step_on(None, params, grads)
    }

    /// [`Adam::step`] with the parameters split in blocks over `team` (bitwise the same result).
    pub fn step_on(&mut self, team: Option<&Team>, params: &mut [T], grads: &[T]) {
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
        let n = params.len().min(grads.len()).min(self.m.len()).min(self.v.len());
        let (pp, mp, vp) = (Shared(params.as_mut_ptr()), Shared(self.m.as_mut_ptr()), Shared(self.v.as_mut_ptr()));
        over_blocks(team, n, &|lo, hi| {
            // SAFETY: each call gets its own range [lo, hi) of the n elements all four slices hold.
            let (params, m, v) = unsafe {
                (
                    std::slice::from_raw_parts_mut(pp.get().add(lo), hi - lo),
                    std::slice::from_raw_parts_mut(mp.get().add(lo), hi - lo),
                    std::slice::from_raw_parts_mut(vp.get().add(lo), hi - lo),
                )
            };
            let grads = &grads[lo..hi];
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
        });
    }
}

/// Global L2 norm of `grads`.
pub fn grad_norm<T: Float>(grads: &[T]) -> f64 {
    grad_norm_on(None, grads)
}

/// [`grad_norm`] with the blocks summed over `team`'s threads. Each block is summed with eight
/// partial sums (the loop vectorizes; one serial sum is bound by the add latency), and the block
/// sums are added in order: the result depends on the values alone, not on the threads.
pub fn grad_norm_on<T: Float>(team: Option<&Team>, grads: &[T]) -> f64 {
    let (len, count) = blocks(grads.len());
    let mut sums = [0.0f64; MAX_BLOCKS];
    let out = Shared(sums.as_mut_ptr());
    over_blocks(team, grads.len(), &|lo, hi| {
        for (i, block) in grads[lo..hi].chunks(len).enumerate() {
            // SAFETY: block `lo / len + i` is this call's alone, and below MAX_BLOCKS.
            unsafe { *out.get().add(lo / len + i) = sum_squares(block) };
        }
    });
    sums[..count].iter().sum::<f64>().sqrt()
}

fn sum_squares<T: Float>(grads: &[T]) -> f64 {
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
            ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
        },
    )
}

/// Scales `grads` so that their global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_grad_norm<T: Float>(grads: &mut [T], max_norm: f64) -> f64 {
    clip_grad_norm_on(None, grads, max_norm)
}

/// [`clip_grad_norm`] split in blocks over `team` (bitwise the same result).
pub fn clip_grad_norm_on<T: Float>(team: Option<&Team>, grads: &mut [T], max_norm: f64) -> f64 {
    let norm = grad_norm_on(team, grads);
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let c = T::from_f64(coef);
        let g = Shared(grads.as_mut_ptr());
        over_blocks(team, grads.len(), &|lo, hi| {
            // SAFETY: each call gets its own range of `grads`.
            let grads = unsafe { std::slice::from_raw_parts_mut(g.get().add(lo), hi - lo) };
            crate::float::wide(
                #[inline(always)]
                || grads.iter_mut().for_each(|g| *g *= c),
            )
        });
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
