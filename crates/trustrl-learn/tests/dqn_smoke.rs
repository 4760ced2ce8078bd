//! A learning smoke test for DQN: clearly better than chance on CartPole within seconds.

use trustrl_learn::config::TrainConfig;

#[test]
fn dqn_learns_cartpole_beyond_chance() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/dqn-cartpole.toml")).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-dqn-smoke-{}", std::process::id()));
    let mut total = 0.0;
    for seed in [0u64, 1] {
        let overrides = [
            "total_timesteps=20000".to_string(),
            "dqn.hidden=[64, 64]".into(),
            "dqn.exploration_fraction=0.3".into(),
            format!("seed={seed}"),
        ];
        let cfg = TrainConfig::from_toml(&text, &overrides).unwrap();
        let s = trustrl_learn::runner::train(&cfg, &dir.join(seed.to_string()), |_| {}).unwrap();
        total += s.eval_mean_return;
    }
    // Random actions score about 22 and a constant action about 9; a broken DQN stays there.
    assert!(total / 2.0 >= 60.0, "mean eval return {}", total / 2.0);
    let _ = std::fs::remove_dir_all(&dir);
}
