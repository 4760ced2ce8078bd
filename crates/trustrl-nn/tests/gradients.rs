//! Every gradient of the engine against central finite differences, in f64.

use rand::SeedableRng;
use trustrl_nn::{Activation, Mlp};

type Rng = rand_pcg::Pcg64Mcg;

/// Loss L = Σ r ⊙ y for fixed random r, so ∂L/∂y = r.
fn loss(net: &Mlp<f64>, x: &[f64], r: &[f64]) -> f64 {
    let mut ws = net.workspace(x.len() / net.input_dim());
    let y = net.forward(&mut ws, x).unwrap();
    y.iter().zip(r).map(|(a, b)| a * b).sum()
}

#[allow(clippy::needless_range_loop)]
fn check(sizes: &[usize], acts: &[Activation], batch: usize, seed: u64) {
    let mut rng = Rng::seed_from_u64(seed);
    let mut net = Mlp::<f64>::new(sizes, acts).unwrap();
    net.init_default(&mut rng);
    // Bias away from ReLU's kink so finite differences are valid.
    let x: Vec<f64> = (0..batch * sizes[0]).map(|_| trustrl_nn::normal(&mut rng)).collect();
    let r: Vec<f64> = (0..batch * net.output_dim()).map(|_| trustrl_nn::normal(&mut rng)).collect();
    let mut ws = net.workspace(batch);
    net.forward(&mut ws, &x).unwrap();
    let mut grads = vec![0.0; net.num_params()];
    let mut dx = vec![0.0; x.len()];
    net.backward(&mut ws, &r, Some(&mut grads), Some(&mut dx)).unwrap();

    let h = 1e-6;
    let mut worst = 0.0f64;
    for p in 0..net.num_params() {
        let mut plus = net.clone();
        plus.params[p] += h;
        let mut minus = net.clone();
        minus.params[p] -= h;
        let fd = (loss(&plus, &x, &r) - loss(&minus, &x, &r)) / (2.0 * h);
        let err = (fd - grads[p]).abs() / (1.0 + fd.abs());
        worst = worst.max(err);
        assert!(err < 1e-6, "{acts:?} param {p}: analytic {} vs numeric {fd}", grads[p]);
    }
    for k in 0..x.len() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let fd = (loss(&net, &xp, &r) - loss(&net, &xm, &r)) / (2.0 * h);
        assert!((fd - dx[k]).abs() / (1.0 + fd.abs()) < 1e-6, "{acts:?} input {k}: {} vs {fd}", dx[k]);
    }
    assert!(worst < 1e-6);
}

#[test]
fn tanh_layers() {
    check(&[3, 5, 4, 2], &[Activation::Tanh, Activation::Tanh, Activation::Identity], 4, 1);
}

#[test]
fn relu_layers() {
    check(&[4, 6, 3], &[Activation::Relu, Activation::Identity], 5, 2);
}

#[test]
fn identity_and_mixed_layers() {
    check(&[2, 3, 3, 3, 1], &[Activation::Identity, Activation::Relu, Activation::Tanh, Activation::Tanh], 3, 3);
}

#[test]
fn a_single_row_batch() {
    check(&[5, 7, 2], &[Activation::Tanh, Activation::Identity], 1, 4);
}

#[test]
fn wrong_shapes_are_errors() {
    let net = Mlp::<f64>::new(&[3, 4, 2], &[Activation::Tanh, Activation::Identity]).unwrap();
    let mut ws = net.workspace(2);
    assert!(net.forward(&mut ws, &[0.0; 5]).is_err(), "not a multiple of the input width");
    assert!(net.forward(&mut ws, &[0.0; 9]).is_err(), "more rows than the workspace holds");
    assert!(net.backward(&mut ws, &[0.0; 4], None, None).is_err(), "backward before forward");
    net.forward(&mut ws, &[0.0; 6]).unwrap();
    assert!(net.backward(&mut ws, &[0.0; 3], None, None).is_err(), "dy of the wrong size");
    assert!(net.backward(&mut ws, &[0.0; 4], Some(&mut [0.0; 3]), None).is_err());
    assert!(Mlp::<f32>::new(&[3], &[]).is_err());
    assert!(Mlp::<f32>::new(&[3, 0, 1], &[Activation::Tanh, Activation::Tanh]).is_err());
}
