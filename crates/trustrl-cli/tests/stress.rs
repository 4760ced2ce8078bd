//! `trustrl stress`, driven through the binary with hand-made exported policies.

use std::path::{Path, PathBuf};
use trustrl_learn::export::{write_policy, ActionHead};
use trustrl_nn::{Activation, Mlp};

mod common;
use common::trustrl;

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trustrl-stress-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// An exported CartPole policy pushing towards the side the pole falls to (the sign of angle +
/// angular velocity): it balances for hundreds of steps over the grids below.
fn balancer(dir: &Path) -> String {
    let mut net = Mlp::<f32>::new(&[4, 2], &[Activation::Identity]).unwrap();
    net.params[..8].copy_from_slice(&[0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 1.0, 1.0]);
    write_policy(dir, "CartPole-v1", &net, &ActionHead::Argmax, None).unwrap();
    dir.display().to_string()
}

/// An exported CartPole policy that always pushes left: the pole falls within a few dozen steps.
fn pusher(dir: &Path) -> String {
    let mut net = Mlp::<f32>::new(&[4, 2], &[Activation::Identity]).unwrap();
    let b = net.layers()[0].bias;
    net.params[b] = 1.0;
    write_policy(dir, "CartPole-v1", &net, &ActionHead::Argmax, None).unwrap();
    dir.display().to_string()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn two_axes_and_two_runs_write_every_report_file() {
    let dir = scratch("grid");
    let (a, b) = (balancer(&dir.join("good")), pusher(&dir.join("weak")));
    let out = dir.join("report");
    let o = trustrl(&[
        "stress",
        &a,
        &b,
        "--axis",
        "masspole=0.5:1.5:3",
        "--axis",
        "length=0.5,1",
        "--episodes",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(o.stdout.contains("good: nominal return") && o.stdout.contains("weak: nominal return"), "{}", o.stdout);
    assert!(o.stdout.contains("steps/s"), "{}", o.stdout);
    for f in ["stress.json", "stress.md", "stress.html", "cells.csv", "heatmap-good.png", "heatmap-weak.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    assert!(!out.join("return.png").exists(), "two axes: heatmaps, no line plot");
    let v = json(&out.join("stress.json"));
    assert_eq!(v["runs"].as_array().unwrap().len(), 2);
    assert_eq!(v["runs"][0]["cells"].as_array().unwrap().len(), 6);
    assert_eq!(v["runs"][0]["cells"][5]["values"], serde_json::json!([1.5, 1.0]));
    assert_eq!(v["runs"][0]["cells"][0]["returns"].as_array().unwrap().len(), 4);
    assert_eq!(v["rank_correlation"]["cells"].as_array().unwrap().len(), 6);
    assert_eq!(v["provenance"]["episode_seeds"], "1000000..=1000003");
    assert!(v["provenance"]["command"].as_str().unwrap().contains("--axis masspole=0.5:1.5:3"));
    // The nominal cell (1, 1) is on the grid: cell 3.
    assert_eq!(v["runs"][1]["nominal"], v["runs"][1]["cells"][3]);
    let steps: u64 = v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r["cells"].as_array().unwrap().iter().map(|c| c["steps"].as_u64().unwrap()))
        .sum();
    assert_eq!(v["steps"].as_u64().unwrap(), steps);
    let csv = std::fs::read_to_string(out.join("cells.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "run,masspole,length,mean_return,mean_cost,catastrophe_rate,cvar10_return,episodes,steps");
    assert_eq!(lines.len(), 1 + 2 * 6);
    assert!(lines[1].starts_with("good,0.5,0.5,"), "{}", lines[1]);
    let md = std::fs::read_to_string(out.join("stress.md")).unwrap();
    for says in [
        "trustrl 0.1.0, commit",
        "command: `",
        "date: ",
        "seed 1000000 + i",
        "## Mean return",
        "Spearman",
        "![",
        "no config.toml",
    ] {
        assert!(md.contains(says), "stress.md lacks {says:?}:\n{md}");
    }
    let html = std::fs::read_to_string(out.join("stress.html")).unwrap();
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 2, "both heatmaps embedded");
    assert!(!html.contains("src=\"heatmap"), "self-contained: no links to files");
    // The balancer beats the pusher in every cell.
    let cell_returns = |r: usize| -> Vec<f64> {
        v["runs"][r]["cells"].as_array().unwrap().iter().map(|c| c["mean_return"].as_f64().unwrap()).collect()
    };
    let (good, weak) = (cell_returns(0), cell_returns(1));
    assert!(good.iter().zip(&weak).all(|(g, w)| g > &(w * 3.0)), "{good:?} vs {weak:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn one_axis_draws_a_line_plot_and_results_do_not_depend_on_threads() {
    let dir = scratch("line");
    let a = balancer(&dir.join("a"));
    let run = |threads: &str, out: &Path| {
        trustrl(&[
            "stress",
            &a,
            "--axis",
            "length=0.5:1.5:5",
            "--episodes",
            "3",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let (one, two) = (dir.join("t1"), dir.join("t2"));
    let o = run("1", &one);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert_eq!(run("2", &two).code, 0);
    assert!(one.join("return.png").exists());
    assert!(!one.join("catastrophes.png").exists(), "CartPole has no catastrophes");
    let csv = |d: &Path| std::fs::read_to_string(d.join("cells.csv")).unwrap();
    assert_eq!(csv(&one), csv(&two));
    assert_eq!(csv(&one).lines().count(), 1 + 5);
    let md = std::fs::read_to_string(one.join("stress.md")).unwrap();
    assert!(md.contains("One run: no rank correlation"), "{md}");
    assert!(md.contains("Mean cost\n\n0 in every cell"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_an_axis_only_the_nominal_environment_is_evaluated() {
    let dir = scratch("none");
    let a = balancer(&dir.join("a"));
    let out = dir.join("r");
    let o = trustrl(&["stress", &a, "--episodes", "2", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(o.stdout.contains("worst cell nominal"), "{}", o.stdout);
    let v = json(&out.join("stress.json"));
    assert_eq!(v["runs"][0]["cells"].as_array().unwrap().len(), 1);
    // The same figure as `trustrl eval` on the same seeds.
    let e = trustrl(&["eval", &a, "--episodes", "2", "--json"]);
    let e: serde_json::Value = serde_json::from_str(&e.stdout).unwrap();
    assert_eq!(v["runs"][0]["nominal"]["mean_return"], e["eval_mean_return"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_used_report_folder_is_refused_unless_force_replaces_a_report() {
    let dir = scratch("force");
    let a = balancer(&dir.join("a"));
    let out = dir.join("r");
    let args = |force: bool| {
        let mut v = vec!["stress", &a, "--axis", "length=1,2", "--episodes", "1", "--out", out.to_str().unwrap()];
        if force {
            v.push("--force");
        }
        trustrl(&v)
    };
    assert_eq!(args(false).code, 0);
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = args(false);
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("already holds files") && o.stderr.contains("--force"), "{}", o.stderr);
    let o = args(true);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine", "only the report's files go");
    // --force on a folder that holds no report (a run folder) touches nothing.
    let o = trustrl(&["stress", &a, "--episodes", "1", "--out", &a, "--force"]);
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("holds none (no stress.json)"), "{}", o.stderr);
    assert!(Path::new(&a).join("policy.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_axes_and_runs_are_one_line_errors_with_exit_2() {
    let dir = scratch("bad");
    let a = balancer(&dir.join("a"));
    let mut net = Mlp::<f32>::new(&[2, 3], &[Activation::Identity]).unwrap();
    net.params[0] = 1.0;
    write_policy(&dir.join("car"), "MountainCar-v0", &net, &ActionHead::Argmax, None).unwrap();
    let car = dir.join("car").display().to_string();
    let out = dir.join("r").display().to_string();
    let empty = dir.display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec![&a, "--axis", "mass_pole=0.5:1.5:3"], "CartPole-v1 has no physical parameter `mass_pole`; its parameters: gravity, masscart, masspole, length, force_mag"),
        (vec![&a, "--axis", "masspole="], "axis `masspole=`: empty range"),
        (vec![&a, "--axis", "masspole"], "expected NAME=lo:hi:n"),
        (vec![&a, "--axis", "masspole=0.5:1.5"], "is not lo:hi:n"),
        (vec![&a, "--axis", "masspole=0.5:1.5:0"], "n = 0 gives no values"),
        (vec![&a, "--axis", "masspole=1.5:0.5:3"], "lo 1.5 > hi 0.5"),
        (vec![&a, "--axis", "action_delay=-1:2:4"], "-1 is not a delay"),
        (vec![&a, "--axis", "observation_delay=0.5"], "0.5 is not a delay"),
        (vec![&a, "--axis", "disturbance=0,2"], "2 is outside [0, 1]"),
        (vec![&a, "--axis", "observation_noise=-0.1"], "-0.1 is negative"),
        (vec![&a, "--axis", "length=1,2", "--axis", "length=3"], "axis `length` is given twice"),
        (vec![&car, "--axis", "disturbance=0.5"], "MountainCar-v0 has no disturbance input"),
        (vec![&a, "--axis", "gravity=0.5:200:3"], "outside the valid [0, 1000]"),
        (vec![&empty, "--episodes", "1"], "holds no exported policy (policy.json)"),
        (vec![&a, "--episodes", "0"], "--episodes must be at least 1"),
        (vec![&a, "--threads", "0"], "--threads must be at least 1"),
        (vec![&a, "--axis", "disturbance=0,1", "--disturbance-duration", "0"], "--disturbance-duration must be at least 1"),
    ];
    for (mut args, says) in cases {
        args.insert(0, "stress");
        args.extend(["--out", out.as_str()]);
        let o = trustrl(&args);
        assert_eq!(o.code, 2, "{args:?}: {}{}", o.stdout, o.stderr);
        assert!(o.stderr.contains(says), "{args:?}: {}", o.stderr);
        assert_eq!(o.stderr.trim().lines().count(), 1, "{}", o.stderr);
        assert!(!Path::new(&out).exists(), "nothing written for a bad command");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The wrapper axes end to end, on the robustness wrappers (merged from the wrappers branch).
#[test]
fn wrapper_axes_run_end_to_end() {
    let dir = scratch("wrappers");
    let a = balancer(&dir.join("a"));
    // CartPole's actions are discrete: action noise and gain are tried on Pendulum below.
    let grids: [&[&str]; 3] = [
        &["action_delay=0:4:5", "observation_delay=0,2"],
        &["observation_noise=0,0.1,0.5"],
        &["disturbance=0:1:3", "masspole=0.5,1"],
    ];
    for (k, axes) in grids.iter().enumerate() {
        let out = dir.join(format!("r{k}"));
        let mut args = vec!["stress", &a, "--episodes", "3", "--out", out.to_str().unwrap()];
        axes.iter().for_each(|ax| args.extend(["--axis", ax]));
        let o = trustrl(&args);
        assert_eq!(o.code, 0, "{axes:?}: {}{}", o.stdout, o.stderr);
        let v = json(&out.join("stress.json"));
        let cells = v["runs"][0]["cells"].as_array().unwrap();
        let worst = cells.iter().map(|c| c["mean_return"].as_f64().unwrap()).fold(f64::INFINITY, f64::min);
        assert!(
            worst < v["runs"][0]["nominal"]["mean_return"].as_f64().unwrap(),
            "{axes:?}: the strongest shift hurts"
        );
    }
    // Continuous actions: a Pendulum policy under action noise, actuator gain and pushes.
    let mut net = Mlp::<f32>::new(&[3, 1], &[Activation::Identity]).unwrap();
    net.params[..3].copy_from_slice(&[-1.0, 0.0, -0.5]);
    write_policy(&dir.join("pend"), "Pendulum-v1", &net, &ActionHead::Clip { low: vec![-2.0], high: vec![2.0] }, None)
        .unwrap();
    let out = dir.join("pend-report");
    let pend = dir.join("pend").display().to_string();
    let o = trustrl(&[
        "stress",
        &pend,
        "--axis",
        "action_noise=0,0.5",
        "--axis",
        "actuator_gain=0.5,1",
        "--axis",
        "disturbance=0,1",
        "--episodes",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert_eq!(json(&out.join("stress.json"))["runs"][0]["cells"].as_array().unwrap().len(), 8);
    // Pushes held 20 steps are another disturbance than a new push every step, and the report says so.
    let pushes = |duration: &str| {
        let out = dir.join(format!("pend-push-{duration}"));
        let args = ["stress", &pend, "--axis", "disturbance=1", "--disturbance-duration", duration, "--episodes", "10"];
        let o = trustrl(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
        assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
        let v = json(&out.join("stress.json"));
        assert_eq!(v["grid"]["disturbance_duration"], serde_json::json!(duration.parse::<u32>().unwrap()));
        (
            v["runs"][0]["cells"][0]["mean_return"].as_f64().unwrap(),
            std::fs::read_to_string(out.join("stress.md")).unwrap(),
        )
    };
    let ((white, _), (held, md)) = (pushes("1"), pushes("20"));
    assert_ne!(held, white, "the duration reaches the disturbance wrapper");
    assert!(md.contains("pushes held 20 steps"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}
