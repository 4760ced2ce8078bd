//! Learning smoke tests for the continuous-control learners (seconds each): each must clearly beat
//! chance, which a broken gradient, target or action scaling would not.

use trustrl_learn::config::TrainConfig;

fn train(config: &str, overrides: &[&str]) -> f64 {
    let path = format!("{}/../../configs/{config}.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let cfg = TrainConfig::from_toml(&text, &overrides).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-smoke-{config}-{}", std::process::id()));
    let s = trustrl_learn::runner::train(&cfg, &dir, |_| {}).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    s.eval_mean_return
}

// Pendulum-v1: a random or untrained policy scores about -1200 to -1500; swinging up gets above -600.

#[test]
fn sac_learns_pendulum() {
    let r = train("sac-pendulum-fast", &["total_timesteps=4000", "eval_episodes=5"]);
    assert!(r >= -600.0, "SAC eval return {r}");
}

#[test]
fn td3_learns_pendulum() {
    let r = train(
        "td3-pendulum",
        &["total_timesteps=8000", "td3.learning_starts=1000", "td3.hidden=[64, 64]", "eval_episodes=5", "eval_freq=0"],
    );
    assert!(r >= -600.0, "TD3 eval return {r}");
}

#[test]
fn ddpg_learns_pendulum() {
    let r = train(
        "ddpg-pendulum",
        &[
            "total_timesteps=8000",
            "ddpg.learning_starts=1000",
            "ddpg.hidden=[64, 64]",
            "eval_episodes=5",
            "eval_freq=0",
        ],
    );
    assert!(r >= -600.0, "DDPG eval return {r}");
}

#[test]
fn gaussian_ppo_learns_the_arm() {
    // An untrained policy (mean action ~0) scores about -129 on TwoLinkArm-v0; reaching, above -70.
    let r = train("ppo-arm", &["total_timesteps=100000", "eval_freq=0"]);
    assert!(r >= -70.0, "PPO eval return {r}");
}
