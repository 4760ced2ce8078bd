//! `trustrl stress`: exported policies evaluated over a grid of shifted environments
//! ([`trustrl_learn::stress`]), reported in `DIR`:
//! - `stress.json`: everything (provenance, the grid, every cell's episodes and statistics, the
//!   rank correlations), machine readable;
//! - `cells.csv`: one row per run and grid cell: `run`, the axis values, `mean_return`,
//!   `mean_cost`, `catastrophe_rate`, `cvar10_return`, `episodes`, `steps`;
//! - `stress.md` and `stress.html` (self-contained: the PNGs embedded as base64 `data:` URIs): the
//!   provenance, a summary per run (nominal, worst cell, mean over cells), a table per metric with
//!   the runs side by side, and with two runs or more the Spearman table between nominal and
//!   shifted scores (the under-specification view, D'Amour et al. 2020);
//! - PNGs: one axis: `return.png` (mean return against the axis, one line per run) and, where some
//!   cell had catastrophes, `catastrophes.png`; two axes: `heatmap-<run>.png` per run (mean return,
//!   the values written in the cells up to 15 × 15); more axes: none (the tables hold the cells).
//!
//! A `DIR` that holds files is refused unless `--force`, which replaces an earlier stress report
//! (only the report's own files are removed; a folder without `stress.json` is not touched).

use crate::usage;
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use trustrl_learn::stress::{Axis, AxisKind, StressGrid, StressOptions, StressReport, StressRun};
use trustrl_learn::LearnError;

#[derive(clap::Args)]
pub struct Args {
    /// Run folders written by `trustrl train` (or folders written by `trustrl export`); several
    /// are reported side by side.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// An axis of the grid, NAME=lo:hi:n (n evenly spaced values, both ends included) or
    /// NAME=v1,v2,... (repeatable; the grid is the product). NAME: a physical parameter of the
    /// environment (values are scales of its nominal value, e.g. masspole=0.5:1.5:11),
    /// action_delay / observation_delay (whole steps ≥ 0), observation_noise / action_noise
    /// (std ≥ 0), actuator_gain (gain), disturbance (strength in [0, 1]). Without any axis, only
    /// the nominal environment is evaluated.
    #[arg(long = "axis", value_name = "NAME=RANGE")]
    axes: Vec<String>,
    /// Steps each random push of the disturbance axis lasts: 1 draws a new push every step (white
    /// noise); longer pushes are sustained (a gust, a shove).
    #[arg(long, value_name = "STEPS", default_value_t = 1)]
    disturbance_duration: u32,
    /// Episodes per cell (all run at once, as one batch).
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Seed of episode 0 of every cell (episode i uses seed + i in every cell and run).
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// Worker threads over the cells; default: the available cores. Results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Report folder. One that holds files is refused, unless --force.
    #[arg(long)]
    out: PathBuf,
    /// Replace an earlier stress report in the report folder (only its own files are removed).
    #[arg(long)]
    force: bool,
}

/// The files a report writes (and `--force` removes): these, and `heatmap-*.png`.
const REPORT_FILES: &[&str] =
    &["stress.json", "stress.md", "stress.html", "cells.csv", "return.png", "catastrophes.png"];

fn is_report_file(name: &str) -> bool {
    REPORT_FILES.contains(&name) || (name.starts_with("heatmap-") && name.ends_with(".png"))
}

/// Refuses a report folder that holds files, unless `force` and it holds an earlier report; then
/// that report's files are removed.
fn prepare(out: &Path, force: bool) -> anyhow::Result<()> {
    if out.exists() && !out.is_dir() {
        return usage(format!("{} is a file, not a report folder", out.display()));
    }
    let entries: Vec<String> = match std::fs::read_dir(out) {
        Ok(rd) => rd.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return usage(format!("{}: {e}", out.display())),
    };
    if entries.is_empty() {
        return Ok(std::fs::create_dir_all(out)?);
    }
    let mut shown: Vec<&str> = entries.iter().map(String::as_str).take(5).collect();
    shown.sort();
    if !force {
        return usage(format!(
            "{} already holds files ({}{}); choose another --out, or replace an earlier stress report with --force",
            out.display(),
            shown.join(", "),
            if entries.len() > 5 { ", ..." } else { "" }
        ));
    }
    if !entries.iter().any(|e| e == "stress.json") {
        return usage(format!(
            "{}: --force replaces an earlier stress report, and this folder holds none (no stress.json); choose another --out",
            out.display()
        ));
    }
    for e in entries.iter().filter(|e| is_report_file(e)) {
        let p = out.join(e);
        if p.symlink_metadata().is_ok_and(|m| m.is_file()) {
            std::fs::remove_file(&p)?;
        }
    }
    Ok(())
}

/// One run as given on the command line.
struct RunInfo {
    name: String,
    dir: PathBuf,
    /// `config.toml` of a run folder (an exported folder has none).
    config: Option<PathBuf>,
}

/// Run names: folder names, or the paths where two folders share a name.
fn names(runs: &[PathBuf]) -> Vec<String> {
    let base: Vec<String> = runs
        .iter()
        .map(|r| r.file_name().map_or_else(|| r.display().to_string(), |n| n.to_string_lossy().into_owned()))
        .collect();
    let unique = base.iter().enumerate().all(|(i, n)| !base[..i].contains(n));
    if unique {
        base
    } else {
        runs.iter().map(|r| r.display().to_string()).collect()
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.episodes == 0 {
        return usage("--episodes must be at least 1");
    }
    let threads = match a.threads {
        Some(0) => return usage("--threads must be at least 1"),
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let axes = a.axes.iter().map(|s| Axis::parse(s)).collect::<Result<Vec<_>, _>>().map_err(config_usage)?;
    if a.disturbance_duration == 0 {
        return usage("--disturbance-duration must be at least 1 step");
    }
    let grid = StressGrid::new(axes).and_then(|g| g.with_disturbance_duration(a.disturbance_duration));
    let grid = grid.map_err(config_usage)?;
    let registry = trustrl_learn::registry();
    let mut infos = Vec::new();
    let mut loaded = Vec::new();
    for (dir, name) in a.runs.iter().zip(names(&a.runs)) {
        let (_, policy, spec) = super::run_policy(dir)?;
        // The axes against this run's environment: a bad axis is the user's (exit 2).
        grid.target(&spec, &registry).map_err(|e| config_usage(prefix(&name, e)))?;
        let config = Some(dir.join("config.toml")).filter(|p| p.exists());
        infos.push(RunInfo { name, dir: dir.clone(), config });
        loaded.push((policy, spec));
    }
    prepare(&a.out, a.force)?;
    let runs: Vec<StressRun> = infos
        .iter()
        .zip(&loaded)
        .map(|(i, (p, spec))| StressRun { name: i.name.clone(), policy: p, env: spec.clone() })
        .collect();
    let opts = StressOptions { episodes: a.episodes, seed: a.seed, threads };
    let t0 = std::time::Instant::now();
    let report = trustrl_learn::stress::run(&grid, &runs, &registry, &opts)?;
    let wall = t0.elapsed().as_secs_f64();
    let prov = Provenance::now(threads, wall, report.steps);
    let pngs = draw(&report, &a.out)?;
    write_json(&report, &prov, &infos, &a.out)?;
    std::fs::write(a.out.join("cells.csv"), cells_csv(&report))?;
    let doc = document(&report, &prov, &infos, &pngs);
    std::fs::write(a.out.join("stress.md"), markdown(&doc))?;
    std::fs::write(a.out.join("stress.html"), html(&doc, &a.out)?)?;
    for r in &report.runs {
        let w = &r.cells[r.worst_cell];
        outln!(
            "{}: nominal return {:.2}; worst cell {} return {:.2}; mean over {} cells {:.2}",
            r.name,
            r.nominal.mean_return,
            cell_label(&report.grid, &w.values),
            w.mean_return,
            r.cells.len(),
            r.mean_over_cells
        )?;
    }
    outln!(
        "{} steps in {wall:.2} s ({:.0} steps/s, {threads} threads); wrote {} (stress.md, stress.html, stress.json, cells.csv{})",
        report.steps,
        prov.steps_per_s,
        a.out.display(),
        pngs.iter().map(|p| format!(", {p}")).collect::<String>()
    )?;
    Ok(ExitCode::SUCCESS)
}

/// A config error (a bad axis) as a usage error, exit 2.
fn config_usage(e: LearnError) -> anyhow::Error {
    match e {
        LearnError::Config(m) => crate::UsageError(m).into(),
        other => super::policy_arg_error(other),
    }
}

fn prefix(name: &str, e: LearnError) -> LearnError {
    match e {
        LearnError::Config(m) => LearnError::Config(format!("{name}: {m}")),
        other => other,
    }
}

/// Where a report came from.
struct Provenance {
    version: &'static str,
    commit: String,
    command: String,
    date: String,
    threads: usize,
    wall_clock_s: f64,
    steps_per_s: f64,
}

impl Provenance {
    fn now(threads: usize, wall_clock_s: f64, steps: u64) -> Self {
        // The commit of the source tree this binary was built from, read when the report is written
        // (that tree may have moved on since the build; "unknown" without git or the tree).
        let commit = std::process::Command::new("git")
            .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "HEAD"])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown".into());
        let command = std::env::args().map(|a| shell_word(&a)).collect::<Vec<_>>().join(" ");
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        Provenance {
            version: env!("CARGO_PKG_VERSION"),
            commit,
            command,
            date: utc_date(secs),
            threads,
            wall_clock_s,
            steps_per_s: steps as f64 / wall_clock_s.max(1e-9),
        }
    }
}

/// `a` quoted for a POSIX shell where it needs it.
fn shell_word(a: &str) -> String {
    let plain = !a.is_empty() && a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

/// `YYYY-MM-DD HH:MM:SS UTC` of Unix time `secs` (the civil-from-days algorithm of H. Hinnant).
fn utc_date(secs: u64) -> String {
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// An axis value for tables and labels: at most 4 decimals, trailing zeros cut.
fn fmt_value(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// `masspole=0.5, length=1.2` (or `nominal` with no axis).
fn cell_label(grid: &StressGrid, values: &[f64]) -> String {
    if grid.axes.is_empty() {
        return "nominal".into();
    }
    grid.axes.iter().zip(values).map(|(a, v)| format!("{}={}", a.name, fmt_value(*v))).collect::<Vec<_>>().join(", ")
}

fn axis_desc(a: &Axis, grid: &StressGrid) -> String {
    if a.kind == AxisKind::Disturbance && grid.disturbance_duration != 1 {
        return format!("fraction of the disturbance bound, pushes held {} steps", grid.disturbance_duration);
    }
    axis_kind_desc(a).into()
}

fn axis_kind_desc(a: &Axis) -> &'static str {
    match a.kind {
        AxisKind::Param => "scale of the nominal value",
        AxisKind::ActionDelay | AxisKind::ObservationDelay => "steps",
        AxisKind::ObservationNoise | AxisKind::ActionNoise => "noise std",
        AxisKind::ActuatorGain => "gain",
        AxisKind::Disturbance => "fraction of the disturbance bound",
    }
}

fn write_json(report: &StressReport, p: &Provenance, infos: &[RunInfo], out: &Path) -> anyhow::Result<()> {
    let mut v = serde_json::to_value(report)?;
    v["provenance"] = serde_json::json!({
        "trustrl_version": p.version,
        "commit": p.commit,
        "command": p.command,
        "date": p.date,
        "threads": p.threads,
        "wall_clock_s": p.wall_clock_s,
        "steps_per_s": p.steps_per_s,
        "episode_seeds": format!("{}..={}", report.seed, report.seed.wrapping_add(report.episodes as u64 - 1)),
        "runs": infos.iter().map(|i| serde_json::json!({
            "name": i.name,
            "path": i.dir.display().to_string(),
            "config": i.config.as_ref().map(|c| c.display().to_string()),
        })).collect::<Vec<_>>(),
    });
    Ok(std::fs::write(out.join("stress.json"), serde_json::to_string_pretty(&v)?)?)
}

/// A CSV field, quoted where it needs it.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn cells_csv(report: &StressReport) -> String {
    let mut s = String::from("run");
    for a in &report.grid.axes {
        let _ = write!(s, ",{}", csv_field(&a.name));
    }
    s.push_str(",mean_return,mean_cost,catastrophe_rate,cvar10_return,episodes,steps\n");
    for r in &report.runs {
        for c in &r.cells {
            s.push_str(&csv_field(&r.name));
            for v in &c.values {
                let _ = write!(s, ",{v}");
            }
            let _ = writeln!(
                s,
                ",{},{},{},{},{},{}",
                c.mean_return, c.mean_cost, c.catastrophe_rate, c.cvar10_return, c.episodes, c.steps
            );
        }
    }
    s
}

/// The report as blocks, rendered to Markdown and to HTML alike.
enum Block {
    Heading(String),
    Para(String),
    List(Vec<String>),
    Table(Vec<String>, Vec<Vec<String>>),
    /// A PNG in the report folder, with its caption.
    Image(String, String),
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "n/a".into()
    }
}

fn document(report: &StressReport, p: &Provenance, infos: &[RunInfo], pngs: &[String]) -> Vec<Block> {
    let grid = &report.grid;
    let mut doc = vec![Block::Heading("Stress test".into())];
    let last_seed = report.seed.wrapping_add(report.episodes as u64 - 1);
    let mut prov = vec![
        format!("trustrl {}, commit {}", p.version, p.commit),
        format!("command: `{}`", p.command),
        format!("date: {}", p.date),
        format!(
            "{} episodes per cell, episode i reset with seed {} + i (seeds {}..={last_seed}, the same in every cell and run); deterministic policies",
            report.episodes, report.seed, report.seed
        ),
        format!(
            "{} cells × {} runs, {} environment steps in {:.2} s ({:.0} steps/s on {} threads)",
            grid.cells(),
            report.runs.len(),
            report.steps,
            p.wall_clock_s,
            p.steps_per_s,
            p.threads
        ),
    ];
    for (i, r) in infos.iter().zip(&report.runs) {
        let config =
            i.config.as_ref().map_or("no config.toml (an exported folder)".into(), |c| c.display().to_string());
        let spec = serde_json::to_string(&r.env).unwrap_or_default();
        prov.push(format!("run `{}`: {} (config: {config}); deployment environment `{spec}`", i.name, i.dir.display()));
    }
    doc.push(Block::List(prov));
    doc.push(Block::Heading("Axes".into()));
    if grid.axes.is_empty() {
        doc.push(Block::Para("No axis: the nominal environment alone.".into()));
    } else {
        let rows = grid
            .axes
            .iter()
            .map(|a| {
                let values = a.values.iter().map(|v| fmt_value(*v)).collect::<Vec<_>>().join(", ");
                vec![a.name.clone(), axis_desc(a, grid), values, fmt_value(a.nominal())]
            })
            .collect();
        doc.push(Block::Table(vec!["axis".into(), "values are".into(), "values".into(), "nominal".into()], rows));
        doc.push(Block::Para(
            "Each cell is the run's deployment environment with the cell's values applied: parameters scaled, \
             robustness wrappers appended (none at a nominal value)."
                .into(),
        ));
    }
    doc.push(Block::Heading("Summary".into()));
    let rows = report
        .runs
        .iter()
        .map(|r| {
            let w = &r.cells[r.worst_cell];
            let max_cat = r.cells.iter().map(|c| c.catastrophe_rate).fold(0.0, f64::max);
            vec![
                r.name.clone(),
                num(r.nominal.mean_return),
                num(r.nominal.cvar10_return),
                cell_label(grid, &w.values),
                num(w.mean_return),
                num(r.mean_over_cells),
                num(max_cat),
            ]
        })
        .collect();
    doc.push(Block::Table(
        [
            "run",
            "nominal return",
            "nominal CVaR10",
            "worst cell",
            "worst return",
            "mean over cells",
            "max catastrophe rate",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    ));
    for (png, caption) in pngs.iter().map(|p| (p.clone(), png_caption(p, grid))) {
        doc.push(Block::Image(png, caption));
    }
    if grid.axes.len() > 2 {
        doc.push(Block::Para("More than two axes: no plots; the tables below hold every cell.".into()));
    }
    type Metric = fn(&trustrl_learn::stress::CellResult) -> f64;
    let metrics: [(&str, Metric); 4] = [
        ("Mean return", |c| c.mean_return),
        ("CVaR at 10 % of the return (mean of the worst ⌈N/10⌉ episodes)", |c| c.cvar10_return),
        ("Mean cost", |c| c.mean_cost),
        ("Catastrophe rate (episodes with a catastrophe)", |c| c.catastrophe_rate),
    ];
    let header = |last: &[String]| -> Vec<String> {
        let mut h: Vec<String> = grid.axes.iter().map(|a| a.name.clone()).collect();
        if h.is_empty() {
            h.push("cell".into());
        }
        h.extend(last.iter().cloned());
        h
    };
    let cell_cols = |c: usize| -> Vec<String> {
        if grid.axes.is_empty() {
            vec!["nominal".into()]
        } else {
            grid.values(c).iter().map(|v| fmt_value(*v)).collect()
        }
    };
    let run_names: Vec<String> = report.runs.iter().map(|r| r.name.clone()).collect();
    for (title, f) in metrics {
        doc.push(Block::Heading(title.into()));
        let all_zero = report.runs.iter().all(|r| r.cells.iter().all(|c| f(c) == 0.0));
        if all_zero && title != "Mean return" {
            doc.push(Block::Para("0 in every cell of every run.".into()));
            continue;
        }
        let rows = (0..grid.cells())
            .map(|c| {
                let mut row = cell_cols(c);
                row.extend(report.runs.iter().map(|r| num(f(&r.cells[c]))));
                row
            })
            .collect();
        doc.push(Block::Table(header(&run_names), rows));
    }
    doc.push(Block::Heading("Rank correlation: nominal vs shifted (under-specification)".into()));
    match &report.rank_correlation {
        None => doc.push(Block::Para("One run: no rank correlation (it needs two runs or more).".into())),
        Some(rc) => {
            doc.push(Block::Para(format!(
                "Spearman's ρ across the {} runs between each run's nominal mean return and its mean return in each \
                 cell (1: shift keeps the nominal ranking; 0 or below: the nominal score says nothing about the \
                 shifted one; n/a: no spread on one side). Policies that look alike nominally and rank differently \
                 under shift are under-specified by the nominal test (D'Amour et al. 2020). With few runs ρ is coarse.",
                report.runs.len()
            )));
            let mut rows: Vec<Vec<String>> = (0..grid.cells())
                .map(|c| {
                    let mut row = cell_cols(c);
                    row.push(rc.cells[c].map_or("n/a".into(), |v| format!("{v:.2}")));
                    row
                })
                .collect();
            let width = grid.axes.len().max(1);
            for (what, v) in [("each run's worst cell", rc.worst), ("mean over cells", rc.mean_over_cells)] {
                let mut row = vec![what.to_string()];
                row.extend(std::iter::repeat_n(String::new(), width - 1));
                row.push(v.map_or("n/a".into(), |v| format!("{v:.2}")));
                rows.push(row);
            }
            doc.push(Block::Table(header(&["ρ (nominal, cell)".into()]), rows));
        }
    }
    doc
}

fn png_caption(file: &str, grid: &StressGrid) -> String {
    match file {
        "return.png" => {
            format!("Mean return against {} ({}), one line per run", grid.axes[0].name, axis_desc(&grid.axes[0], grid))
        }
        "catastrophes.png" => format!("Catastrophe rate against {}", grid.axes[0].name),
        _ => format!(
            "Mean return of {} over {} (rows) × {} (columns)",
            file.trim_start_matches("heatmap-").trim_end_matches(".png"),
            grid.axes[0].name,
            grid.axes[1].name
        ),
    }
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

fn markdown(doc: &[Block]) -> String {
    let mut s = String::new();
    let mut first = true;
    for b in doc {
        match b {
            Block::Heading(h) => {
                let _ = writeln!(s, "{} {h}\n", if first { "#" } else { "##" });
                first = false;
            }
            Block::Para(p) => {
                let _ = writeln!(s, "{p}\n");
            }
            Block::List(items) => {
                items.iter().for_each(|i| {
                    let _ = writeln!(s, "- {i}");
                });
                s.push('\n');
            }
            Block::Table(h, rows) => {
                let _ = writeln!(s, "| {} |", h.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | "));
                let _ = writeln!(s, "|{}", "---|".repeat(h.len()));
                for r in rows {
                    let _ = writeln!(s, "| {} |", r.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | "));
                }
                s.push('\n');
            }
            Block::Image(file, caption) => {
                let _ = writeln!(s, "![{caption}]({file})\n");
            }
        }
    }
    s
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Inline code spans (`…`) of Markdown text as HTML, everything else escaped.
fn html_text(s: &str) -> String {
    s.split('`')
        .enumerate()
        .map(|(i, part)| if i % 2 == 1 { format!("<code>{}</code>", esc(part)) } else { esc(part) })
        .collect()
}

fn html(doc: &[Block], dir: &Path) -> anyhow::Result<String> {
    let mut s = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>trustrl stress test</title>\n<style>\
         body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}\
         table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}\
         th{background:#eee}img{max-width:100%}code{background:#f4f4f4}</style></head><body>\n",
    );
    let mut first = true;
    for b in doc {
        match b {
            Block::Heading(h) => {
                let tag = if first { "h1" } else { "h2" };
                first = false;
                let _ = writeln!(s, "<{tag}>{}</{tag}>", html_text(h));
            }
            Block::Para(p) => {
                let _ = writeln!(s, "<p>{}</p>", html_text(p));
            }
            Block::List(items) => {
                s.push_str("<ul>\n");
                items.iter().for_each(|i| {
                    let _ = writeln!(s, "<li>{}</li>", html_text(i));
                });
                s.push_str("</ul>\n");
            }
            Block::Table(h, rows) => {
                s.push_str("<table>\n<tr>");
                h.iter().for_each(|c| {
                    let _ = write!(s, "<th>{}</th>", esc(c));
                });
                s.push_str("</tr>\n");
                for r in rows {
                    s.push_str("<tr>");
                    r.iter().for_each(|c| {
                        let _ = write!(s, "<td>{}</td>", esc(c));
                    });
                    s.push_str("</tr>\n");
                }
                s.push_str("</table>\n");
            }
            Block::Image(file, caption) => {
                let bytes = std::fs::read(dir.join(file))?;
                let _ = writeln!(
                    s,
                    "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>",
                    esc(caption),
                    base64(&bytes)
                );
            }
        }
    }
    s.push_str("</body></html>\n");
    Ok(s)
}

/// Standard base64 (RFC 4648, with padding).
fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                s.push(ABC[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// A file-name-safe form of a run name.
fn file_safe(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect()
}

/// Draws the report's PNGs into `out`; their file names.
fn draw(report: &StressReport, out: &Path) -> anyhow::Result<Vec<String>> {
    let text = trustrl_report::plot::labels_font();
    let mut files = Vec::new();
    let err = |f: &str, e: Box<dyn std::error::Error>| anyhow::anyhow!("drawing {}: {e}", out.join(f).display());
    match report.grid.axes.len() {
        1 => {
            line_plot(report, &out.join("return.png"), "mean return", |c| c.mean_return, text)
                .map_err(|e| err("return.png", e))?;
            files.push("return.png".to_string());
            if report.runs.iter().any(|r| r.cells.iter().any(|c| c.catastrophe_rate > 0.0)) {
                line_plot(report, &out.join("catastrophes.png"), "catastrophe rate", |c| c.catastrophe_rate, text)
                    .map_err(|e| err("catastrophes.png", e))?;
                files.push("catastrophes.png".to_string());
            }
        }
        2 => {
            let all = report.runs.iter().flat_map(|r| r.cells.iter().map(|c| c.mean_return));
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            let mut used = Vec::new();
            for r in &report.runs {
                let mut f = format!("heatmap-{}.png", file_safe(&r.name));
                if used.contains(&f) {
                    f = format!("heatmap-{}-{}.png", file_safe(&r.name), used.len() + 1);
                }
                heatmap(report, r, &out.join(&f), (lo, hi), text).map_err(|e| err(&f, e))?;
                used.push(f.clone());
                files.push(f);
            }
        }
        _ => {}
    }
    Ok(files)
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn line_plot(
    report: &StressReport,
    out: &Path,
    what: &str,
    f: fn(&trustrl_learn::stress::CellResult) -> f64,
    text: bool,
) -> DrawResult {
    let axis = &report.grid.axes[0];
    let root = BitMapBackend::new(out, (960, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (x_lo, x_hi) = (axis.values[0], *axis.values.last().unwrap_or(&axis.values[0]));
    let xpad = ((x_hi - x_lo) * 0.03).max(1e-6);
    let ys = report.runs.iter().flat_map(|r| r.cells.iter().map(f));
    let (y_lo, y_hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let ypad = ((y_hi - y_lo) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(&root);
    chart.margin(20);
    if text {
        chart
            .caption(
                format!("{what} against {} ({} episodes per cell)", axis.name, report.episodes),
                ("sans-serif", 22),
            )
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = chart.build_cartesian_2d((x_lo - xpad)..(x_hi + xpad), (y_lo - ypad)..(y_hi + ypad))?;
    if text {
        chart
            .configure_mesh()
            .x_desc(format!("{} ({})", axis.name, axis_desc(axis, &report.grid)))
            .y_desc(what)
            .draw()?;
    } else {
        chart.configure_mesh().disable_x_mesh().disable_y_mesh().draw()?;
    }
    for (i, r) in report.runs.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let pts: Vec<(f64, f64)> = r.cells.iter().map(|c| (c.values[0], f(c))).collect();
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
        let line = chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
        if text {
            line.label(r.name.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if text {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    root.present()?;
    Ok(())
}

/// Viridis at `t` in [0, 1] (five stops, linearly interpolated).
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * 4.0;
    let i = (t.floor() as usize).min(3);
    let u = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * u).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Mean return of run `r` over two axes: rows the first axis (its lowest value at the bottom),
/// columns the second; the colour scale `(lo, hi)` is shared by every run's heatmap.
fn heatmap(
    report: &StressReport,
    r: &trustrl_learn::stress::RunStress,
    out: &Path,
    (lo, hi): (f64, f64),
    text: bool,
) -> DrawResult {
    let (ya, xa) = (&report.grid.axes[0], &report.grid.axes[1]);
    let (ny, nx) = (ya.values.len() as i32, xa.values.len() as i32);
    let root = BitMapBackend::new(out, (900, 760)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root);
    chart.margin(20);
    if text {
        chart
            .caption(
                format!("{}: mean return (colour scale {} to {}, shared by all runs)", r.name, num(lo), num(hi)),
                ("sans-serif", 20),
            )
            .x_label_area_size(50)
            .y_label_area_size(70);
    }
    // Integer ranges are inclusive in plotters: 0..n−1 gives the n segments, `Last` their far end.
    let mut chart = chart.build_cartesian_2d((0..nx - 1).into_segmented(), (0..ny - 1).into_segmented())?;
    let edge = |i: i32, n: i32| if i == n { SegmentValue::Last } else { SegmentValue::Exact(i) };
    let label = |values: &[f64], v: &SegmentValue<i32>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
            values.get(*i as usize).map(|x| fmt_value(*x)).unwrap_or_default()
        }
        SegmentValue::Last => String::new(),
    };
    if text {
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nx as usize)
            .y_labels(ny as usize)
            .x_label_formatter(&|v| label(&xa.values, v))
            .y_label_formatter(&|v| label(&ya.values, v))
            .x_desc(format!("{} ({})", xa.name, axis_desc(xa, &report.grid)))
            .y_desc(format!("{} ({})", ya.name, axis_desc(ya, &report.grid)))
            .draw()?;
    }
    let span = (hi - lo).max(1e-12);
    let values_fit = text && nx <= 15 && ny <= 15;
    for (c, cell) in r.cells.iter().enumerate() {
        let (y, x) = ((c as i32) / nx, (c as i32) % nx);
        let t = (cell.mean_return - lo) / span;
        let color = viridis(t);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(SegmentValue::Exact(x), SegmentValue::Exact(y)), (edge(x + 1, nx), edge(y + 1, ny))],
            color.filled(),
        )))?;
        if values_fit {
            let ink = if t > 0.6 { BLACK } else { WHITE };
            let style =
                TextStyle::from(("sans-serif", 14).into_font()).color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
            let v = if cell.mean_return.abs() >= 100.0 {
                format!("{:.0}", cell.mean_return)
            } else {
                format!("{:.1}", cell.mean_return)
            };
            chart.draw_series(std::iter::once(Text::new(
                v,
                (SegmentValue::CenterOf(x), SegmentValue::CenterOf(y)),
                style,
            )))?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        for (input, want) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), want, "{input}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn dates_values_and_words_format() {
        assert_eq!(utc_date(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc_date(951_782_400 + 3661), "2000-02-29 01:01:01 UTC");
        assert_eq!(utc_date(1_735_689_599), "2024-12-31 23:59:59 UTC");
        assert_eq!(
            (fmt_value(0.6000000000000001), fmt_value(2.0), fmt_value(-0.0)),
            ("0.6".into(), "2".into(), "0".into())
        );
        assert_eq!(shell_word("masspole=0.5:1.5:11"), "masspole=0.5:1.5:11");
        assert_eq!(shell_word("a b'c"), r"'a b'\''c'");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
    }
}
