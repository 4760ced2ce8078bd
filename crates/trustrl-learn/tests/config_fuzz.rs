//! No config value can panic, abort or hang a run: every key of every shipped config (and every
//! other setting of its algorithm's sections) set to NaN, ±inf, −1, 0, a huge number and wrong
//! types either fails to parse with an error naming the key, or trains one unit to a clean end.
//! A run may also end in a divergence stop (a clear error); one that ends with non-finite weights
//! or losses has slipped past the divergence guard and fails the test. The `[env]` table's values
//! (time limit, physical parameters, wrapper options) are fuzzed the same way.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};
use trustrl_learn::config::TrainConfig;
use trustrl_learn::runner::checkpoint::Checkpoint;
use trustrl_learn::runner::{run, Outcome, RunOptions};

const CONFIGS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
/// A case still running after this long is a hang.
const HANG: Duration = Duration::from_secs(120);

fn shipped() -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = std::fs::read_dir(CONFIGS)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read_to_string(&p).unwrap()))
        // Configs that pre-train on an offline dataset (`risk.offline_data`) need its file, which
        // the repository does not ship; their bad inputs are tested in tests/recovery.rs.
        .filter(|(_, text)| !text.contains("offline_data"))
        .collect();
    out.sort();
    assert!(out.len() >= 20, "found {} configs", out.len());
    out
}

/// The config sections `algo` reads.
fn sections(algo: &str) -> &'static [&'static str] {
    match algo {
        "ppo" => &["ppo"],
        "ppo_lag" | "rcpo" => &["ppo", "lagrange"],
        "ppo_pid_lag" => &["ppo", "pid"],
        "sac_lag" => &["sac", "lagrange"],
        "sqrl" => &["sac", "risk", "sqrl"],
        "sac_risk_lag" | "sac_risk_rcpo" => &["sac", "risk", "risk_lagrange"],
        "a2c" => &["a2c"],
        "reinforce" => &["reinforce"],
        "dqn" => &["dqn"],
        "sac" => &["sac"],
        "td3" => &["td3"],
        "ddpg" => &["ddpg"],
        "q_learning" | "sarsa" | "expected_sarsa" => &["tabular"],
        other => panic!("unknown algo {other}"),
    }
}

/// Optional settings, absent from a resolved config unless set.
const OPTIONAL: &[&str] =
    &["ppo.clip_range_vf", "ppo.target_kl", "sac.ent_coef", "sac.target_entropy", "lagrange.lambda_max"];

/// Every key the config's algorithm reads (the file's and the defaults'), with its resolved value:
/// the resolved config lists every field.
fn keys(cfg: &TrainConfig) -> Vec<(String, Option<toml::Value>)> {
    let table: toml::Table = cfg.to_toml().unwrap().parse().unwrap();
    let algo = table["algo"].as_str().unwrap().to_string();
    let mut out = Vec::new();
    for (k, v) in &table {
        match v {
            toml::Value::Table(t) if sections(&algo).contains(&k.as_str()) => {
                out.extend(t.iter().map(|(sk, sv)| (format!("{k}.{sk}"), Some(sv.clone()))))
            }
            toml::Value::Table(_) => {}
            _ => out.push((k.clone(), Some(v.clone()))),
        }
    }
    for o in OPTIONAL {
        if sections(&algo).contains(&o.split('.').next().unwrap()) && !out.iter().any(|(k, _)| k == o) {
            out.push((o.to_string(), None));
        }
    }
    out
}

/// The values every key is fuzzed with (TOML), plus element-wise ones for arrays.
fn values(v: Option<&toml::Value>) -> Vec<String> {
    let mut out: Vec<String> = ["nan", "inf", "-inf", "-1", "0", "\"x\"", "[1]", "{ a = 1 }"].map(String::from).into();
    match v {
        // Also the most passes, gradient steps or episodes per unit allowed.
        Some(toml::Value::Integer(_)) => {
            out.extend(["1000000000000000000", "-1000000000000000000", "10000"].map(String::from))
        }
        Some(toml::Value::Array(_)) => {
            out.extend(["[0]", "[-1]", "[nan]", "[1000000000000000000]", "[64, 0]", "[65536, 65536]"].map(String::from))
        }
        // Floats (and optional floats): also the integer spellings, which TOML types apart, and the
        // largest coefficient allowed, which may diverge but must not panic.
        _ => out.extend(["1e300", "-1e300", "-1.0", "0.0", "1000000000000000000", "1e6"].map(String::from)),
    }
    out
}

/// Overrides that keep a case short (one unit of a few hundred steps, small networks), except
/// for the key under test.
fn shrink(cfg: &TrainConfig, key: &str) -> Vec<String> {
    let algo = cfg.to_toml().unwrap().parse::<toml::Table>().unwrap()["algo"].as_str().unwrap().to_string();
    let mut o = vec![("total_timesteps".to_string(), "256"), ("eval_episodes".into(), "2")];
    for s in sections(&algo) {
        let set: &[(&str, &str)] = match *s {
            "ppo" => &[("n_envs", "2"), ("n_steps", "32"), ("batch_size", "32"), ("hidden", "[16, 16]")],
            "a2c" => &[("n_envs", "2"), ("n_steps", "8"), ("hidden", "[16, 16]")],
            "reinforce" => &[("episodes_per_update", "2"), ("hidden", "[16, 16]")],
            // Learning from the first step, so that the first unit has a gradient step.
            "dqn" | "sac" | "td3" | "ddpg" => {
                &[("learning_starts", "0"), ("batch_size", "16"), ("hidden", "[16, 16]"), ("train_freq", "4")]
            }
            _ => &[],
        };
        o.extend(set.iter().map(|&(k, v)| (format!("{s}.{k}"), v)));
    }
    o.into_iter().filter(|(k, _)| k != key).map(|(k, v)| format!("{k}={v}")).collect()
}

/// The message of the last panic (set by the hook installed in [`silence_panics`]).
static PANIC: Mutex<Option<String>> = Mutex::new(None);

fn silence_panics() {
    std::panic::set_hook(Box::new(|info| {
        *PANIC.lock().unwrap_or_else(|e| e.into_inner()) = Some(info.to_string());
    }));
}

enum Verdict {
    /// Refused by `from_toml` with this message.
    Refused(String),
    /// Trained; `Some` names non-finite checkpoint arrays or summary values.
    Trained(Option<String>),
    /// The run failed with this error.
    RunError(String),
}

/// Parses `text` with `overrides` and, if accepted, runs one unit in a fresh folder.
fn case(text: &str, overrides: &[String], dir: &Path) -> Verdict {
    let cfg = match TrainConfig::from_toml(text, overrides) {
        Ok(c) => c,
        Err(e) => return Verdict::Refused(e.to_string()),
    };
    let _ = std::fs::remove_dir_all(dir);
    let opts = RunOptions { stop_at: Some(1), ..Default::default() };
    let out = run(&cfg, dir, &opts, |_| {});
    let verdict = match out {
        Err(e) => Verdict::RunError(e.to_string()),
        Ok(outcome) => {
            let mut bad: Vec<String> = match Checkpoint::read(dir) {
                Ok(ck) => ck.non_finite_arrays().into_iter().map(String::from).collect(),
                Err(e) => vec![format!("no checkpoint: {e}")],
            };
            if let Outcome::Finished(s) = &outcome {
                if !s.eval_mean_return.is_finite() {
                    bad.push(format!("eval_mean_return {}", s.eval_mean_return));
                }
            }
            bad.extend(non_finite_losses(dir, cfg.algo.constrained(), false));
            Verdict::Trained((!bad.is_empty()).then(|| bad.join(", ")))
        }
    };
    let _ = std::fs::remove_dir_all(dir);
    verdict
}

/// Loss columns of `metrics.csv` that hold an infinity, or (with `all_units`) a NaN in every row.
/// A NaN alone marks a unit without that part's step (TD3's delayed actor); a diverged network
/// shows in the checkpoint. The cost critic's columns count for constrained learners only.
fn non_finite_losses(dir: &Path, constrained: bool, all_units: bool) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    let mut bad = Vec::new();
    for (j, name) in header.iter().enumerate() {
        if !name.ends_with("loss") || (name.starts_with("cost") && !constrained) {
            continue;
        }
        let col: Vec<f64> = rows.iter().filter_map(|r| r.get(j).copied()).collect();
        let all_nan = !col.is_empty() && col.iter().all(|v| v.is_nan());
        if col.iter().any(|v| v.is_infinite()) || (all_units && all_nan) {
            bad.push(name.to_string());
        }
    }
    bad
}

/// Runs `case` on a thread of its own: a panic is caught (with its message), a hang reported.
fn guarded(text: &str, overrides: Vec<String>, dir: PathBuf) -> Result<Verdict, String> {
    let (tx, rx) = mpsc::channel();
    let text = text.to_string();
    std::thread::spawn(move || {
        let r = catch_unwind(AssertUnwindSafe(|| case(&text, &overrides, &dir)));
        let _ = tx.send(r);
    });
    match rx.recv_timeout(HANG) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(_)) | Err(mpsc::RecvTimeoutError::Disconnected) => {
            Err(format!("panicked: {}", PANIC.lock().unwrap().take().unwrap_or_default()))
        }
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("still running after {HANG:?} (hang)")),
    }
}

/// Whether `msg` names `key` as a word (`env`, not the `env` of "environment").
fn names(msg: &str, key: &str) -> bool {
    let ident = |c: Option<char>| c.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
    msg.match_indices(key)
        .any(|(i, _)| !ident(msg[..i].chars().next_back()) && !ident(msg[i + key.len()..].chars().next()))
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("trustrl-config-fuzz-{}-{name}", std::process::id()))
}

#[test]
fn no_config_value_panics_aborts_or_hangs() {
    silence_panics();
    let t0 = Instant::now();
    let dir = scratch("case");
    let (mut failures, mut non_finite) = (Vec::new(), Vec::new());
    let (mut cases, mut refused, mut trained, mut diverged) = (0, 0, 0, 0);
    for (file, text) in shipped() {
        let cfg = TrainConfig::from_toml(&text, &[]).unwrap_or_else(|e| panic!("{file}: {e}"));
        for (key, resolved) in keys(&cfg) {
            let last = key.rsplit('.').next().unwrap().to_string();
            for value in values(resolved.as_ref()) {
                cases += 1;
                let mut overrides = shrink(&cfg, &key);
                overrides.push(format!("{key}={value}"));
                let what = format!("{file}: {key} = {value}");
                match guarded(&text, overrides, dir.clone()) {
                    Err(e) => failures.push(format!("{what}: {e}")),
                    Ok(Verdict::Refused(msg)) => {
                        refused += 1;
                        if !names(&msg, &last) {
                            failures.push(format!("{what}: the error does not name `{last}`: {msg}"));
                        }
                    }
                    // Refused when the run is built (the environment spec), or stopped by the
                    // divergence guard: both clear errors.
                    Ok(Verdict::RunError(msg)) if names(&msg, &last) || msg.contains("training diverged") => {
                        diverged += msg.contains("training diverged") as usize;
                    }
                    Ok(Verdict::RunError(msg)) => {
                        failures.push(format!("{what}: accepted, then the run failed: {msg}"))
                    }
                    Ok(Verdict::Trained(bad)) => {
                        trained += 1;
                        if let Some(bad) = bad {
                            non_finite.push(format!("{what}: {bad}"));
                        }
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "config fuzz: {cases} cases ({refused} refused, {trained} trained one unit, {diverged} stopped by the divergence guard) in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    // A run that ended with non-finite weights or losses slipped past the divergence guard.
    failures.extend(non_finite.iter().map(|c| format!("{c}: non-finite, and the divergence guard did not stop it")));
    assert!(failures.is_empty(), "{} failing cases:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn every_shipped_config_trains_a_unit_on_its_environment() {
    let mut failures = Vec::new();
    for (file, text) in shipped() {
        let cfg = TrainConfig::from_toml(&text, &[]).unwrap();
        // The file's hyperparameters, but a short first unit: an on-policy rollout of ~256 steps,
        // off-policy learning from step 100 on.
        let t = cfg.to_toml().unwrap().parse::<toml::Table>().unwrap();
        let mut o = vec![];
        for s in sections(t["algo"].as_str().unwrap()) {
            match *s {
                "ppo" | "a2c" => {
                    let n_envs = t[*s]["n_envs"].as_integer().unwrap();
                    let n_steps = (256 / n_envs).max(1);
                    o.push(format!("{s}.n_steps={n_steps}"));
                    if *s == "ppo" {
                        let batch = t[*s]["batch_size"].as_integer().unwrap().min(n_envs * n_steps);
                        o.push(format!("{s}.batch_size={batch}"));
                    }
                }
                "dqn" | "sac" | "td3" | "ddpg" => o.push(format!("{s}.learning_starts=100")),
                _ => {}
            }
        }
        let dir = scratch(&file);
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = TrainConfig::from_toml(&text, &o).unwrap_or_else(|e| panic!("{file}: {e}"));
        let opts = RunOptions { stop_at: Some(300), ..Default::default() };
        match run(&cfg, &dir, &opts, |_| {}) {
            Err(e) => failures.push(format!("{file}: {e}")),
            Ok(_) => {
                let ck = Checkpoint::read(&dir).unwrap();
                let bad = [
                    ck.non_finite_arrays().into_iter().map(String::from).collect(),
                    non_finite_losses(&dir, cfg.algo.constrained(), true),
                ];
                if !bad.concat().is_empty() {
                    failures.push(format!("{file}: non-finite {:?}", bad.concat()));
                }
                let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
                if metrics.lines().count() < 2 {
                    failures.push(format!("{file}: no unit logged in 300 steps"));
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A table-form `[env]` with a value of each kind a user types there; `{key}` placeholders.
const ENV_TABLE: &str = "algo = \"sac\"\ntotal_timesteps = 300\neval_episodes = 1\neval_freq = 0\n\
    [env]\nid = \"Pendulum-v1\"\nmax_episode_steps = {max_episode_steps}\n\
    params = { max_torque = {max_torque}, g = {g} }\n\
    [[env.wrappers]]\nkind = \"rescale_action\"\nmin = {min}\nmax = {max}\n\
    [[env.wrappers]]\nkind = \"normalize_observation\"\nepsilon = {epsilon}\nclip = {clip}\n\
    [[env.wrappers]]\nkind = \"noop_shield\"\npenalty = {penalty}\n\
    [sac]\nlearning_starts = 100\nbatch_size = 32\nhidden = [16, 16]\n";

#[test]
fn no_env_table_value_panics_aborts_or_hangs() {
    silence_panics();
    let valid = [
        ("max_episode_steps", "50"),
        ("max_torque", "2.0"),
        ("g", "10.0"),
        ("min", "-1.0"),
        ("max", "1.0"),
        ("epsilon", "1e-8"),
        ("clip", "10.0"),
        ("penalty", "0.5"),
    ];
    let dir = scratch("env-table");
    let mut failures = Vec::new();
    for (key, _) in valid {
        let sample = if key == "max_episode_steps" { toml::Value::Integer(50) } else { toml::Value::Float(1.0) };
        for value in values(Some(&sample)) {
            let mut text = ENV_TABLE.to_string();
            for (k, v) in valid {
                text = text.replace(&format!("{{{k}}}"), if k == key { &value } else { v });
            }
            let what = format!("env table: {key} = {value}");
            match guarded(&text, Vec::new(), dir.clone()) {
                Err(e) => failures.push(format!("{what}: {e}")),
                Ok(Verdict::Refused(msg) | Verdict::RunError(msg)) => {
                    if !names(&msg, key) && !msg.contains("training diverged") {
                        failures.push(format!("{what}: the error does not name `{key}`: {msg}"));
                    }
                }
                Ok(Verdict::Trained(Some(bad))) => failures.push(format!("{what}: non-finite past the guard: {bad}")),
                Ok(Verdict::Trained(None)) => {}
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    // Printed as well: the panic hook is silenced for the cases.
    failures.iter().for_each(|f| eprintln!("{f}"));
    assert!(failures.is_empty(), "{} failing cases:\n{}", failures.len(), failures.join("\n"));
}
