//! Times the GEMM on the shapes an MLP update produces:
//! `cargo run --release -p trustrl-nn --example gemm_shapes`.
use std::time::Instant;
use trustrl_nn::gemm::{gemm, GemmScratch, MatRef};

fn time(name: &str, m: usize, k: usize, n: usize, a_t: bool, b_t: bool) {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let mut s = GemmScratch::default();
    let av = if a_t { MatRef { data: &a[..], rs: 1, cs: m } } else { MatRef { data: &a[..], rs: k, cs: 1 } };
    let bv = if b_t { MatRef { data: &b[..], rs: 1, cs: k } } else { MatRef { data: &b[..], rs: n, cs: 1 } };
    let reps = (2e9 / (2.0 * (m * k * n) as f64)).max(10.0) as usize;
    for _ in 0..reps / 10 {
        gemm(&mut s, m, k, n, av, bv, &mut c, n, false);
    }
    let t = Instant::now();
    for _ in 0..reps {
        gemm(&mut s, m, k, n, av, bv, &mut c, n, false);
    }
    let dt = t.elapsed().as_secs_f64() / reps as f64;
    println!(
        "{name:<34} {m:>4}x{k:>4}x{n:>4}: {:>8.2} us  {:>6.1} GFLOP/s",
        dt * 1e6,
        2.0 * (m * k * n) as f64 / dt / 1e9
    );
}

fn main() {
    time("square, B direct", 256, 256, 256, false, false);
    time("forward x·Wᵀ (B transposed)", 256, 256, 256, false, true);
    time("dW = dZᵀ·x (A transposed)", 256, 256, 256, true, false);
    time("first layer forward, K=4", 256, 4, 256, false, true);
    time("first layer dW (256x256 batch, n=4)", 256, 256, 4, true, false);
    time("input grad dX, n=4", 256, 256, 4, false, false);
    time("last layer forward n=1", 256, 256, 1, false, true);
    time("last layer dW m=1", 1, 256, 256, true, false);
    time("last layer dX k=1", 256, 1, 256, false, false);
    time("400x300 forward (B transposed)", 256, 400, 300, false, true);
    time("400x300 dW", 300, 256, 400, true, false);
    time("400x300 dX", 256, 300, 400, false, false);
}
