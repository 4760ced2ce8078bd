use crate::usage;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// A run folder written by `trustrl train`.
    run: PathBuf,
    /// Where to write policy.json and policy.safetensors.
    #[arg(long)]
    out: PathBuf,
}

/// Validates the run's exported policy (it must load and fit its environment) and copies it to `--out`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if !a.run.join("policy.json").exists() {
        return usage(format!(
            "{} holds no exported policy (policy.json); train with a network algorithm first",
            a.run.display()
        ));
    }
    let (doc, policy) = trustrl_learn::export::load_policy(&a.run).map_err(super::policy_arg_error)?;
    std::fs::create_dir_all(&a.out)?;
    for f in ["policy.json", "policy.safetensors"] {
        std::fs::copy(a.run.join(f), a.out.join(f))?;
    }
    outln!(
        "exported {} policy for {} ({} layers, {} parameters) to {}",
        doc["action"]["kind"].as_str().unwrap_or("?"),
        doc["env"].as_str().unwrap_or("?"),
        policy.net.layers().len(),
        policy.net.num_params(),
        a.out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}
