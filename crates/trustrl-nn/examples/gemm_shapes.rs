//! Times the engine's GEMM on the products one MLP update makes (scratch; not part of the API).
use std::time::Instant;
use trustrl_nn::gemm::{gemm_on, GemmScratch, MatRef};
use trustrl_nn::Team;

fn time(team: Option<&Team>, label: &str, m: usize, k: usize, n: usize, a_t: bool, b_t: bool) {
    let av = vec![0.5f32; m * k];
    let bv = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let mut s = GemmScratch::default();
    s.reserve(m.max(k).max(n), m.max(k).max(n));
    let a = if a_t { MatRef { data: &av[..], rs: 1, cs: m } } else { MatRef { data: &av[..], rs: k, cs: 1 } };
    let b = if b_t { MatRef { data: &bv[..], rs: 1, cs: k } } else { MatRef { data: &bv[..], rs: n, cs: 1 } };
    let mut reps = 0u64;
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < 0.5 {
        for _ in 0..10 {
            gemm_on(team, &mut s, m, k, n, a, b, &mut c, n, true);
        }
        reps += 10;
    }
    let dt = t.elapsed().as_secs_f64() / reps as f64;
    let threads = team.map_or(1, |t| t.threads());
    println!(
        "{threads}t {label:<28} {m:>4}x{k:>4}x{n:>4} {:>8.2} us {:>6.1} GFLOP/s",
        dt * 1e6,
        2.0 * (m * k * n) as f64 / dt / 1e9
    );
}

fn main() {
    if std::env::args().any(|a| a == "small") {
        small_update();
        return;
    }
    elementwise();
    relu_bwd();
    latency();
    passes();
    if std::env::args().len() > 1 {
        return;
    }
    let team = Team::new(2).unwrap();
    for team in [None, Some(&*team)] {
        for &(b, w, i, o) in &[(64usize, 256usize, 4usize, 2usize), (256, 256, 3, 1), (256, 64, 4, 2), (64, 64, 4, 2)] {
            println!("batch {b} width {w}");
            time(team, "fwd hidden x.W^T", b, w, w, false, true);
            time(team, "fwd first", b, i, w, false, true);
            time(team, "fwd out", b, w, o, false, true);
            time(team, "bwd dW hidden dZ^T.X", w, b, w, true, false);
            time(team, "bwd dX hidden dZ.W", b, w, w, false, false);
            time(team, "bwd dW out", o, b, w, true, false);
            time(team, "bwd dX out", b, o, w, false, false);
            time(team, "bwd dW first", w, b, i, true, false);
            time(team, "act 1 row", 1, w, w, false, true);
        }
    }
}

#[allow(dead_code)]
pub fn elementwise() {
    for n in [4610usize, 67330] {
        let mut p = vec![0.1f32; n];
        let g: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin() * 1e-2).collect();
        let mut adam = trustrl_nn::Adam::new(n, 1e-3);
        let t = Instant::now();
        for _ in 0..2000 {
            adam.step(&mut p, &g);
        }
        println!("adam {n}: {:.2} us", t.elapsed().as_secs_f64() / 2000.0 * 1e6);
        let t = Instant::now();
        let mut s = 0.0;
        for _ in 0..2000 {
            s += trustrl_nn::grad_norm(std::hint::black_box(&g));
        }
        println!("grad_norm {n}: {:.2} us ({s:.1})", t.elapsed().as_secs_f64() / 2000.0 * 1e6);
    }
}

#[allow(dead_code)]
pub fn passes() {
    passes_of(256);
    passes_of(64);
}

pub fn passes_of(w: usize) {
    use rand::SeedableRng;
    use trustrl_nn::Activation::{Identity, Relu};
    let team = Team::new(2).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    let mut net = trustrl_nn::Mlp::<f32>::new(&[4, w, w, 2], &[Relu, Relu, Identity]).unwrap();
    net.init_default(&mut rng);
    let b = 256;
    let x: Vec<f32> = (0..b * 4).map(|i| (i as f32 * 0.1).sin()).collect();
    let dy = vec![0.01f32; b * 2];
    let mut grads = vec![0.0f32; net.num_params()];
    for rep in 0..2 {
        for t in [None, Some(team.clone())] {
            let mut ws = net.workspace(b);
            ws.set_team(t.clone());
            let th = t.map_or(1, |t| t.threads());
            let t0 = Instant::now();
            for _ in 0..300 {
                net.forward(&mut ws, &x).unwrap();
            }
            let f = t0.elapsed().as_secs_f64() / 300.0 * 1e6;
            let t0 = Instant::now();
            for _ in 0..300 {
                net.backward(&mut ws, &dy, Some(&mut grads), None).unwrap();
            }
            let bw = t0.elapsed().as_secs_f64() / 300.0 * 1e6;
            println!("w{w} rep {rep} {th}t forward {f:.1} us backward {bw:.1} us");
        }
    }
}

#[allow(dead_code)]
pub fn latency() {
    let team = Team::new(2).unwrap();
    for gap_us in [0u64, 5, 50, 500] {
        let n = 2000;
        let mut worst = 0.0f64;
        let mut total = 0.0;
        for _ in 0..n {
            let t = Instant::now();
            while t.elapsed().as_micros() < gap_us as u128 {}
            let t = Instant::now();
            team.run(&|_| {});
            let dt = t.elapsed().as_secs_f64() * 1e6;
            total += dt;
            worst = worst.max(dt);
        }
        println!("gap {gap_us} us: run() mean {:.2} us, worst {:.1} us", total / n as f64, worst);
    }
}

#[allow(dead_code)]
pub fn relu_bwd() {
    let n = 64 * 256;
    let out: Vec<f32> = (0..n).map(|i| ((i * 7919) % 13) as f32 - 6.0).collect();
    let mut g: Vec<f32> = (0..n).map(|i| (i as f32).sin()).collect();
    let mut ws = trustrl_nn::Mlp::<f32>::new(&[256, 256], &[trustrl_nn::Activation::Relu]).unwrap();
    let _ = &mut ws;
    let t = Instant::now();
    for _ in 0..10000 {
        g.iter_mut().zip(&out).for_each(|(g, &a)| *g = if a > 0.0 { *g } else { 0.0 });
        std::hint::black_box(&mut g);
    }
    println!("relu bwd select (baseline build): {:.2} us", t.elapsed().as_secs_f64() / 10000.0 * 1e6);
}

#[allow(dead_code)]
pub fn small_update() {
    use trustrl_nn::Activation::{Identity, Tanh};
    let r = trustrl_nn::bench::update_bench("x", &[4, 64, 64, 2], &[Tanh, Tanh, Identity], 64, 6.0);
    println!("64-wide b64: {:.0} updates/s", r.updates_per_s);
}
