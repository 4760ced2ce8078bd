//! `trustrl dataset`: writes an offline constraint-data file (Recovery RL's pre-training data for a
//! safety critic) that configs name with `risk.offline_data`.

use crate::usage;
use std::path::PathBuf;
use std::process::ExitCode;
use trustrl_env::offline::{constraint_data, offline_env};
use trustrl_learn::offline::Dataset;
use trustrl_learn::LearnError;

/// The most transitions one file may hold (each is 9 values; 10^7 is 360 MB).
const MAX_TRANSITIONS: usize = 10_000_000;

#[derive(clap::Args)]
pub struct Args {
    /// Environment with a generator: SafeNavigation-v0, SafeNavigation2-v0, SafePointMaze-v0.
    env_id: String,
    /// How many transitions the behaviour makes at most (the navigation generators can make fewer:
    /// their rollouts stop at a violation).
    #[arg(long, default_value_t = 20_000)]
    transitions: usize,
    /// Seed of the behaviour and of the environment's noise (same seed, same file).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The dataset file to write (safetensors), e.g. data/nav1-20k.safetensors.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing file.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let env = offline_env(&a.env_id).map_err(super::env_arg_error)?;
    if a.transitions == 0 || a.transitions > MAX_TRANSITIONS {
        return usage(format!("--transitions must be in [1, {MAX_TRANSITIONS}], got {}", a.transitions));
    }
    if a.out.exists() && !a.force {
        return usage(format!("{} exists already (pass --force to replace it)", a.out.display()));
    }
    let data = constraint_data(env.id, a.transitions, a.seed).map_err(super::env_arg_error)?;
    let dataset = Dataset::new(env.id, env.behaviour, a.seed, data)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    dataset.save(&a.out, a.force).map_err(|e| match e {
        LearnError::Config(m) => crate::UsageError(m).into(),
        other => anyhow::Error::from(other),
    })?;
    let m = &dataset.meta;
    outln!(
        "wrote {}: {} transitions, {} violations ({}, seed {})",
        a.out.display(),
        m.transitions,
        m.violations,
        m.env_id,
        m.seed
    )?;
    Ok(ExitCode::SUCCESS)
}
