use super::env_arg_error;
use crate::usage;
use std::process::ExitCode;
use std::time::Instant;
use trustrl_env::vector::{Autoreset, RandomPolicy, Rollout, VecActions, VecConfig, VecEnv};
use trustrl_env::{make, DynEnv};

#[derive(clap::Subcommand)]
pub enum Bench {
    /// Environment stepping throughput with random actions (autoreset included).
    Env(EnvArgs),
}

#[derive(clap::Args)]
pub struct EnvArgs {
    /// Environment ID, e.g. CartPole-v1 (see `trustrl envs`).
    id: String,
    /// Number of copies; more than 1 steps a vector environment.
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Total environment steps to time.
    #[arg(long, default_value_t = 5_000_000)]
    steps: u64,
    /// Threads stepping a vector environment (the calling thread included).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// With several copies: steps per copy collected per call of `VecEnv::rollout` (random policy
    /// evaluated on the stepping threads); 1 calls `VecEnv::step` once per batch instead.
    #[arg(long, default_value_t = 128)]
    segment: usize,
    /// Autoreset mode of a vector environment.
    #[arg(long, value_enum, default_value_t = AutoresetArg::NextStep)]
    autoreset: AutoresetArg,
    /// Seed of the environments (and so of their random actions).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object (`steps_per_s` is total environment steps per second).
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum AutoresetArg {
    NextStep,
    SameStep,
}

pub fn run(b: Bench) -> anyhow::Result<ExitCode> {
    match b {
        Bench::Env(a) => bench_env(a),
    }
}

/// Steps one environment with actions from its own seeded RNG, resetting when an episode ends.
fn single(env: &mut dyn DynEnv, steps: u64, seed: u64) -> anyhow::Result<u64> {
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    env.reset_into(Some(seed), &mut obs)?;
    let mut episodes = 0;
    for _ in 0..steps {
        let t = env.step_random_into(&mut obs)?;
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs)?;
            episodes += 1;
        }
    }
    std::hint::black_box(&obs);
    Ok(episodes)
}

fn bench_env(a: EnvArgs) -> anyhow::Result<ExitCode> {
    if a.envs == 0 || a.threads == 0 || a.steps == 0 || a.segment == 0 {
        return usage("--envs, --threads, --steps and --segment must be at least 1");
    }
    let autoreset = match a.autoreset {
        AutoresetArg::NextStep => Autoreset::NextStep,
        AutoresetArg::SameStep => Autoreset::SameStep,
    };
    let mut env = make(&a.id).map_err(env_arg_error)?;
    let (seconds, steps, threads) = if a.envs == 1 && a.threads == 1 {
        let t0 = Instant::now();
        single(env.as_mut(), a.steps, a.seed)?;
        (t0.elapsed().as_secs_f64(), a.steps, 1)
    } else {
        let config = VecConfig { autoreset, threads: a.threads };
        let mut venv = VecEnv::from_fn(a.envs, config, |_| make(&a.id)).map_err(env_arg_error)?;
        venv.reset(Some(a.seed))?;
        let batches = a.steps.div_ceil(a.envs as u64);
        let t0 = Instant::now();
        if a.segment == 1 {
            for _ in 0..batches {
                venv.step(VecActions::Random)?;
            }
        } else {
            let policy = RandomPolicy(venv.action_space().clone());
            let mut rollout = Rollout::default();
            let segments = batches.div_ceil(a.segment as u64);
            for _ in 0..segments {
                venv.rollout(a.segment, &policy, &mut rollout)?;
            }
        }
        std::hint::black_box(venv.obs());
        let batches = if a.segment == 1 { batches } else { batches.div_ceil(a.segment as u64) * a.segment as u64 };
        (t0.elapsed().as_secs_f64(), batches * a.envs as u64, venv.threads())
    };
    let steps_per_s = steps as f64 / seconds;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "env": a.id, "envs": a.envs, "threads": threads, "steps": steps,
                "segment": if a.envs == 1 && a.threads == 1 { 1 } else { a.segment },
                "seconds": seconds, "steps_per_s": steps_per_s,
                "autoreset": match autoreset { Autoreset::NextStep => "next-step", Autoreset::SameStep => "same-step" },
            })
        );
    } else {
        println!(
            "{}: {} env(s), {} thread(s): {} steps in {:.3} s = {:.2} M steps/s",
            a.id,
            a.envs,
            threads,
            steps,
            seconds,
            steps_per_s / 1e6
        );
    }
    Ok(ExitCode::SUCCESS)
}
