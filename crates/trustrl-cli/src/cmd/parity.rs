use crate::usage;
use std::path::PathBuf;
use std::process::ExitCode;
use trustrl_env::parity::check_file;

#[derive(clap::Args)]
pub struct Args {
    /// Reference files in the format of `shared/parity/` (`<EnvId>.json` or `<EnvId>.table.json`).
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (mut files, mut steps, mut max_obs, mut failed) = (0usize, 0usize, 0.0f64, 0usize);
    for path in &args.files {
        let report = match check_file(path) {
            Ok(r) => r,
            Err(e) => return usage(e.to_string()),
        };
        files += 1;
        steps += report.steps;
        max_obs = max_obs.max(report.max_obs_delta);
        let what = if !report.table {
            format!(
                "{} episodes, {} steps, max |Δobs| {:.2e}, max |Δreward| {:.2e}",
                report.episodes, report.steps, report.max_obs_delta, report.max_reward_delta
            )
        } else {
            format!("table, {} state-action pairs", report.steps)
        };
        match report.mismatches.first() {
            None => outln!("ok    {} ({}): {what}", path.display(), report.env)?,
            Some(first) => {
                failed += 1;
                outln!(
                    "FAIL  {} ({}): {what}; {} mismatches, first: {first}",
                    path.display(),
                    report.env,
                    report.mismatches.len(),
                )?;
            }
        }
    }
    outln!(
        "{}: {files} files, {steps} steps compared, max |Δobs| {max_obs:.2e}, {failed} failed",
        if failed == 0 { "all ok" } else { "MISMATCH" }
    )?;
    Ok(if failed == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
