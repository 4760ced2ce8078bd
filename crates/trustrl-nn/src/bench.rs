//! The update benchmark of `trustrl bench nn`: each learner's update shape (forward, loss
//! gradient, backward, gradient clip, Adam) on one thread and on a [`Team`] of two, next to this
//! machine's one- and two-core GEMM rooflines.
//!
//! The machines this runs on are shared and their speed drifts within a minute, so every figure
//! is the median of several short slices, and the slices of the configurations compared (one and
//! two threads, an update and the roofline) alternate.

use crate::gemm::{gemm_on, GemmScratch, MatRef};
use crate::{Activation, Adam, Mlp, Team, Workspace};
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Instant;

/// What one configuration measured.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateBench {
    pub name: String,
    /// Threads the update ran on.
    pub threads: usize,
    pub batch: usize,
    pub updates_per_s: f64,
    /// Multiply-adds ×2 of the forward and backward products (input gradient of the first layer
    /// excluded), of every network the update trains or evaluates.
    pub flops_per_update: f64,
    pub gflops: f64,
}

/// Median of the values (NaN for none).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Runs each job for `slice` seconds in turn, `rounds` times, and returns each job's median rate
/// (calls per second).
pub fn alternate(jobs: &mut [&mut dyn FnMut()], rounds: usize, slice: f64) -> Vec<f64> {
    let mut rates = vec![Vec::new(); jobs.len()];
    for job in jobs.iter_mut() {
        job(); // warm-up: first-touch allocations, woken workers
    }
    for _ in 0..rounds.max(1) {
        for (job, r) in jobs.iter_mut().zip(&mut rates) {
            // The clock is read once per batch of calls: on a virtual machine one read can cost
            // a microsecond, 5 % of a small update.
            let (mut n, mut batch, t0) = (0u64, 1u64, Instant::now());
            while t0.elapsed().as_secs_f64() < slice {
                for _ in 0..batch {
                    job();
                }
                n += batch;
                batch = (batch * 2).min(64);
            }
            r.push(n as f64 / t0.elapsed().as_secs_f64());
        }
    }
    rates.into_iter().map(median).collect()
}

/// A square `n³` product with the engine's GEMM, split over `team` when given (the roofline).
pub fn gemm_job(team: Option<Arc<Team>>, n: usize) -> (impl FnMut(), f64) {
    let a = vec![0.5f32; n * n];
    let b = vec![0.25f32; n * n];
    let mut c = vec![0.0f32; n * n];
    let mut s = GemmScratch::default();
    let job = move || {
        let (a, b) = (MatRef { data: &a[..], rs: n, cs: 1 }, MatRef { data: &b[..], rs: n, cs: 1 });
        gemm_on(team.as_deref(), &mut s, n, n, n, a, b, &mut c, n, false);
    };
    (job, 2.0 * (n * n * n) as f64)
}

/// One network trained on a fixed batch: its workspace, gradients and Adam.
struct Trained {
    net: Mlp<f32>,
    ws: Workspace<f32>,
    grads: Vec<f32>,
    adam: Adam<f32>,
    dy: Vec<f32>,
}

impl Trained {
    fn new(sizes: &[usize], acts: &[Activation], batch: usize, seed: u64) -> Trained {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let mut net = Mlp::<f32>::new(sizes, acts).expect("valid sizes");
        net.init_default(&mut rng);
        Trained {
            ws: net.workspace(batch),
            grads: vec![0.0; net.num_params()],
            adam: Adam::new(net.num_params(), 1e-4),
            dy: vec![0.0; batch * net.output_dim()],
            net,
        }
    }
    /// Forward, MSE gradient toward `target`, backward, clip, Adam (split over `split`).
    fn update(&mut self, x: &[f32], target: &[f32], split: Option<&Team>) {
        let y = self.net.forward(&mut self.ws, x).expect("shapes");
        let scale = 2.0 / y.len() as f32;
        for ((d, &yv), &t) in self.dy.iter_mut().zip(y).zip(target) {
            *d = scale * (yv - t);
        }
        self.net.backward(&mut self.ws, &self.dy, Some(&mut self.grads), None).expect("shapes");
        crate::clip_grad_norm_on(split, &mut self.grads, 10.0);
        self.adam.step_on(split, &mut self.net.params, &self.grads);
    }
}

/// How an update uses its networks (each learner's shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// One network trained (its passes split over the team at large batches).
    Single,
    /// Two networks trained independently, side by side on a team (PPO's and A2C's actor and
    /// critic).
    Pair,
    /// One network trained, with a target copy evaluated on the next observations side by side
    /// (DQN).
    WithTarget,
}

/// A learner's update as a closure, on `threads` threads, and its FLOPs.
pub fn update_job(
    shape: Shape,
    sizes: &[usize],
    acts: &[Activation],
    second: Option<&[usize]>,
    batch: usize,
    threads: usize,
) -> (impl FnMut(), f64) {
    let team = (threads > 1).then(|| Team::new(threads).expect("threads start"));
    let mut a = Trained::new(sizes, acts, batch, 0);
    let mut b = Trained::new(second.unwrap_or(sizes), acts, batch, 1);
    if shape == Shape::Single || shape == Shape::WithTarget {
        a.ws.set_team(team.clone());
        b.ws.set_team(team.clone());
    }
    let x: Vec<f32> = (0..batch * sizes[0]).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let x2: Vec<f32> = x.iter().map(|v| -v).collect();
    let ta: Vec<f32> = (0..batch * a.net.output_dim()).map(|i| ((i * 104729) % 1000) as f32 / 1000.0).collect();
    let tb: Vec<f32> = (0..batch * b.net.output_dim()).map(|i| ((i * 7727) % 1000) as f32 / 1000.0).collect();
    let flops = match shape {
        Shape::Single => a.net.train_flops(batch),
        Shape::Pair => a.net.train_flops(batch) + b.net.train_flops(batch),
        Shape::WithTarget => a.net.train_flops(batch) + b.net.forward_flops(batch),
    };
    let split = move |t: &Option<Arc<Team>>| t.clone().filter(|_| batch >= crate::SPLIT_MIN_BATCH);
    let job = move || {
        let t = team.as_deref();
        match shape {
            Shape::Single => a.update(&x, &ta, split(&team).as_deref()),
            Shape::Pair => {
                let (a, b, x, ta, tb) = (&mut a, &mut b, &x, &ta, &tb);
                crate::join(t, move || a.update(x, ta, None), move || b.update(x, tb, None));
            }
            Shape::WithTarget => {
                // The trained network's forward pass and loss gradient here, the target's
                // forward pass on the other thread.
                let (aw, bw, an, bn, ady, ta) = (&mut a.ws, &mut b.ws, &a.net, &b.net, &mut a.dy, &ta);
                let (x, x2) = (&x, &x2);
                let online = move || {
                    let y = an.forward(aw, x).expect("shapes");
                    let scale = 2.0 / y.len() as f32;
                    for ((d, &yv), &tv) in ady.iter_mut().zip(y).zip(ta) {
                        *d = scale * (yv - tv);
                    }
                };
                let target = move || _ = bn.forward(bw, x2).expect("shapes");
                crate::join(t, online, target);
                a.net.backward(&mut a.ws, &a.dy, Some(&mut a.grads), None).expect("shapes");
                let s = split(&team);
                crate::clip_grad_norm_on(s.as_deref(), &mut a.grads, 10.0);
                a.adam.step_on(s.as_deref(), &mut a.net.params, &a.grads);
            }
        }
    };
    (job, flops)
}
