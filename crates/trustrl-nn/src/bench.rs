//! The update benchmark of `trustrl bench nn`: one supervised update (forward, MSE, backward, Adam)
//! of an MLP at a fixed batch, timed single-threaded, next to this machine's GEMM roofline.

use crate::gemm::{gemm, GemmScratch, MatRef};
use crate::{Activation, Adam, Mlp};
use rand::SeedableRng;
use std::time::Instant;

/// What one configuration measured.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateBench {
    pub name: String,
    pub sizes: Vec<usize>,
    pub batch: usize,
    pub updates_per_s: f64,
    /// Multiply-adds ×2 of the forward and backward products (input gradient of the first layer excluded).
    pub flops_per_update: f64,
    pub gflops: f64,
}

/// GFLOP/s of a square `n³` product with the engine's GEMM.
pub fn gemm_gflops(n: usize, seconds: f64) -> f64 {
    let a = vec![0.5f32; n * n];
    let b = vec![0.25f32; n * n];
    let mut c = vec![0.0f32; n * n];
    let mut s = GemmScratch::default();
    let run = |s: &mut GemmScratch<f32>, c: &mut [f32]| {
        gemm(s, n, n, n, MatRef { data: &a, rs: n, cs: 1 }, MatRef { data: &b, rs: n, cs: 1 }, c, n, false)
    };
    run(&mut s, &mut c);
    let (mut reps, t0) = (0u64, Instant::now());
    while t0.elapsed().as_secs_f64() < seconds {
        run(&mut s, &mut c);
        reps += 1;
    }
    2.0 * (n * n * n) as f64 * reps as f64 / t0.elapsed().as_secs_f64() / 1e9
}

/// Times MSE + Adam updates of an MLP with these sizes and activations for about `seconds`.
pub fn update_bench(name: &str, sizes: &[usize], acts: &[Activation], batch: usize, seconds: f64) -> UpdateBench {
    update_bench_on(None, name, sizes, acts, batch, seconds)
}

/// [`update_bench`] with the products split over `team` (see [`crate::Team`]).
pub fn update_bench_on(
    team: Option<&std::sync::Arc<crate::Team>>,
    name: &str,
    sizes: &[usize],
    acts: &[Activation],
    batch: usize,
    seconds: f64,
) -> UpdateBench {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    let mut net = Mlp::<f32>::new(sizes, acts).expect("valid sizes");
    net.init_default(&mut rng);
    let mut ws = net.workspace(batch);
    ws.set_team(team.cloned());
    let mut grads = vec![0.0f32; net.num_params()];
    let mut adam = Adam::new(net.num_params(), 1e-4);
    let x: Vec<f32> = (0..batch * sizes[0]).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let target: Vec<f32> = (0..batch * net.output_dim()).map(|i| ((i * 104729) % 1000) as f32 / 1000.0).collect();
    let mut dy = vec![0.0f32; target.len()];
    let mut update = || {
        let y = net.forward(&mut ws, &x).expect("shapes");
        let scale = 2.0 / y.len() as f32;
        for ((d, &yv), &t) in dy.iter_mut().zip(y).zip(&target) {
            *d = scale * (yv - t);
        }
        net.backward(&mut ws, &dy, Some(&mut grads), None).expect("shapes");
        adam.step(&mut net.params, &grads);
    };
    for _ in 0..10 {
        update();
    }
    let (mut n, t0) = (0u64, Instant::now());
    while t0.elapsed().as_secs_f64() < seconds {
        update();
        n += 1;
    }
    let ups = n as f64 / t0.elapsed().as_secs_f64();
    // forward: 2·b·i·o per layer; backward: dW 2·b·i·o, dX 2·b·i·o (not for the first layer).
    let flops: f64 = sizes
        .windows(2)
        .enumerate()
        .map(|(l, w)| {
            let f = 2.0 * (batch * w[0] * w[1]) as f64;
            if l == 0 {
                2.0 * f
            } else {
                3.0 * f
            }
        })
        .sum();
    UpdateBench {
        name: name.to_string(),
        sizes: sizes.to_vec(),
        batch,
        updates_per_s: ups,
        flops_per_update: flops,
        gflops: ups * flops / 1e9,
    }
}
