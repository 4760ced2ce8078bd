//! Where the 64-wide update's time goes, on one thread: the whole update of `bench nn`'s
//! `mlp 4-64-64-2 tanh, batch 64` and its parts, alternating (medians of slices).
//!
//! `cargo run --release -p trustrl-nn --example update_parts`
use rand::SeedableRng;
use std::cell::RefCell;
use trustrl_nn::bench::{alternate, gemm_job, update_job, Shape};
use trustrl_nn::Activation::{Identity, Tanh};
use trustrl_nn::{Adam, Mlp};

fn main() {
    let batch = 64;
    let sizes = [4, 64, 64, 2];
    let acts = [Tanh, Tanh, Identity];
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
    let mut net = Mlp::<f32>::new(&sizes, &acts).expect("sizes");
    net.init_default(&mut rng);
    let x: Vec<f32> = (0..batch * 4).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let dy: Vec<f32> = (0..batch * 2).map(|i| ((i * 104729) % 1000) as f32 / 1e5).collect();
    let ws = RefCell::new(net.workspace(batch));
    let grads = RefCell::new(vec![0.0f32; net.num_params()]);
    let params = RefCell::new(net.params.clone());
    let mut adam = Adam::new(net.num_params(), 1e-4);
    let (mut roof, gf) = gemm_job(None, 256);
    let (mut upd, uf) = update_job(Shape::Single, &sizes, &acts, None, batch, 1);
    let mut fwd = || _ = net.forward(&mut ws.borrow_mut(), &x).expect("shapes");
    let mut bwd = || net.backward(&mut ws.borrow_mut(), &dy, Some(&mut grads.borrow_mut()), None).expect("shapes");
    let mut clip = || _ = trustrl_nn::clip_grad_norm(&mut grads.borrow_mut(), 1e9);
    let mut step = || adam.step(&mut params.borrow_mut(), &grads.borrow());
    let mut lin = Mlp::<f32>::new(&sizes, &[Identity, Identity, Identity]).expect("sizes");
    lin.params = net.params.clone();
    let wsl = RefCell::new(lin.workspace(batch));
    let mut fwd_lin = || _ = lin.forward(&mut wsl.borrow_mut(), &x).expect("shapes");
    let mut jobs: Vec<&mut dyn FnMut()> =
        vec![&mut roof, &mut upd, &mut fwd, &mut bwd, &mut clip, &mut step, &mut fwd_lin];
    let r = alternate(&mut jobs, 7, 0.3);
    let us = |i: usize| 1e6 / r[i];
    println!("roofline 256^3: {:.1} GFLOP/s", r[0] * gf / 1e9);
    println!(
        "update {:.2} us ({:.1} GFLOP/s, {:.0}% of roofline)",
        us(1),
        r[1] * uf / 1e9,
        100.0 * r[1] * uf / (r[0] * gf)
    );
    println!("forward {:.2} us, backward {:.2} us, clip {:.2} us, adam {:.2} us", us(2), us(3), us(4), us(5));
    println!("forward with identity activations {:.2} us", us(6));
    println!("parts sum {:.2} us", us(2) + us(3) + us(4) + us(5));
}
