//! Where an MLP update's time goes: the GEMM on each product shape an update makes, the
//! element-wise passes, and whole forward / backward passes, on one thread and on a team of two.
//!
//! `cargo run --release -p trustrl-nn --example gemm_shapes`
use rand::SeedableRng;
use std::time::Instant;
use trustrl_nn::gemm::{gemm_on, GemmScratch, MatRef};
use trustrl_nn::Activation::{Identity, Relu};
use trustrl_nn::{Adam, Mlp, Team};

/// Mean seconds per call of `f` over about `seconds`.
fn per_call(seconds: f64, mut f: impl FnMut()) -> f64 {
    f();
    let (mut n, t) = (0u64, Instant::now());
    while t.elapsed().as_secs_f64() < seconds {
        for _ in 0..10 {
            f();
        }
        n += 10;
    }
    t.elapsed().as_secs_f64() / n as f64
}

fn product(team: Option<&Team>, label: &str, (m, k, n): (usize, usize, usize), a_t: bool, b_t: bool) {
    let (av, bv) = (vec![0.5f32; m * k], vec![0.25f32; k * n]);
    let mut c = vec![0.0f32; m * n];
    let mut s = GemmScratch::default();
    let a = if a_t { MatRef { data: &av[..], rs: 1, cs: m } } else { MatRef { data: &av[..], rs: k, cs: 1 } };
    let b = if b_t { MatRef { data: &bv[..], rs: 1, cs: k } } else { MatRef { data: &bv[..], rs: n, cs: 1 } };
    let dt = per_call(0.3, || gemm_on(team, &mut s, m, k, n, a, b, &mut c, n, true));
    let threads = team.map_or(1, |t| t.threads());
    let gflops = 2.0 * (m * k * n) as f64 / dt / 1e9;
    println!("{threads}t {label:<22} {m:>4}x{k:>4}x{n:>4} {:>8.2} us {gflops:>6.1} GFLOP/s", dt * 1e6);
}

fn main() {
    let team = Team::new(2).expect("threads");
    // (batch, width, inputs, outputs): DQN's zoo batch, SAC's, PPO's 64-wide nets.
    let nets = [(64, 256, 4, 2), (256, 256, 3, 1), (256, 64, 4, 2), (64, 64, 4, 2)];
    for t in [None, Some(&*team)] {
        for &(b, w, i, o) in &nets {
            println!("batch {b}, width {w}");
            product(t, "forward hidden x·Wᵀ", (b, w, w), false, true);
            product(t, "forward first", (b, i, w), false, true);
            product(t, "forward output", (b, w, o), false, true);
            product(t, "dW hidden dZᵀ·X", (w, b, w), true, false);
            product(t, "dX hidden dZ·W", (b, w, w), false, false);
            product(t, "dW output", (o, b, w), true, false);
            product(t, "dX output", (b, o, w), false, false);
            product(t, "dW first", (w, b, i), true, false);
            product(t, "act on one row", (1, w, w), false, true);
        }
    }
    for n in [4610usize, 67330] {
        let mut p = vec![0.1f32; n];
        let g: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin() * 1e-2).collect();
        let mut adam = Adam::new(n, 1e-3);
        let step = per_call(0.3, || adam.step(&mut p, &g));
        let norm = per_call(0.3, || _ = std::hint::black_box(trustrl_nn::grad_norm(&g)));
        println!("{n} parameters: Adam step {:.2} us, gradient norm {:.2} us", step * 1e6, norm * 1e6);
    }
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    for w in [256, 64] {
        let mut net = Mlp::<f32>::new(&[4, w, w, 2], &[Relu, Relu, Identity]).expect("sizes");
        net.init_default(&mut rng);
        let b = 256;
        let x: Vec<f32> = (0..b * 4).map(|i| (i as f32 * 0.1).sin()).collect();
        let dy = vec![0.01f32; b * 2];
        let mut grads = vec![0.0f32; net.num_params()];
        for t in [None, Some(team.clone())] {
            let threads = t.as_ref().map_or(1, |t| t.threads());
            let mut ws = net.workspace(b);
            ws.set_team(t);
            let f = per_call(0.5, || _ = net.forward(&mut ws, &x).expect("shapes"));
            let bw = per_call(0.5, || net.backward(&mut ws, &dy, Some(&mut grads), None).expect("shapes"));
            println!("4-{w}-{w}-2 batch {b}, {threads}t: forward {:.1} us, backward {:.1} us", f * 1e6, bw * 1e6);
        }
    }
}
