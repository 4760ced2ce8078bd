//! The `trustrl` binary, driven through a small helper.

use std::path::PathBuf;
use std::process::Command;

mod common;
use common::{trustrl, Out};

fn parity(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/parity").join(name);
    assert!(p.exists(), "missing reference data {} (shared/ beside the workspace root)", p.display());
    p.display().to_string()
}

#[test]
fn envs_lists_every_id_with_spaces_and_parameters() {
    let o = trustrl(&["envs"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for id in ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "Acrobot-v1", "Taxi-v4", "FrozenLake8x8-v1"] {
        assert!(o.stdout.contains(id), "{id} missing");
    }
    assert!(o.stdout.contains("Discrete(2)") && o.stdout.contains("max_torque=2"), "{}", o.stdout);
    let j = trustrl(&["envs", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&j.stdout).unwrap();
    assert_eq!(v.as_array().unwrap().len(), trustrl_env::registry().len());
    for id in ["BombGrid-v0", "WaterTank-v0", "SlipperyLava-v0", "PaddleBall-v0", "FiniteMdp-v0"] {
        assert!(o.stdout.contains(id), "{id} missing");
    }
    assert!(o.stdout.contains("game_shield") && o.stdout.contains("oversight"), "{}", o.stdout);
}

#[test]
fn check_parity_passes_on_the_references_and_summarises() {
    let files = ["CartPole-v1.json", "Pendulum-v1.json", "Taxi-v4.table.json"].map(parity);
    let mut args = vec!["check-parity"];
    args.extend(files.iter().map(String::as_str));
    let o = trustrl(&args);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    let lines: Vec<&str> = o.stdout.lines().collect();
    assert_eq!(lines.len(), 4, "one line per file and a summary: {}", o.stdout);
    assert!(lines[..3].iter().all(|l| l.starts_with("ok ")));
    assert!(lines[3].starts_with("all ok: 3 files"), "{}", lines[3]);
    assert!(lines[3].contains("max |Δobs|"));
}

#[test]
fn check_parity_fails_on_a_mismatch() {
    let text = std::fs::read_to_string(parity("MountainCar-v0.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["episodes"][0]["steps"][3]["reward"] = serde_json::json!(-2.0);
    let dir = std::env::temp_dir().join(format!("trustrl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("MountainCar-v0.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let o = trustrl(&["check-parity", bad.to_str().unwrap()]);
    assert_eq!(o.code, 1, "{}", o.stdout);
    assert!(o.stdout.contains("FAIL") && o.stdout.contains("step 3: reward"), "{}", o.stdout);
    assert!(o.stdout.lines().last().unwrap().starts_with("MISMATCH"));
}

#[test]
fn check_parity_fails_on_a_file_that_compares_nothing() {
    let text = std::fs::read_to_string(parity("CartPole-v1.json")).unwrap();
    let mut no_steps: serde_json::Value = serde_json::from_str(&text).unwrap();
    no_steps["episodes"] = serde_json::json!([no_steps["episodes"][0]]);
    no_steps["episodes"][0]["steps"] = serde_json::json!([]);
    let dir = std::env::temp_dir().join(format!("trustrl-cli-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, doc, says) in [
        ("no-episodes.json", serde_json::json!({"env": "CartPole-v1", "episodes": []}), "no episodes to replay"),
        ("no-steps.json", no_steps, "no steps recorded"),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, doc.to_string()).unwrap();
        let o = trustrl(&["check-parity", path.to_str().unwrap()]);
        assert_eq!(o.code, 1, "{name}: {}{}", o.stdout, o.stderr);
        let first = o.stdout.lines().next().unwrap_or_default();
        assert!(first.starts_with("FAIL") && first.contains(path.to_str().unwrap()) && first.contains(says), "{first}");
        assert!(o.stdout.lines().last().unwrap().starts_with("MISMATCH"), "{}", o.stdout);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_env_prints_json_with_steps_per_s() {
    let o = trustrl(&["bench", "env", "CartPole-v1", "--steps", "20000", "--json"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    assert!(v["steps_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(v["steps"], 20000);
    let o = trustrl(&["bench", "env", "Pendulum-v1", "--envs", "4", "--threads", "2", "--steps", "20000", "--json"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    assert_eq!((v["envs"].as_u64(), v["threads"].as_u64()), (Some(4), Some(2)));
}

#[test]
fn bad_arguments_exit_2_with_one_line_past_the_parser() {
    for args in [
        &["bench", "env", "CartPole-v9"][..],
        &["bench", "env", "CartPole-v1", "--envs", "0"],
        &["bench", "nn", "--seconds", "0"],
        &["bench", "nn", "--seconds", "inf"],
        &["bench", "offpolicy", "--seconds", "inf"],
        &["bench", "offpolicy", "--seconds", "NaN"],
        &["bench", "offpolicy", "--batch", "0"],
        &["check-parity", "/no/such/file.json"],
    ] {
        let o = trustrl(args);
        assert_eq!(o.code, 2, "{args:?}: {}{}", o.stdout, o.stderr);
        assert_eq!(o.stderr.trim().lines().count(), 1, "{args:?}: {}", o.stderr);
    }
    let o = trustrl(&["bench", "env", "CartPole-v9"]);
    assert!(o.stderr.contains("CartPole-v9") && o.stderr.contains("CartPole-v1"), "{}", o.stderr);
}

#[test]
fn command_line_errors_show_clap_s_whole_message_and_exit_2() {
    // (arguments, what the message must say)
    let cases: [(&[&str], &[&str]); 5] = [
        (&["plot", "/some/run"], &["required", "--out <OUT>", "Usage: trustrl plot"]),
        (&["check-parity"], &["required", "<FILES>...", "Usage: trustrl check-parity"]),
        (&["evns"], &["unrecognized subcommand", "similar subcommand exists: 'envs'", "Usage:"]),
        (&["bench", "env", "CartPole-v1", "--stepz", "3"], &["similar argument exists: '--steps'", "Usage:"]),
        (&["bench", "env", "CartPole-v1", "--steps", "many"], &["invalid value 'many'", "--steps"]),
    ];
    for (args, says) in cases {
        let o = trustrl(args);
        assert_eq!(o.code, 2, "{args:?}: {}{}", o.stdout, o.stderr);
        for s in says {
            assert!(o.stderr.contains(s), "{args:?}: no {s:?} in {}", o.stderr);
        }
        assert!(o.stdout.is_empty(), "{args:?}: {}", o.stdout);
    }
}

/// Runs `trustrl` with stdout a pipe whose reading end is closed before it starts (as when `head`
/// has exited), so its first write to stdout fails with a broken pipe.
fn trustrl_into_closed_pipe(args: &[&str]) -> Out {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_trustrl"))
        .args(args)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("run trustrl");
    Out {
        code: o.status.code().unwrap_or(-1),
        stdout: String::new(),
        stderr: String::from_utf8_lossy(&o.stderr).into(),
    }
}

#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    let cartpole = parity("CartPole-v1.json");
    for args in [
        &["envs"][..],
        &["envs", "--json"],
        &["check-parity", &cartpole],
        &["bench", "env", "CartPole-v1", "--steps", "1000", "--json"],
        &["bench", "env", "CartPole-v1", "--steps", "1000"],
        &["--help"],
    ] {
        let o = trustrl_into_closed_pipe(args);
        assert_eq!((o.code, o.stderr.as_str()), (0, ""), "{args:?}");
    }
}

#[test]
fn help_is_available_for_each_command() {
    for args in [&["--help"][..], &["envs", "--help"], &["check-parity", "--help"], &["bench", "env", "--help"]] {
        let o = trustrl(args);
        assert_eq!(o.code, 0, "{args:?}");
        assert!(o.stdout.contains("Usage"), "{args:?}: {}", o.stdout);
    }
}

#[test]
fn train_rejects_a_config_typo_with_the_key_and_exit_2() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-train-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "env = \"CartPole-v1\"\nalgo = \"ppo\"\ntotal_timesteps = 1000\n[ppo]\nn_step = 8\n").unwrap();
    let o = trustrl(&["train", cfg.to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("n_step") && o.stderr.trim().lines().count() == 1, "{}", o.stderr);
    let o = trustrl(&["train", cfg.to_str().unwrap(), "--set", "ppo.gamma=2"]);
    assert_eq!(o.code, 2);
}

#[test]
fn train_writes_a_run_folder_with_a_summary() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-run-{}", std::process::id()));
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/ppo-cartpole.toml");
    let o = trustrl(&[
        "train",
        cfg.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "total_timesteps=2048",
        "--set",
        "eval_episodes=2",
    ]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for key in [
        "eval_mean_return",
        "eval_std_return",
        "eval_mean_cost",
        "eval_episodes",
        "env_steps",
        "wall_clock_s",
        "steps_per_s",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["env_steps"], 2048);
    let exported = dir.join("exported");
    let o = trustrl(&["export", dir.to_str().unwrap(), "--out", exported.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(exported.join("policy.json")).unwrap()).unwrap();
    assert_eq!(p["format"], "trustrl-policy/1");
    assert_eq!(p["action"]["kind"], "argmax");
    assert!(exported.join("policy.safetensors").exists());
    let o = trustrl(&["export", "/no/such/run", "--out", exported.to_str().unwrap()]);
    assert_eq!(o.code, 2);
    let o = trustrl(&["eval", dir.to_str().unwrap(), "--episodes", "3", "--json"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let e: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    assert_eq!(e["eval_episodes"], 3);
    assert!(e["eval_mean_return"].as_f64().unwrap() >= 1.0);
    let png = dir.join("curves.png");
    let o = trustrl(&["plot", dir.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "a PNG image");
    let o = trustrl(&["plot", "/no/such/run", "--out", png.to_str().unwrap()]);
    assert_eq!(o.code, 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_stop_at_then_resume_ends_like_an_uninterrupted_run() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-resume-{}", std::process::id()));
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/dqn-cartpole.toml");
    let (whole, parts) = (dir.join("whole"), dir.join("parts"));
    let common = ["--set", "total_timesteps=3000", "--set", "eval_episodes=2", "--set", "dqn.learning_starts=500"];
    let mut args = vec!["train", cfg.to_str().unwrap(), "--out", whole.to_str().unwrap()];
    args.extend(common);
    assert_eq!(trustrl(&args).code, 0);
    let mut args = vec!["train", cfg.to_str().unwrap(), "--out", parts.to_str().unwrap(), "--stop-at", "1200"];
    args.extend(common);
    let o = trustrl(&args);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("--resume"), "{}", o.stdout);
    let o = trustrl(&["train", "--resume", parts.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let policy = |d: &PathBuf| std::fs::read(d.join("policy.safetensors")).unwrap();
    assert!(policy(&whole) == policy(&parts), "resumed policy differs from the uninterrupted one");
    // --resume takes its config from the run folder: a config file or --set beside it is refused.
    let o = trustrl(&["train", cfg.to_str().unwrap(), "--resume", parts.to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    let o = trustrl(&["train", "--resume", dir.join("nothing").to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn study_trains_every_config_and_seed_and_writes_the_table_and_plot() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-study-{}", std::process::id()));
    let cfg = |algo: &str| {
        let p = dir.join(format!("{algo}-scp.toml"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            &p,
            format!(
                "env = \"SafeCartPole-v0\"\nalgo = \"{algo}\"\ntotal_timesteps = 2048\neval_freq = 0\neval_episodes = 2\n\
                 [ppo]\nn_envs = 2\nn_steps = 128\n[lagrange]\ncost_limit = 5.0\n"
            ),
        )
        .unwrap();
        p.display().to_string()
    };
    let (ppo, lag) = (cfg("ppo"), cfg("ppo_lag"));
    let out = dir.join("study");
    let o = trustrl(&["study", &ppo, &lag, "--seeds", "2", "--cost-limit", "5", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for f in ["study.md", "study.json", "study.png", "ppo-scp-s0/summary.json", "ppo_lag-scp-s1/metrics.csv"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let table = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(table.contains("| ppo-scp | 2 |") && table.contains("| ppo_lag-scp | 2 |"), "{table}");
    assert!(table.contains("P(x's final return > y's) [95 % CI]") && table.contains("lower cost is better"), "{table}");
    let read_json = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap()
    };
    let json = read_json();
    let runs = &json["runs"];
    assert_eq!(runs.as_array().unwrap().len(), 4);
    assert!(runs[2]["final_lambda"].as_f64().is_some() && runs[0]["final_lambda"].is_null());
    // Two seeds per config: every IQM has an interval holding it, and P(x > y) + P(y > x) = 1.
    let st = &json["statistics"];
    assert_eq!(st["bootstrap_reps"], 5000);
    for c in st["configs"].as_array().unwrap() {
        let e = &c["final_return"];
        let (lo, point, hi) =
            (e["ci"]["lo"].as_f64().unwrap(), e["point"].as_f64().unwrap(), e["ci"]["hi"].as_f64().unwrap());
        assert!(lo <= point && point <= hi, "{c}");
    }
    let better = st["higher_return"].as_array().unwrap();
    assert_eq!(better.len(), 2);
    let sum = better[0]["estimate"]["point"].as_f64().unwrap() + better[1]["estimate"]["point"].as_f64().unwrap();
    assert!((sum - 1.0).abs() < 1e-12, "{better:?}");
    // One seed (the trained seed-0 folders, reused): the intervals are undefined, not zero-width.
    let o =
        trustrl(&["study", &ppo, &lag, "--seeds", "1", "--reuse", "--cost-limit", "5", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let table = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(table.contains("| ppo-scp | 1 |") && table.contains("[undefined]"), "{table}");
    let json = read_json();
    assert!(json["statistics"]["configs"][0]["final_return"]["ci"].is_null(), "{json}");
    let o = trustrl(&["study", &ppo, "--bootstrap-reps", "0", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    let o = trustrl(&["study", &ppo, "--episodes", "0", "--reuse", "--out", out.to_str().unwrap()]);
    assert!(o.code == 2 && o.stderr.contains("--episodes"), "{}", o.stderr);
    // Without --reuse, earlier runs are not trained over.
    let before = std::fs::read(out.join("ppo-scp-s0/metrics.csv")).unwrap();
    let o = trustrl(&["study", &ppo, "--seeds", "1", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 1, "{}", o.stderr);
    assert!(o.stderr.contains("--reuse") && o.stderr.contains("--force"), "{}", o.stderr);
    assert_eq!(std::fs::read(out.join("ppo-scp-s0/metrics.csv")).unwrap(), before);
    // The cost panel's limit line comes from the constrained run's summary.
    let png = dir.join("curves.png");
    let o = trustrl(&["plot", out.join("ppo_lag-scp-s0").to_str().unwrap(), "--out", png.to_str().unwrap()]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(png.exists());
    let o = trustrl(&["study", "/no/such.toml", "--out", out.to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_and_export_refuse_a_malformed_policy_with_exit_2() {
    use trustrl_learn::export::{write_policy, ActionHead};
    use trustrl_nn::{Activation, Mlp};
    let dir = std::env::temp_dir().join(format!("trustrl-cli-policy-{}", std::process::id()));
    let (d, out) = (dir.to_str().unwrap(), dir.join("exported"));
    let net = |inputs: usize| {
        let mut net = Mlp::<f32>::new(&[inputs, 8, 1], &[Activation::Tanh, Activation::Identity]).unwrap();
        net.params.iter_mut().enumerate().for_each(|(i, p)| *p = (i as f32 * 0.37).sin());
        net
    };
    let clip = |low: Vec<f32>, high: Vec<f32>| ActionHead::Clip { low, high };
    write_policy(&dir, "Pendulum-v1", &net(3), &clip(vec![-2.0], vec![2.0]), None).unwrap();
    let o = trustrl(&["eval", d, "--episodes", "1", "--json"]);
    assert_eq!(o.code, 0, "a valid policy evaluates: {}", o.stderr);
    let o = trustrl_into_closed_pipe(&["eval", d, "--episodes", "1"]);
    assert_eq!((o.code, o.stderr.as_str()), (0, ""));
    let cases = [
        (net(3), clip(vec![2.0], vec![-2.0]), "policy.json: action bound 0: low 2 > high -2"),
        (net(3), clip(vec![], vec![]), "policy.json: action `low` has 0 values, Pendulum-v1's actions"),
        (
            net(4),
            clip(vec![-2.0], vec![2.0]),
            "policy.safetensors: tensor `layers.0.weight` has shape [8, 4], expected [8, 3]",
        ),
    ];
    for (net, head, says) in cases {
        write_policy(&dir, "Pendulum-v1", &net, &head, None).unwrap();
        for args in [&["eval", d, "--episodes", "1"][..], &["export", d, "--out", out.to_str().unwrap()]] {
            let o = trustrl(args);
            assert_eq!(o.code, 2, "{args:?} {says}: {}{}", o.stdout, o.stderr);
            assert!(o.stderr.contains(says) && !o.stderr.contains("panicked"), "{args:?}: {}", o.stderr);
            assert_eq!(o.stderr.trim().lines().count(), 1, "{}", o.stderr);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `metrics.csv` without its last column (the wall-clock rate), and `evaluations.csv`, of a run.
fn logs(dir: &std::path::Path) -> (Vec<String>, String) {
    let m = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let m = m.lines().map(|l| l.rsplit_once(',').map_or(l, |x| x.0).to_string()).collect();
    (m, std::fs::read_to_string(dir.join("evaluations.csv")).unwrap())
}

#[test]
fn a_run_killed_at_random_moments_resumes_to_the_same_policy_and_clean_logs() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/ppo-cartpole.toml");
    let (whole, killed) = (dir.join("whole"), dir.join("killed"));
    let set = [
        "--set",
        "total_timesteps=40960",
        "--set",
        "checkpoint_freq=2048",
        "--set",
        "eval_freq=8192",
        "--set",
        "eval_episodes=2",
    ];
    let train = |out: &PathBuf| {
        let mut args = vec!["train", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend(set);
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let t0 = std::time::Instant::now();
    let o = trustrl(&train(&whole).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let full = t0.elapsed();
    // Kill moments drawn over the whole run (from before the first checkpoint to the export),
    // from a seed printed on failure.
    let seed = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos() as u64;
    let mut x = seed | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 1000) as f64 / 1000.0
    };
    let mut args = train(&killed);
    let mut kills = Vec::new();
    for k in 0..3 {
        // A resumed run has less left to do: kill it sooner.
        let delay = full.mul_f64(0.02 + if k == 0 { 0.93 } else { 0.5 } * next());
        let mut child = Command::new(env!("CARGO_BIN_EXE_trustrl"))
            .args(&args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(delay);
        let _ = child.kill(); // SIGKILL
        let status = child.wait().unwrap();
        let checkpointed = killed.join("checkpoint.safetensors").exists();
        kills.push(format!("{delay:?} ({status}, checkpoint: {checkpointed})"));
        // The folder exists once the run has started; continue it from then on.
        if killed.join("config.toml").exists() {
            args = vec!["train".into(), "--resume".into(), killed.to_str().unwrap().into()];
        } else {
            let _ = std::fs::remove_dir_all(&killed);
        }
    }
    eprintln!("uninterrupted run {full:?}; killed after {kills:?}");
    let o = trustrl(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.code, 0, "seed {seed}, kills {kills:?}: {}", o.stderr);
    let policy = |d: &PathBuf| std::fs::read(d.join("policy.safetensors")).unwrap();
    assert!(policy(&whole) == policy(&killed), "seed {seed}, kills {kills:?}: the policies differ");
    assert_eq!(logs(&whole), logs(&killed), "seed {seed}, kills {kills:?}: the logs differ");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_refuses_a_used_run_folder_and_force_replaces_it() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-refuse-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/ppo-cartpole.toml");
    let args = ["train", cfg.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--set", "total_timesteps=512"];
    assert_eq!(trustrl(&args).code, 0);
    let before = std::fs::read(dir.join("metrics.csv")).unwrap();
    let o = trustrl(&args);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("--resume") && o.stderr.contains("--force"), "{}", o.stderr);
    assert_eq!(o.stderr.trim().lines().count(), 1, "{}", o.stderr);
    assert_eq!(std::fs::read(dir.join("metrics.csv")).unwrap(), before, "not a byte changed");
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = trustrl(&forced);
    assert_eq!(o.code, 0, "{}", o.stderr);
    // A config kept inside the run folder is never replaced by --force.
    let inner = dir.join("my.toml");
    std::fs::copy(&cfg, &inner).unwrap();
    let o = trustrl(&["train", inner.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--force"]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert_eq!(std::fs::read(&inner).unwrap(), std::fs::read(&cfg).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_diverging_run_stops_with_exit_1_naming_the_quantity() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-diverge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/ppo-cartpole.toml");
    let (cfg, out) = (cfg.to_str().unwrap(), dir.to_str().unwrap());
    let o = trustrl(&["train", cfg, "--out", out, "--set", "ppo.learning_rate=1e30", "--set", "total_timesteps=2048"]);
    assert_eq!(o.code, 1, "{}", o.stderr);
    assert!(o.stderr.contains("diverged") && o.stderr.contains("not finite at step"), "{}", o.stderr);
    assert!(!dir.join("policy.safetensors").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dataset_writes_a_file_refuses_to_overwrite_and_names_the_generators() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-dataset-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let file = dir.join("sub/maze.safetensors");
    let path = file.to_str().unwrap();
    let args = ["dataset", "SafePointMaze-v0", "--transitions", "3000", "--seed", "5", "--out", path];
    let o = trustrl(&args);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("3000 transitions") && o.stdout.contains("violations"), "{}", o.stdout);
    let d = trustrl_learn::offline::Dataset::load(&file).unwrap();
    assert_eq!((d.meta.env_id.as_str(), d.meta.seed, d.data.len()), ("SafePointMaze-v0", 5, 3000));
    assert!(d.meta.violations > 0 && o.stdout.contains(&format!("{} violations", d.meta.violations)));
    assert_eq!(d.data, trustrl_env::offline::constraint_data("SafePointMaze-v0", 3000, 5).unwrap());
    // No overwrite without --force; the file is left alone.
    let o = trustrl(&args);
    assert_eq!(o.code, 2, "{}", o.stdout);
    assert!(o.stderr.contains("--force") && o.stderr.trim().lines().count() == 1, "{}", o.stderr);
    let mut forced = args.to_vec();
    forced.extend(["--force", "--seed", "6"]);
    forced.splice(4..6, []);
    let o = trustrl(&forced);
    assert_eq!(o.code, 0, "{forced:?}: {}", o.stderr);
    assert_eq!(trustrl_learn::offline::Dataset::load(&file).unwrap().meta.seed, 6);
    // An environment without a generator: exit 2, one line naming those there are.
    let o = trustrl(&["dataset", "CartPole-v1", "--out", dir.join("x").to_str().unwrap()]);
    assert_eq!(o.code, 2);
    assert_eq!(o.stderr.trim().lines().count(), 1, "{}", o.stderr);
    assert!(o.stderr.contains("CartPole-v1") && o.stderr.contains("SafeNavigation2-v0"), "{}", o.stderr);
    assert!(!dir.join("x").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_robustness_wrapper_option_is_refused_with_the_key_and_exit_2() {
    let dir = std::env::temp_dir().join(format!("trustrl-cli-robust-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("bad.toml");
    let text = |w: &str| {
        format!("algo = \"sac\"\ntotal_timesteps = 1000\n[env]\nid = \"Pendulum-v1\"\n[[env.wrappers]]\n{w}\n")
    };
    for (w, needle) in [
        ("kind = \"action_delay\"\nsteps = 2\naugmnt = true", "augmnt"),
        ("kind = \"action_delay\"\nmin = 3\nmax = 1", "`min`"),
        ("kind = \"disturbance\"\nstrength = 2.0", "`strength`"),
        (
            "kind = \"randomize_params\"\nparams = { m = { dist = \"log_uniform\", low = 0.0, high = 2.0 } }",
            "params.m.low",
        ),
    ] {
        std::fs::write(&cfg, text(w)).unwrap();
        let o = trustrl(&["train", cfg.to_str().unwrap(), "--out", dir.join("run").to_str().unwrap()]);
        assert_eq!(o.code, 2, "{w}: {}", o.stderr);
        assert!(o.stderr.contains("env.wrappers[0]") && o.stderr.contains(needle), "{w}: {}", o.stderr);
        assert_eq!(o.stderr.trim().lines().count(), 1, "{}", o.stderr);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn envs_shows_the_disturbance_inputs_and_the_robustness_wrappers() {
    let o = trustrl(&["envs"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("disturbance: Box([-10], [10], (1,), float32) (1 component)"), "{}", o.stdout);
    for kind in ["action_delay", "observation_delay", "randomize_params", "drift", "actuator_gain", "disturbance"] {
        assert!(o.stdout.contains(&format!("    {kind} ")), "{kind} missing");
    }
    let v: serde_json::Value = serde_json::from_str(&trustrl(&["envs", "--json"]).stdout).unwrap();
    let row = |id: &str| v.as_array().unwrap().iter().find(|r| r["id"] == id).unwrap().clone();
    assert_eq!(row("Pendulum-v1")["disturbance"], serde_json::json!({"dim": 1, "low": [-2.0], "high": [2.0]}));
    assert_eq!(row("MountainCar-v0")["disturbance"], serde_json::Value::Null);
    assert!(row("CartPole-v1")["dactyl_preset"].to_string().contains("masspole"));
}
