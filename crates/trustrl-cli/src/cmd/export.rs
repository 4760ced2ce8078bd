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

/// Validates the run's exported policy (it must load) and copies it to `--out`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if !a.run.join("policy.json").exists() {
        return usage(format!(
            "{} holds no exported policy (policy.json); train with a network algorithm first",
            a.run.display()
        ));
    }
    let (doc, net) = trustrl_learn::export::read_policy(&a.run)?;
    std::fs::create_dir_all(&a.out)?;
    for f in ["policy.json", "policy.safetensors"] {
        std::fs::copy(a.run.join(f), a.out.join(f))?;
    }
    outln!(
        "exported {} policy for {} ({} layers, {} parameters) to {}",
        doc["action"]["kind"].as_str().unwrap_or("?"),
        doc["env"].as_str().unwrap_or("?"),
        net.layers().len(),
        net.num_params(),
        a.out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}
