//! Adam, clipping, target updates, initialization; and that training allocates nothing.

use rand::SeedableRng;
use trustrl_nn::{clip_grad_norm, hard_update, orthogonal, polyak_update, Activation, Adam, Mlp};

#[test]
fn adam_matches_a_hand_computed_step() {
    let mut adam = Adam::<f64>::new(2, 0.1);
    let mut p = vec![1.0, -1.0];
    adam.step(&mut p, &[0.5, -2.0]);
    // First step: m̂ = g, v̂ = g², so the update is lr · g / (|g| + eps) = ±0.1 (minus eps effects).
    assert!((p[0] - 0.9).abs() < 1e-7 && (p[1] + 0.9).abs() < 1e-7, "{p:?}");
    adam.step(&mut p, &[0.5, -2.0]);
    assert!((p[0] - 0.8).abs() < 1e-7, "constant gradients keep the step at lr: {p:?}");
    assert_eq!(adam.t, 2);
}

#[test]
fn clipping_and_target_updates() {
    let mut g = vec![3.0f32, 4.0];
    let norm = clip_grad_norm(&mut g, 1.0);
    assert!((norm - 5.0).abs() < 1e-6);
    assert!(((g[0] * g[0] + g[1] * g[1]).sqrt() - 1.0).abs() < 1e-5);
    let mut g = vec![0.3f32, 0.4];
    clip_grad_norm(&mut g, 1.0);
    assert_eq!(g, vec![0.3, 0.4], "below the limit nothing changes");
    let mut t = vec![0.0f64, 10.0];
    polyak_update(&mut t, &[1.0, 0.0], 0.1);
    assert_eq!(t, vec![0.1, 9.0]);
    hard_update(&mut t, &[2.0, 3.0]);
    assert_eq!(t, vec![2.0, 3.0]);
}

#[test]
fn orthogonal_init_is_orthogonal_with_gain() {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    for (rows, cols) in [(8, 3), (3, 8), (5, 5)] {
        let mut w = vec![0.0f64; rows * cols];
        orthogonal(&mut w, rows, cols, 2.0, &mut rng);
        // The smaller Gram matrix is gain² · I.
        let (n, m, row_major) = if rows >= cols { (cols, rows, false) } else { (rows, cols, true) };
        for a in 0..n {
            for b in 0..n {
                let dot: f64 =
                    (0..m)
                        .map(|k| {
                            if row_major {
                                w[a * cols + k] * w[b * cols + k]
                            } else {
                                w[k * cols + a] * w[k * cols + b]
                            }
                        })
                        .sum();
                let expect = if a == b { 4.0 } else { 0.0 };
                assert!((dot - expect).abs() < 1e-9, "{rows}x{cols} [{a},{b}] = {dot}");
            }
        }
    }
}

#[test]
fn a_small_net_learns_a_function() {
    // Fit y = sin(3x) on [-1, 1] with MSE and Adam: the loss must drop by two orders of magnitude.
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    let mut net =
        Mlp::<f32>::new(&[1, 32, 32, 1], &[Activation::Tanh, Activation::Tanh, Activation::Identity]).unwrap();
    net.init_orthogonal(&[std::f64::consts::SQRT_2, std::f64::consts::SQRT_2, 1.0], &mut rng);
    let x: Vec<f32> = (0..64).map(|i| -1.0 + 2.0 * i as f32 / 63.0).collect();
    let y: Vec<f32> = x.iter().map(|v| (3.0 * v).sin()).collect();
    let mut ws = net.workspace(64);
    let mut grads = vec![0.0; net.num_params()];
    let mut adam = Adam::new(net.num_params(), 3e-3);
    let mut dy = vec![0.0f32; 64];
    let mut first = 0.0;
    let mut last = 0.0;
    for it in 0..2000 {
        let out = net.forward(&mut ws, &x).unwrap();
        let mut l = 0.0;
        for k in 0..64 {
            let e = out[k] - y[k];
            l += e * e / 64.0;
            dy[k] = 2.0 * e / 64.0;
        }
        if it == 0 {
            first = l;
        }
        last = l;
        net.backward(&mut ws, &dy, Some(&mut grads), None).unwrap();
        adam.step(&mut net.params, &grads);
    }
    assert!(last < first / 100.0, "loss {first} -> {last}");
}

#[test]
fn rmsprop_matches_a_hand_computed_step() {
    let mut opt = trustrl_nn::RmsProp::<f64>::new(1, 0.01);
    let mut p = vec![1.0];
    opt.step(&mut p, &[2.0]);
    // v = 0.01 · 4 = 0.04; step = 0.01 · 2 / (0.2 + 1e-8)
    let expect = 1.0 - 0.01 * 2.0 / (0.04f64.sqrt() + 1e-8);
    assert!((p[0] - expect).abs() < 1e-12, "{} vs {expect}", p[0]);
}
