//! Results do not depend on the number of threads: every split the engine makes (products by
//! tile blocks, forward passes by rows, optimizer passes by blocks) must give bitwise the values
//! of one thread, on shapes on both sides of every size threshold.

use rand::{Rng, SeedableRng};
use std::sync::Arc;
use trustrl_nn::gemm::{gemm, gemm_on, GemmScratch, MatRef};
use trustrl_nn::Activation::{Identity, Relu, Tanh};
use trustrl_nn::{clip_grad_norm_on, grad_norm, grad_norm_on, Adam, Mlp, Team};

fn random(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn products_are_bitwise_the_same_on_any_team() {
    let teams: Vec<Arc<Team>> = [2, 3].iter().map(|&t| Team::new(t).unwrap()).collect();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
    // Below and above the split size, tall and wide, with transposed operands.
    for &(m, k, n) in &[(64, 256, 256), (256, 64, 256), (256, 256, 3), (300, 200, 100), (17, 256, 400), (8, 8, 8)] {
        for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
            let (av, bv) = (random(m * k, &mut rng), random(k * n, &mut rng));
            let a = if ta { MatRef { data: &av[..], rs: 1, cs: m } } else { MatRef { data: &av[..], rs: k, cs: 1 } };
            let b = if tb { MatRef { data: &bv[..], rs: 1, cs: k } } else { MatRef { data: &bv[..], rs: n, cs: 1 } };
            let c0 = random(m * n, &mut rng);
            let mut want = c0.clone();
            gemm(&mut GemmScratch::default(), m, k, n, a, b, &mut want, n, true);
            for team in &teams {
                let mut got = c0.clone();
                gemm_on(Some(team), &mut GemmScratch::default(), m, k, n, a, b, &mut got, n, true);
                assert_eq!(bits(&got), bits(&want), "{m}x{k}x{n} transposed {ta}/{tb}, {} threads", team.threads());
            }
        }
    }
}

#[test]
fn passes_and_optimizer_steps_are_bitwise_the_same_on_any_team() {
    let teams: Vec<Arc<Team>> = [2, 3].iter().map(|&t| Team::new(t).unwrap()).collect();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(2);
    let nets: [(&[usize], &[_]); 3] = [
        (&[4, 64, 64, 2], &[Tanh, Tanh, Identity]),
        (&[3, 256, 256, 1], &[Relu, Relu, Identity]),
        (&[5, 400, 300, 2], &[Relu, Relu, Identity]),
    ];
    for (sizes, acts) in nets {
        let mut net = Mlp::<f32>::new(sizes, acts).unwrap();
        net.init_default(&mut rng);
        for batch in [1, 7, 64, 128, 200, 256] {
            let x = random(batch * sizes[0], &mut rng);
            let dy = random(batch * net.output_dim(), &mut rng);
            let run = |team: Option<Arc<Team>>| {
                let mut ws = net.workspace(batch);
                ws.set_team(team.clone());
                let y = net.forward(&mut ws, &x).unwrap().to_vec();
                let mut grads = vec![0.0f32; net.num_params()];
                let mut dx = vec![0.0f32; x.len()];
                net.backward(&mut ws, &dy, Some(&mut grads), Some(&mut dx)).unwrap();
                let norm = clip_grad_norm_on(team.as_deref(), &mut grads, 0.5);
                let mut params = net.params.clone();
                let mut adam = Adam::new(params.len(), 1e-3);
                for _ in 0..3 {
                    adam.step_on(team.as_deref(), &mut params, &grads);
                }
                (bits(&y), bits(&grads), bits(&dx), norm.to_bits(), bits(&params), bits(&adam.v))
            };
            let want = run(None);
            for team in &teams {
                assert!(want == run(Some(team.clone())), "{sizes:?} batch {batch}, {} threads", team.threads());
            }
        }
    }
}

#[test]
fn the_gradient_norm_does_not_depend_on_the_threads_at_any_length() {
    let team = Team::new(2).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    for n in [1, 4095, 4096, 4097, 70_000, 300_001] {
        let g = random(n, &mut rng);
        assert_eq!(grad_norm(&g).to_bits(), grad_norm_on(Some(&team), &g).to_bits(), "length {n}");
        let naive = g.iter().map(|&v| v as f64 * v as f64).sum::<f64>().sqrt();
        assert!((grad_norm(&g) - naive).abs() <= 1e-12 * naive.max(1.0), "length {n}");
    }
}
