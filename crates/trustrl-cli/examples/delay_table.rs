//! The table and plot of issue 15's delay experiment (the CMU lecture's "Experiment #1") from the
//! `trustrl study` folder that `benches/delay_study.sh` writes:
//! `cargo run --release -p trustrl-cli --example delay_table -- STUDY_DIR [--delays "0 1 2 3 4"] [--out DIR]`.
//!
//! Runs are named `sac-pendulum-delay<n>-{plain,augmented}`; each run's score is its final return
//! in `study.json` (with `--eval-episodes`, the re-evaluation). Scores are normalized as
//! (R − R_random) / (R_undelayed − R_random): R_undelayed is the interquartile mean of the plain
//! delay-0 runs (the identity wrapper, so plain SAC), R_random the mean return of 1,000 episodes
//! of uniformly random torques on Pendulum-v1 (episode `i` seeded `2_000_000 + i`, actions from
//! a PCG seeded 0; with i.i.d. actions the delay does not change it). Per cell: the IQM of the
//! normalized scores with a 95 % stratified-bootstrap interval (5,000 resamples, seed 0, as
//! `trustrl study`), and per delay the probability that augmented beats plain. Writes
//! `delay.md` and `delay.png` (normalized IQM against the delay, intervals as bars) into `--out`
//! (default: the study folder).

use plotters::prelude::*;
use rand::SeedableRng;
use std::path::PathBuf;
use trustrl_env::{ActionRef, EnvConfig, EnvMaker, EnvRng, Space};
use trustrl_learn::stats::{iqm, Bootstrap, Estimate, Scores};

type Error = Box<dyn std::error::Error>;

const VARIANTS: [&str; 2] = ["plain", "augmented"];

fn main() -> Result<(), Error> {
    let mut args = std::env::args().skip(1);
    let mut study: Option<PathBuf> = None;
    let mut delays: Vec<u32> = vec![0, 1, 2, 3, 4];
    let mut out: Option<PathBuf> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--delays" => {
                let v = args.next().ok_or("--delays needs a value, e.g. \"0 1 2 3 4\"")?;
                delays = v.split_whitespace().map(str::parse).collect::<Result<_, _>>()?;
            }
            "--out" => out = Some(args.next().ok_or("--out needs a folder")?.into()),
            _ if study.is_none() => study = Some(a.into()),
            _ => return Err(format!("unexpected argument {a:?}").into()),
        }
    }
    let study = study.ok_or("usage: delay_table STUDY_DIR [--delays \"0 1 2 3 4\"] [--out DIR]")?;
    if !delays.contains(&0) {
        return Err("--delays must include 0 (the undelayed reference)".into());
    }
    let out = out.unwrap_or_else(|| study.clone());
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(study.join("study.json"))?)?;
    let runs = doc["runs"].as_array().ok_or("study.json has no runs")?;
    let scores = |n: u32, variant: &str| -> Vec<f64> {
        let name = format!("sac-pendulum-delay{n}-{variant}");
        runs.iter().filter(|r| r["name"] == name.as_str()).filter_map(|r| r["eval_return"].as_f64()).collect()
    };
    let undelayed = scores(0, "plain");
    if undelayed.is_empty() {
        return Err("no sac-pendulum-delay0-plain runs in the study".into());
    }
    let r_undelayed = iqm(&Scores::one_task(&undelayed)?);
    let r_random = random_return(1000)?;
    let normalize = |r: f64| (r - r_random) / (r_undelayed - r_random);
    let bootstrap = Bootstrap::default();
    let mut rng = EnvRng::seed_from_u64(0);
    let mut md = String::new();
    md += "| delay n | plain IQM [95 % CI] | augmented IQM [95 % CI] | P(augmented > plain) [95 % CI] | seeds |\n";
    md += "|---:|---|---|---|---:|\n";
    let mut curves: Vec<Vec<(f64, Estimate)>> = vec![Vec::new(), Vec::new()];
    for &n in &delays {
        let mut cells = Vec::new();
        for (v, curve) in VARIANTS.iter().zip(curves.iter_mut()) {
            let s: Vec<f64> = scores(n, v).into_iter().map(normalize).collect();
            if s.is_empty() {
                return Err(format!("no sac-pendulum-delay{n}-{v} runs in the study").into());
            }
            let s = Scores::one_task(&s)?;
            let e = bootstrap.iqm(&s, &mut rng);
            curve.push((n as f64, e));
            cells.push(s);
        }
        let poi = bootstrap.probability_of_improvement(&cells[1], &cells[0], &mut rng)?;
        md += &format!(
            "| {n} | {} | {} | {} | {} / {} |\n",
            fmt(&curves[0].last().ok_or("empty")?.1),
            fmt(&curves[1].last().ok_or("empty")?.1),
            fmt(&poi),
            cells[0].runs(),
            cells[1].runs()
        );
    }
    md = format!(
        "Normalized return (R − R_random) / (R_undelayed − R_random), R_random {r_random:.1} (1,000 random-torque \
         episodes), R_undelayed {r_undelayed:.1} (IQM of the plain delay-0 runs); interquartile means with 95 % \
         stratified-bootstrap intervals over seeds.\n\n{md}"
    );
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("delay.md"), &md)?;
    plot(&curves, &out.join("delay.png"))?;
    print!("{md}");
    println!("wrote {} and {}", out.join("delay.md").display(), out.join("delay.png").display());
    Ok(())
}

fn fmt(e: &Estimate) -> String {
    match e.ci {
        Some(ci) => format!("{:.3} [{:.3}, {:.3}]", e.point, ci.lo, ci.hi),
        None => format!("{:.3}", e.point),
    }
}

/// Mean return of `episodes` episodes of uniformly random torques on Pendulum-v1.
fn random_return(episodes: u64) -> Result<f64, Error> {
    let maker = EnvMaker::new(EnvConfig::new("Pendulum-v1"), std::sync::Arc::new(trustrl_learn::registry()))?;
    let mut env = maker.make()?;
    let Space::Box(space) = env.action_space().clone() else { return Err("Pendulum-v1 has a box action".into()) };
    let mut rng = EnvRng::seed_from_u64(0);
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    let mut a = vec![0.0f32; space.dim()];
    let mut total = 0.0;
    for e in 0..episodes {
        env.reset_into(Some(2_000_000 + e), &mut obs)?;
        loop {
            space.sample_into(&mut rng, &mut a);
            let t = env.step_into(ActionRef::Continuous(&a), &mut obs)?;
            total += t.reward;
            if t.terminated || t.truncated {
                break;
            }
        }
    }
    Ok(total / episodes as f64)
}

/// DejaVu Sans where Debian, Arch and Fedora put it (the list `trustrl plot` tries); plotters'
/// `ab_glyph` backend draws no text without a registered font.
fn register_font() -> bool {
    let found = ["truetype/dejavu", "TTF", "dejavu"]
        .iter()
        .find_map(|d| std::fs::read(format!("/usr/share/fonts/{d}/DejaVuSans.ttf")).ok());
    found.is_some_and(|bytes| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice())).is_ok()
    })
}

fn plot(curves: &[Vec<(f64, Estimate)>], path: &std::path::Path) -> Result<(), Error> {
    if !register_font() {
        return Err("no DejaVuSans.ttf under /usr/share/fonts: install fonts-dejavu-core for the plot".into());
    }
    let root = BitMapBackend::new(path, (800, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let x_hi = curves.iter().flatten().map(|p| p.0).fold(0.0, f64::max);
    let y_lo = curves.iter().flatten().map(|p| p.1.ci.map_or(p.1.point, |c| c.lo)).fold(0.0f64, f64::min);
    let y_hi = curves.iter().flatten().map(|p| p.1.ci.map_or(p.1.point, |c| c.hi)).fold(1.05f64, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .caption("SAC on Pendulum-v1 with an action delay (IQM, 95 % CI)", ("sans-serif", 22))
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.2..x_hi + 0.2, (y_lo - 0.05)..(y_hi + 0.05))?;
    chart.configure_mesh().x_desc("action delay n (steps of 0.05 s)").y_desc("normalized return").draw()?;
    for (i, (curve, name)) in curves.iter().zip(VARIANTS).enumerate() {
        let color = Palette99::pick(i).to_rgba();
        // Offset the two curves a little so their bars do not overlap.
        let dx = if i == 0 { -0.04 } else { 0.04 };
        chart.draw_series(curve.iter().filter_map(|(x, e)| {
            e.ci.map(|c| PathElement::new(vec![(x + dx, c.lo), (x + dx, c.hi)], color.stroke_width(2)))
        }))?;
        let pts: Vec<(f64, f64)> = curve.iter().map(|(x, e)| (x + dx, e.point)).collect();
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
