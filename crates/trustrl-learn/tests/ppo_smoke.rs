//! A learning smoke test: PPO must learn CartPole within a small budget (fails if PPO breaks).

use trustrl_learn::config::TrainConfig;

#[test]
fn ppo_learns_cartpole_quickly_and_deterministically() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/ppo-cartpole.toml")).unwrap();
    let cfg = TrainConfig::from_toml(&text, &["total_timesteps=30000".into(), "eval_episodes=5".into()]).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-ppo-smoke-{}", std::process::id()));
    let a = trustrl_learn::runner::train(&cfg, &dir.join("a"), |_| {}).unwrap();
    // A random policy scores about 22; 30k steps of zoo PPO reliably pass 150.
    assert!(a.eval_mean_return >= 150.0, "eval return {}", a.eval_mean_return);
    for f in ["config.toml", "metrics.csv", "summary.json"] {
        assert!(dir.join("a").join(f).exists(), "{f} missing");
    }
    let metrics = std::fs::read_to_string(dir.join("a/metrics.csv")).unwrap();
    assert!(metrics.lines().next().unwrap().contains("approx_kl,clip_frac,explained_variance"));
    // Same seed, same machine: the same result, bit for bit.
    let b = trustrl_learn::runner::train(&cfg, &dir.join("b"), |_| {}).unwrap();
    assert_eq!(a.eval_mean_return, b.eval_mean_return);
    // Every logged value but the wall-clock rate (the last column) is identical.
    let strip = |m: &str| m.lines().map(|l| l.rsplit_once(',').map_or(l, |x| x.0).to_string()).collect::<Vec<_>>();
    let other = std::fs::read_to_string(dir.join("b/metrics.csv")).unwrap();
    assert!(strip(&metrics) == strip(&other), "two runs with the same seed logged different values");
    let _ = std::fs::remove_dir_all(&dir);
}
