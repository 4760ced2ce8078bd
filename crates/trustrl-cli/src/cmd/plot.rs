//! `trustrl plot`: learning curves (episode return against environment steps) of one or more runs,
//! grouped by configuration: the mean across seeds as a line, min–max across seeds as a band.

use crate::usage;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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
}

/// Font files tried for the labels (the image is drawn without text if none is found).
const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// `(timesteps, smoothed episode return)` of a run's metrics.csv, NaN rows skipped.
fn curve(run: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let path = run.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| crate::UsageError(format!("{}: {e}", path.display())))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(ts), Some(ret)) = (col("timesteps"), col("episode_return")) else {
        return usage(format!("{}: no timesteps/episode_return columns", path.display()));
    };
    let mut raw = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if let (Some(t), Some(r)) =
            (f.get(ts).and_then(|v| v.parse::<f64>().ok()), f.get(ret).and_then(|v| v.parse::<f64>().ok()))
        {
            if r.is_finite() {
                raw.push((t, r));
            }
        }
    }
    // A trailing moving average over 10 reports, as training curves are usually shown.
    Ok(raw
        .iter()
        .enumerate()
        .map(|(i, &(t, _))| {
            let w = &raw[i.saturating_sub(9)..=i];
            (t, w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64)
        })
        .collect())
}

/// Linear interpolation of a sorted curve at `x` (clamped at the ends).
fn at(c: &[(f64, f64)], x: f64) -> f64 {
    match c.iter().position(|p| p.0 >= x) {
        Some(0) => c[0].1,
        Some(i) => {
            let ((x0, y0), (x1, y1)) = (c[i - 1], c[i]);
            if x1 > x0 {
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            } else {
                y1
            }
        }
        None => c.last().map_or(f64::NAN, |p| p.1),
    }
}

/// The config name of a run folder: the name without a trailing `-s<seed>`.
fn group(run: &Path) -> String {
    let name = run.file_name().and_then(|n| n.to_str()).unwrap_or("run");
    match name.rsplit_once("-s") {
        Some((head, seed)) if !seed.is_empty() && seed.chars().all(|c| c.is_ascii_digit()) => head.to_string(),
        _ => name.to_string(),
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.points < 2 {
        return usage("--points must be at least 2");
    }
    let mut groups: BTreeMap<String, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for r in &a.runs {
        let c = curve(r)?;
        if c.is_empty() {
            return usage(format!("{}: no finished episodes in metrics.csv", r.display()));
        }
        groups.entry(group(r)).or_default().push(c);
    }
    let x_max = groups.values().flatten().filter_map(|c| c.last().map(|p| p.0)).fold(0.0, f64::max);
    let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut series = Vec::new();
    for (name, curves) in &groups {
        let grid: Vec<f64> = (0..a.points).map(|i| x_max * i as f64 / (a.points - 1) as f64).collect();
        let rows: Vec<(f64, f64, f64, f64)> = grid
            .iter()
            .map(|&x| {
                let ys: Vec<f64> = curves.iter().map(|c| at(c, x)).collect();
                let mean = ys.iter().sum::<f64>() / ys.len() as f64;
                let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (x, mean, lo, hi)
            })
            .collect();
        for r in &rows {
            y_min = y_min.min(r.2);
            y_max = y_max.max(r.3);
        }
        series.push((format!("{name} ({} run{})", curves.len(), if curves.len() == 1 { "" } else { "s" }), rows));
    }
    let text = FONTS.iter().find_map(|f| std::fs::read(f).ok()).is_some_and(|bytes| {
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
    });
    let pad = ((y_max - y_min) * 0.05).max(1e-6);
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(&a.out, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root);
        chart.margin(20);
        if text {
            chart
                .caption("episode return (mean, min–max over seeds)", ("sans-serif", 22))
                .x_label_area_size(40)
                .y_label_area_size(60);
        }
        let mut chart = chart.build_cartesian_2d(0.0..x_max.max(1.0), (y_min - pad)..(y_max + pad))?;
        if text {
            chart.configure_mesh().x_desc("environment steps").y_desc("episode return").draw()?;
        } else {
            chart.configure_mesh().disable_x_mesh().disable_y_mesh().draw()?;
        }
        for (i, (label, rows)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let band: Vec<(f64, f64)> =
                rows.iter().map(|r| (r.0, r.3)).chain(rows.iter().rev().map(|r| (r.0, r.2))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2))))?;
            let line = chart.draw_series(LineSeries::new(rows.iter().map(|r| (r.0, r.1)), color.stroke_width(2)))?;
            if text {
                line.label(label.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            }
        }
        if text {
            chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", a.out.display()))?;
    println!("wrote {} ({} curves from {} runs)", a.out.display(), series.len(), a.runs.len());
    Ok(ExitCode::SUCCESS)
}
