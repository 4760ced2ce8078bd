//! A learning smoke test for REINFORCE with a baseline.

use trustrl_learn::config::TrainConfig;

#[test]
fn reinforce_learns_cartpole() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/reinforce-cartpole.toml")).unwrap();
    let cfg = TrainConfig::from_toml(&text, &["total_timesteps=60000".into(), "eval_episodes=5".into()]).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-reinforce-smoke-{}", std::process::id()));
    let s = trustrl_learn::runner::train(&cfg, &dir, |_| {}).unwrap();
    // Random actions score about 22; 60k steps reach the 400s on seed 0.
    assert!(s.eval_mean_return >= 120.0, "eval return {}", s.eval_mean_return);
    assert!(s.env_steps >= 60_000, "whole episodes up to the budget");
    let _ = std::fs::remove_dir_all(&dir);
}
