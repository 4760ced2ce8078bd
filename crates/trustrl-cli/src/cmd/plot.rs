//! `trustrl plot`: learning curves (episode return against environment steps) of one or more runs,
//! grouped by configuration: the mean across seeds as a line, min–max across seeds as a band. When
//! the runs paid costs, a second panel draws episode cost with the cost limit as a dashed line.

use crate::usage;
use std::path::PathBuf;
use std::process::ExitCode;
use trustrl_report::plot::draw;

#[derive(clap::Args)]
pub struct Args {
    /// Run folders written by `trustrl train` (runs of one config with different seeds are averaged).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output image (PNG).
    #[arg(long)]
    out: PathBuf,
    /// Points of the common step grid the curves are resampled on.
    #[arg(long, default_value_t = 100)]
    points: usize,
    /// Draw this cost limit as a line on the cost panel (default: the runs' own, from summary.json).
    #[arg(long)]
    cost_limit: Option<f64>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.points < 2 {
        return usage("--points must be at least 2");
    }
    // A cost limit from the option, else from the first run whose summary names one.
    let limit = a.cost_limit.or_else(|| {
        a.runs.iter().find_map(|r| {
            let text = std::fs::read_to_string(r.join("summary.json")).ok()?;
            serde_json::from_str::<serde_json::Value>(&text).ok()?.get("cost_limit")?.as_f64()
        })
    });
    let n = draw(&a.runs, &a.out, a.points, limit).map_err(super::report_error)?;
    outln!("wrote {} ({n} curves from {} runs)", a.out.display(), a.runs.len())?;
    Ok(ExitCode::SUCCESS)
}
