//! Learning-curve plots of run folders: return and cost against environment steps (mean and
//! min–max over seeds, grouped by config), training return against catastrophes, and Recovery RL's
//! successes-per-violation curve. `trustrl plot`, `trustrl study` and the Python package's
//! `trustrl.study` / `trustrl.sweep` draw with these.

use crate::{ReportError, Result};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Font files tried for the labels (the image is drawn without text if none is found).
const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the first font of `FONTS` (DejaVu Sans) found, once per process; whether labels can be drawn.
pub fn labels_font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(|| {
        FONTS.iter().find_map(|f| std::fs::read(f).ok()).is_some_and(|bytes| {
            // plotters keeps the font for the process: leaked once, not per plot.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        })
    })
}

/// `(timesteps, smoothed value)` of a metrics.csv column, NaN rows skipped.
fn curve(run: &Path, column: &str) -> Result<Vec<(f64, f64)>> {
    let raw = raw_curve(run, column)?;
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

/// `(timesteps, value)` of a metrics.csv column, NaN rows skipped.
fn raw_curve(run: &Path, column: &str) -> Result<Vec<(f64, f64)>> {
    let path = run.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| ReportError::Input(format!("{}: {e}", path.display())))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(ts), Some(ret)) = (col("timesteps"), col(column)) else {
        return Err(ReportError::Input(format!("{}: no timesteps/{column} columns", path.display())));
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
    Ok(raw)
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
pub fn group(run: &Path) -> String {
    let name = run.file_name().and_then(|n| n.to_str()).unwrap_or("run");
    match name.rsplit_once("-s") {
        Some((head, seed)) if !seed.is_empty() && seed.chars().all(|c| c.is_ascii_digit()) => head.to_string(),
        _ => name.to_string(),
    }
}

/// One row of a curve: `(x, mean, min, max)` across seeds.
type Row = (f64, f64, f64, f64);

/// One panel's series: label and rows.
type Series = Vec<(String, Vec<Row>)>;

/// Groups runs by config and resamples `column` on a common grid.
fn series(runs: &[PathBuf], column: &str, points: usize) -> Result<Series> {
    let mut groups: BTreeMap<String, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for r in runs {
        let c = curve(r, column)?;
        if c.is_empty() {
            return Err(ReportError::Input(format!("{}: no finished episodes in metrics.csv", r.display())));
        }
        groups.entry(group(r)).or_default().push(c);
    }
    let x_max = groups.values().flatten().filter_map(|c| c.last().map(|p| p.0)).fold(0.0, f64::max);
    let grid: Vec<f64> = (0..points).map(|i| x_max * i as f64 / (points - 1) as f64).collect();
    Ok(groups
        .iter()
        .map(|(name, curves)| {
            (format!("{name} ({} run{})", curves.len(), if curves.len() == 1 { "" } else { "s" }), rows(curves, &grid))
        })
        .collect())
}

/// The mean and min–max of one config's curves (one per seed) on the points of `grid` they
/// cover, ending at the last step any of them logged: a run is not extended past its own end (a
/// 50k-step run beside a 100k-step one stops at 50k), and at each point only the runs that got
/// that far are taken.
fn rows(curves: &[Vec<(f64, f64)>], grid: &[f64]) -> Vec<Row> {
    let end = |c: &Vec<(f64, f64)>| c.last().map_or(f64::NEG_INFINITY, |p| p.0);
    let last = curves.iter().map(end).fold(f64::NEG_INFINITY, f64::max);
    let mut xs: Vec<f64> = grid.iter().copied().filter(|&x| x < last).collect();
    xs.push(last);
    xs.iter()
        .map(|&x| {
            let ys: Vec<f64> = curves.iter().filter(|c| end(c) >= x).map(|c| at(c, x)).collect();
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (x, mean, lo, hi)
        })
        .collect()
}

/// Draws episode return against steps, and below it episode cost with the limit as a dashed line
/// when any run paid a cost (or a limit is given). Returns the number of curves per panel.
pub fn draw(runs: &[PathBuf], out: &Path, points: usize, cost_limit: Option<f64>) -> Result<usize> {
    let returns = series(runs, "episode_return", points)?;
    let costs = series(runs, "episode_cost", points).ok();
    let costs = costs.filter(|c| cost_limit.is_some() || c.iter().any(|(_, rows)| rows.iter().any(|r| r.3 > 0.0)));
    let text = labels_font();
    let height = if costs.is_some() { 960 } else { 600 };
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(out, (960, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels: Vec<_> = match &costs {
            Some(c) => {
                let (top, bottom) = root.split_vertically(height / 2);
                vec![(top, &returns, "episode return", None), (bottom, c, "episode cost", cost_limit)]
            }
            None => vec![(root.clone(), &returns, "episode return", None)],
        };
        for (area, series, what, limit) in panels {
            panel(&area, series, what, "environment steps", limit, text)?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| ReportError::Draw(format!("{}: {e}", out.display())))?;
    Ok(returns.len())
}

/// The safety-layer view of a study: per config, the training episode return (mean over seeds)
/// against the catastrophes paid so far (mean over seeds), traced through training, so that a
/// shielded config's curve climbs along the left edge while an unshielded one drifts right.
/// Draws nothing and returns `false` when no run had a catastrophe.
pub fn draw_catastrophes(runs: &[PathBuf], out: &Path, points: usize) -> Result<bool> {
    // Per config: the runs' return curves and their cumulative-catastrophe curves.
    type Curves = Vec<Vec<(f64, f64)>>;
    let mut groups: BTreeMap<String, (Curves, Curves)> = BTreeMap::new();
    for r in runs {
        let (ret, cat) = (curve(r, "episode_return")?, raw_curve(r, "catastrophes")?);
        if ret.is_empty() || cat.is_empty() {
            continue;
        }
        let g = groups.entry(group(r)).or_default();
        g.0.push(ret);
        g.1.push(cat);
    }
    let any = groups.values().any(|g| g.1.iter().any(|c| c.last().is_some_and(|p| p.1 > 0.0)));
    if !any {
        return Ok(false);
    }
    let x_max = groups.values().flat_map(|g| &g.0).filter_map(|c| c.last().map(|p| p.0)).fold(0.0, f64::max);
    let grid: Vec<f64> = (0..points).map(|i| x_max * i as f64 / (points - 1) as f64).collect();
    let traces: Vec<(String, Vec<(f64, f64)>)> = groups
        .iter()
        .map(|(name, (ret, cat))| {
            let (r, c) = (rows(ret, &grid), rows(cat, &grid));
            (format!("{name} ({} runs)", ret.len()), c.iter().zip(&r).map(|(c, r)| (c.1, r.1)).collect())
        })
        .collect();
    let text = labels_font();
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(out, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let pts = traces.iter().flat_map(|t| &t.1);
        let c_max = pts.clone().map(|p| p.0).fold(1.0, f64::max);
        let (y_min, y_max) = pts.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
        let pad = ((y_max - y_min) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(&root);
        chart.margin(20);
        if text {
            chart
                .caption("training return against catastrophes so far (means over seeds)", ("sans-serif", 22))
                .x_label_area_size(40)
                .y_label_area_size(60);
        }
        let mut chart = chart.build_cartesian_2d(-0.02 * c_max..c_max * 1.05, (y_min - pad)..(y_max + pad))?;
        if text {
            chart.configure_mesh().x_desc("cumulative training catastrophes").y_desc("episode return").draw()?;
        } else {
            chart.configure_mesh().disable_x_mesh().disable_y_mesh().draw()?;
        }
        for (i, (label, trace)) in traces.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            if let Some(&end) = trace.last() {
                chart.draw_series(std::iter::once(Circle::new(end, 5, color.filled())))?;
            }
            let line = chart.draw_series(LineSeries::new(trace.iter().copied(), color.stroke_width(2)))?;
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
    draw().map_err(|e| ReportError::Draw(format!("{}: {e}", out.display())))?;
    Ok(true)
}

/// Recovery RL's curve: per config, (successes + 1) / (violations + 1) over the training episodes
/// so far ([`trustrl_learn::study::ratio_curve`]) against training episodes, over the first
/// `episodes` of each run (all when `None`); mean and min–max over seeds. Draws nothing and returns
/// `false` when no run reached the goal in them (or none has an `episodes.csv`).
pub fn draw_ratio(runs: &[PathBuf], out: &Path, episodes: Option<usize>) -> Result<bool> {
    let mut groups: BTreeMap<String, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    let mut any_success = false;
    for r in runs {
        let Some(mut e) = trustrl_learn::study::read_episodes(r)? else { continue };
        e.truncate(episodes.unwrap_or(usize::MAX));
        any_success |= e.iter().any(|o| o.success);
        let curve = trustrl_learn::study::ratio_curve(&e);
        if !curve.is_empty() {
            groups
                .entry(group(r))
                .or_default()
                .push(curve.iter().enumerate().map(|(k, &v)| ((k + 1) as f64, v)).collect());
        }
    }
    if !any_success {
        return Ok(false);
    }
    // Every episode is a point: a few hundred per run.
    let last = groups.values().flatten().map(Vec::len).max().unwrap_or(1);
    let grid: Vec<f64> = (1..=last).map(|k| k as f64).collect();
    let series: Series = groups
        .iter()
        .map(|(name, curves)| {
            (format!("{name} ({} run{})", curves.len(), if curves.len() == 1 { "" } else { "s" }), rows(curves, &grid))
        })
        .collect();
    let text = labels_font();
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(out, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        panel(&root, &series, "(successes + 1) / (violations + 1)", "training episodes", None, text)?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| ReportError::Draw(format!("{}: {e}", out.display())))?;
    Ok(true)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    series: &Series,
    what: &str,
    x_desc: &str,
    limit: Option<f64>,
    text: bool,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let x_max = series.iter().flat_map(|s| s.1.last()).map(|r| r.0).fold(0.0, f64::max);
    let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in series.iter().flat_map(|s| &s.1) {
        y_min = y_min.min(r.2);
        y_max = y_max.max(r.3);
    }
    if let Some(l) = limit {
        (y_min, y_max) = (y_min.min(l), y_max.max(l));
    }
    let pad = ((y_max - y_min) * 0.05).max(1e-6);
    let mut chart = ChartBuilder::on(area);
    chart.margin(20);
    if text {
        chart
            .caption(format!("{what} (mean, min–max over seeds)"), ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = chart.build_cartesian_2d(0.0..x_max.max(1.0), (y_min - pad)..(y_max + pad))?;
    if text {
        chart.configure_mesh().x_desc(x_desc).y_desc(what).draw()?;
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
    if let Some(l) = limit {
        let dashes = DashedLineSeries::new(vec![(0.0, l), (x_max.max(1.0), l)], 10, 6, BLACK.stroke_width(2));
        let drawn = chart.draw_series(dashes)?;
        if text {
            drawn.label(format!("cost limit {l}")).legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
    }
    if text {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_catastrophe_plot_is_drawn_only_when_some_run_had_one() {
        let dir = std::env::temp_dir().join(format!("trustrl-plot-cat-{}", std::process::id()));
        let write = |name: &str, per_report: u64| {
            let run = dir.join(name);
            std::fs::create_dir_all(&run).unwrap();
            let mut csv = String::from("timesteps,episode_return,episode_cost,catastrophes\n");
            for i in 0..20u64 {
                csv += &format!("{},{},0,{}\n", i * 100, i as f64, i * per_report);
            }
            std::fs::write(run.join("metrics.csv"), csv).unwrap();
            run
        };
        let safe = vec![write("shielded-s0", 0), write("shielded-s1", 0)];
        let out = dir.join("c.png");
        assert!(!draw_catastrophes(&safe, &out, 20).unwrap());
        assert!(!out.exists());
        let both = [safe, vec![write("plain-s0", 3)]].concat();
        assert!(draw_catastrophes(&both, &out, 20).unwrap());
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_ratio_plot_is_drawn_only_when_some_run_reached_the_goal() {
        let dir = std::env::temp_dir().join(format!("trustrl-plot-ratio-{}", std::process::id()));
        let write = |name: &str, success: u8| {
            let run = dir.join(name);
            std::fs::create_dir_all(&run).unwrap();
            let mut csv = String::from("episode,timesteps,return,cost,length,success,catastrophes\n");
            for k in 0..30 {
                csv += &format!("{k},{},-1,0,10,{},{}\n", 10 * (k + 1), success * u8::from(k % 2 == 0), k % 3);
            }
            std::fs::write(run.join("episodes.csv"), csv).unwrap();
            run
        };
        let out = dir.join("ratio.png");
        let never = vec![write("sac-s0", 0), write("sac-s1", 0)];
        assert!(!draw_ratio(&never, &out, None).unwrap());
        assert!(!out.exists());
        let both = [never, vec![write("rrl-s0", 1)]].concat();
        // The first episode of rrl-s0 succeeds: within 1 episode there is a success to draw.
        assert!(draw_ratio(&both, &out, Some(1)).unwrap());
        assert!(draw_ratio(&both, &out, None).unwrap());
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_config_s_curve_ends_where_its_runs_end() {
        let grid: Vec<f64> = (0..=10).map(|i| i as f64 * 10.0).collect(); // 0, 10, …, 100
                                                                          // One config whose seeds stopped at 50 and 45.
        let short = [vec![(0.0, 0.0), (50.0, 10.0)], vec![(0.0, 2.0), (45.0, 2.0)]];
        let r = rows(&short, &grid);
        assert_eq!(r.iter().map(|r| r.0).collect::<Vec<_>>(), [0.0, 10.0, 20.0, 30.0, 40.0, 50.0]);
        assert_eq!(r[0], (0.0, 1.0, 0.0, 2.0));
        assert_eq!(r[2], (20.0, 3.0, 2.0, 4.0)); // (4 + 2) / 2
                                                 // Past 45 only the seed that got to 50 is left.
        assert_eq!(r[5], (50.0, 10.0, 10.0, 10.0));
        // The last logged step is a point even off the grid.
        let r = rows(&[vec![(0.0, 1.0), (33.0, 1.0)]], &grid);
        assert_eq!(r.iter().map(|r| r.0).collect::<Vec<_>>(), [0.0, 10.0, 20.0, 30.0, 33.0]);
        // A run reaching the grid's end is drawn to it.
        assert_eq!(rows(&[vec![(5.0, 1.0), (100.0, 3.0)]], &grid).last(), Some(&(100.0, 3.0, 3.0, 3.0)));
    }
}
