//! Every learner ends bit for bit the same on one, two and three update threads: the networks
//! run side by side and large products split, but no value depends on which thread computed it.
//! The shapes are large enough (batch 256, 256-wide layers) that the splits actually happen.

use trustrl_learn::config::TrainConfig;
use trustrl_learn::runner::checkpoint::Checkpoint;
use trustrl_learn::runner::{run, Outcome, RunOptions};

fn train(name: &str, toml: &str, threads: usize) -> (Checkpoint, Vec<u8>, f64) {
    let cfg = TrainConfig::from_toml(&format!("{toml}threads = {threads}\n"), &[]).unwrap();
    let dir = std::env::temp_dir().join(format!("trustrl-threads-{name}-{threads}-{}", std::process::id()));
    let s = match run(&cfg, &dir, &RunOptions::default(), |_| {}).unwrap() {
        Outcome::Finished(s) => s,
        other => panic!("{other:?}"),
    };
    let ck = Checkpoint::read(&dir).unwrap().without("driver");
    let policy = std::fs::read(dir.join("policy.safetensors")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (ck, policy, s.eval_mean_return)
}

fn check(name: &str, toml: &str) {
    let (ck1, p1, r1) = train(name, toml, 1);
    for threads in [2, 3] {
        let (ck, p, r) = train(name, toml, threads);
        assert!(p == p1, "{name}: the exported policy differs on {threads} threads");
        assert!(ck == ck1, "{name}: weights, moments or buffers differ on {threads} threads");
        assert_eq!(r.to_bits(), r1.to_bits(), "{name}");
    }
}

const RUN: &str = "eval_episodes = 2\n";

#[test]
fn ppo_and_a2c_do_not_depend_on_the_threads() {
    check(
        "ppo",
        &format!(
            "env = \"CartPole-v1\"\nalgo = \"ppo\"\ntotal_timesteps = 2048\n{RUN}[ppo]\nn_envs = 4\nn_steps = 128\n\
             batch_size = 256\nn_epochs = 2\nhidden = [256, 256]\n"
        ),
    );
    check("a2c", &format!("env = \"Acrobot-v1\"\nalgo = \"a2c\"\ntotal_timesteps = 2000\n{RUN}[a2c]\nn_envs = 8\n"));
}

#[test]
fn dqn_does_not_depend_on_the_threads() {
    check(
        "dqn",
        &format!(
            "env = \"CartPole-v1\"\nalgo = \"dqn\"\ntotal_timesteps = 1500\n{RUN}[dqn]\nlearning_starts = 600\n\
             batch_size = 256\ntrain_freq = 100\ngradient_steps = 4\nhidden = [256, 256]\ndouble_dqn = true\n"
        ),
    );
}

#[test]
fn sac_td3_and_ddpg_do_not_depend_on_the_threads() {
    for algo in ["sac", "td3", "ddpg"] {
        check(
            algo,
            &format!(
                "env = \"Pendulum-v1\"\nalgo = \"{algo}\"\ntotal_timesteps = 400\n{RUN}[{algo}]\nlearning_starts = 300\n\
                 batch_size = 256\nhidden = [256, 256]\n"
            ),
        );
    }
}

#[test]
fn a_thread_count_out_of_range_is_refused_with_its_key() {
    for (algo, env) in [
        ("ppo", "CartPole-v1"),
        ("a2c", "CartPole-v1"),
        ("dqn", "CartPole-v1"),
        ("sac", "Pendulum-v1"),
        ("td3", "Pendulum-v1"),
        ("ddpg", "Pendulum-v1"),
    ] {
        for bad in [0, 65] {
            let toml =
                format!("env = \"{env}\"\nalgo = \"{algo}\"\ntotal_timesteps = 1000\n[{algo}]\nthreads = {bad}\n");
            let e =
                TrainConfig::from_toml(&toml, &[]).err().unwrap_or_else(|| panic!("{algo}: threads = {bad} accepted"));
            assert!(e.to_string().contains(&format!("{algo}.threads")), "{algo}: {e}");
        }
    }
}
