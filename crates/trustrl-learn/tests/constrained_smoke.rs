//! Learning smoke tests for the constrained learners on SafeCartPole-v0 (seconds each). The task
//! pays for standing right, inside the forbidden region `x ∈ [1, 2.4]`: unconstrained PPO and SAC
//! learn to balance there (or to run off the track through it), while the Lagrangian learners must
//! keep out of it. A broken cost critic, cost GAE, multiplier or penalty would not.

use trustrl_learn::config::TrainConfig;
use trustrl_learn::runner::Summary;

const PPO: &str = "env = \"SafeCartPole-v0\"\nalgo = \"ppo\"\ntotal_timesteps = 100_000\neval_freq = 0\n\
                   eval_episodes = 5\n[ppo]\nn_envs = 4\nn_steps = 256\nbatch_size = 256\nlearning_rate = 1e-3\n\
                   [lagrange]\ncost_limit = 5.0\nlr = 0.1\n[pid]\ncost_limit = 5.0\n";

fn train(text: &str, algo: &str, overrides: &[&str]) -> Summary {
    let mut o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    o.push(format!("algo=\"{algo}\""));
    let cfg = TrainConfig::from_toml(text, &o).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-constrained-{algo}-{}-{}", cfg.seed, std::process::id()));
    let s = trustrl_learn::runner::train(&cfg, &dir, |_| {}).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn ppo_lag_and_pid_lag_balance_outside_the_forbidden_region_where_ppo_does_not() {
    let ppo = train(PPO, "ppo", &[]);
    assert!(ppo.eval_mean_cost > 100.0, "unconstrained PPO should stand in the region: cost {}", ppo.eval_mean_cost);
    assert_eq!((ppo.cost_limit, ppo.lambda), (None, None));
    for algo in ["ppo_lag", "ppo_pid_lag"] {
        // A claim over seeds, judged by the median: one seed's deterministic evaluation sometimes
        // balances on the region's edge (eval cost 40-400 in 5 of 64 runs measured over seeds 0-15,
        // with either tanh polynomial), which a single-seed test mistakes for a broken method.
        let runs: Vec<Summary> = (0..5).map(|seed| train(PPO, algo, &[&format!("seed={seed}")])).collect();
        let ret = median(runs.iter().map(|s| s.eval_mean_return).collect());
        let cost = median(runs.iter().map(|s| s.eval_mean_cost).collect());
        // Balancing all 500 steps left of x = 1 earns at least 500 · (1 − 0.5/2.4) ≈ 396.
        assert!(ret > 450.0, "{algo}: median eval return {ret} over seeds 0-4");
        assert!(cost <= 10.0, "{algo}: median eval cost {cost} over seeds 0-4 (limit 5)");
        for s in &runs {
            assert_eq!(s.cost_limit, Some(5.0));
            let paid = s.training_cost.unwrap();
            assert!(
                paid < 0.25 * ppo.training_cost.unwrap(),
                "{algo} seed {}: paid {paid} in training vs PPO's",
                s.seed
            );
        }
    }
}

#[test]
fn sac_lag_pays_less_cost_than_sac() {
    let path = |name: &str| format!("{}/../../configs/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let short = ["total_timesteps=10000", "eval_freq=0", "eval_episodes=5"];
    let sac = train(&std::fs::read_to_string(path("sac-safecartpole")).unwrap(), "sac", &short);
    let lag = train(&std::fs::read_to_string(path("sac-lag-safecartpole")).unwrap(), "sac_lag", &short);
    assert!(lag.lambda.unwrap() > 0.1, "λ should have risen while the cost was above the limit: {:?}", lag.lambda);
    assert!(
        lag.eval_mean_cost < 0.5 * sac.eval_mean_cost,
        "SAC-Lag eval cost {} vs SAC {}",
        lag.eval_mean_cost,
        sac.eval_mean_cost
    );
}
