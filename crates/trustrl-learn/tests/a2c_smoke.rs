//! A learning smoke test for A2C (the on-policy learner with RMSprop, one full-batch step).

use trustrl_learn::config::TrainConfig;

#[test]
fn a2c_learns_cartpole() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/a2c-cartpole.toml")).unwrap();
    let cfg = TrainConfig::from_toml(&text, &["total_timesteps=100000".into(), "eval_episodes=5".into()]).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-a2c-smoke-{}", std::process::id()));
    let s = trustrl_learn::runner::train(&cfg, &dir, |_| {}).unwrap();
    // Random actions score about 22; 100k steps of zoo A2C reach the 500 cap on seed 0.
    assert!(s.eval_mean_return >= 200.0, "eval return {}", s.eval_mean_return);
    assert_eq!(s.updates, 100_000 / 40, "one gradient step per 8 × 5 rollout");
    let _ = std::fs::remove_dir_all(&dir);
}
