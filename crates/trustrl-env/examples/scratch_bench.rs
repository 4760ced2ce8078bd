use std::time::Instant;
use trustrl_env::{classic::CartPole, wrappers::TimeLimit, Dyn, DynEnv, Env};
fn main() {
    let n = 5_000_000u64;
    let mut env = CartPole::new();
    env.reset(Some(0)).unwrap();
    let t0 = Instant::now();
    let mut acc = 0.0f32;
    for i in 0..n {
        let a = (i & 1) as usize;
        let s = env.step(&a).unwrap();
        acc += s.obs[0];
        if s.terminated {
            env.reset(None).unwrap();
        }
    }
    println!("typed, alternating actions: {:.2} M/s {acc}", n as f64 / t0.elapsed().as_secs_f64() / 1e6);
    let t0 = Instant::now();
    for _ in 0..n {
        let a = env.sample_action();
        let s = env.step(&a).unwrap();
        acc += s.obs[0];
        if s.terminated {
            env.reset(None).unwrap();
        }
    }
    println!("typed, sampled: {:.2} M/s {acc}", n as f64 / t0.elapsed().as_secs_f64() / 1e6);
    let mut env = Dyn(TimeLimit::new(CartPole::new(), 500));
    env.reset_into(Some(0), &mut [0.0; 4]).unwrap();
    let mut obs = [0f32; 4];
    let t0 = Instant::now();
    for _ in 0..n {
        let t = env.step_random_into(&mut obs).unwrap();
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
        }
    }
    println!("timelimit dyn-style static: {:.2} M/s {obs:?}", n as f64 / t0.elapsed().as_secs_f64() / 1e6);
    let mut x = 0.1f64;
    let t0 = Instant::now();
    for _ in 0..n {
        x = x.sin() + x.cos() * 0.5;
    }
    println!("sin+cos: {:.2} ns {x}", t0.elapsed().as_secs_f64() / n as f64 * 1e9);
}
