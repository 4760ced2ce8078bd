//! Parity with Gymnasium: replay recorded reference files (`../shared/parity/`, format in their `note`).
//!
//! - `<EnvId>.json`: whole episodes. The environment is put into each episode's `initial_state`, the
//!   recorded actions are replayed, and every observation (|Δ| ≤ [`OBS_TOL`]), reward (≤ [`REWARD_TOL`])
//!   and flag (exactly) is compared.
//! - `<EnvId>.table.json`: toy-text transition tables `P[s][a]` and initial-state distributions,
//!   compared exactly, and the default time limit.

use crate::registry::{spec, Kwargs};
use crate::toy_text::{CliffWalking, FrozenLake, Table, Tabular, TabularModel, TaxiModel};
use crate::{ActionRef, EnvError, PhysicalParams};
use serde::Deserialize;
use serde_json::Value;
use std::path::Path;
use thiserror::Error;

/// Observation tolerance: float32 precision.
pub const OBS_TOL: f64 = 1e-5;
/// Reward tolerance.
pub const REWARD_TOL: f64 = 1e-6;

/// Why a parity file could not be checked at all (a mismatch is not an error: see [`ParityReport`]).
#[derive(Debug, Error)]
pub enum ParityError {
    #[error("cannot read {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path} is not a parity file: {source}")]
    Format { path: String, source: serde_json::Error },
    #[error("{path}: {source}")]
    Env { path: String, source: EnvError },
}

#[derive(Debug, Deserialize)]
struct EpisodeFile {
    env: String,
    #[serde(default)]
    kwargs: Kwargs,
    episodes: Vec<Episode>,
}

#[derive(Debug, Deserialize)]
struct Episode {
    seed: u64,
    initial_state: Vec<f64>,
    initial_obs: Vec<f64>,
    steps: Vec<StepRecord>,
}

#[derive(Debug, Deserialize)]
struct StepRecord {
    action: Value,
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

/// `[probability, next_state, reward, terminated]`.
type OutcomeRecord = (f64, usize, f64, bool);

#[derive(Debug, Deserialize)]
struct TableFile {
    env: String,
    #[serde(default)]
    kwargs: Kwargs,
    time_limit: Option<u32>,
    n_states: usize,
    n_actions: usize,
    isd: Vec<f64>,
    #[serde(rename = "P")]
    p: Vec<Vec<Vec<OutcomeRecord>>>,
}

/// The outcome of checking one file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParityReport {
    pub env: String,
    /// A toy-text table file (else an episode file).
    pub table: bool,
    /// Episodes replayed (0 for a table file).
    pub episodes: usize,
    /// Steps replayed, or transitions compared for a table file.
    pub steps: usize,
    pub max_obs_delta: f64,
    pub max_reward_delta: f64,
    /// Human-readable mismatches (first few per episode); empty means parity holds. A file that
    /// compares nothing (no episodes, an episode without steps) is a mismatch, not a pass.
    pub mismatches: Vec<String>,
}

impl ParityReport {
    pub fn ok(&self) -> bool {
        self.mismatches.is_empty()
    }
}

/// Checks one parity file of either kind.
pub fn check_file(path: &Path) -> Result<ParityReport, ParityError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ParityError::Io { path: p.clone(), source })?;
    let value: Value = serde_json::from_str(&text).map_err(|source| ParityError::Format { path: p.clone(), source })?;
    let fmt = |source| ParityError::Format { path: p.clone(), source };
    if value.get("P").is_some() {
        let f: TableFile = serde_json::from_value(value).map_err(fmt)?;
        check_table(&f).map_err(|source| ParityError::Env { path: p, source })
    } else {
        let f: EpisodeFile = serde_json::from_value(value).map_err(fmt)?;
        check_episodes(&f).map_err(|source| ParityError::Env { path: p, source })
    }
}

fn check_episodes(f: &EpisodeFile) -> Result<ParityReport, EnvError> {
    let spec = spec(&f.env)?;
    let mut r = ParityReport {
        env: f.env.clone(),
        table: false,
        episodes: f.episodes.len(),
        steps: 0,
        max_obs_delta: 0.0,
        max_reward_delta: 0.0,
        mismatches: vec![],
    };
    if f.episodes.is_empty() {
        r.mismatches.push("no episodes to replay".into());
    }
    for (k, ep) in f.episodes.iter().enumerate() {
        let mut env = spec.make_with(&f.kwargs)?;
        let d = env.observation_space().flat_dim();
        let mut obs = vec![0.0f32; d];
        env.reset_into(Some(ep.seed), &mut obs)?;
        env.set_state(&ep.initial_state)?;
        env.observe_into(&mut obs);
        let mut bad = 0;
        let mut note = |r: &mut ParityReport, msg: String| {
            bad += 1;
            if bad <= 3 {
                r.mismatches.push(format!("episode {k} (seed {}): {msg}", ep.seed));
            }
        };
        let delta = |a: &[f32], b: &[f64]| {
            if a.len() != b.len() {
                return f64::INFINITY;
            }
            a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
        };
        if ep.steps.is_empty() {
            note(&mut r, "no steps recorded".into());
        }
        let d0 = delta(&obs, &ep.initial_obs);
        r.max_obs_delta = r.max_obs_delta.max(d0);
        if d0 > OBS_TOL {
            note(&mut r, format!("initial obs {obs:?} vs {:?}", ep.initial_obs));
        }
        let mut cont: Vec<f32>;
        for (t, s) in ep.steps.iter().enumerate() {
            let action = match &s.action {
                Value::Number(n) => {
                    ActionRef::Discrete(n.as_u64().ok_or_else(|| EnvError::InvalidAction(format!("{n}")))? as usize)
                }
                Value::Array(a) => {
                    // The references were recorded with float32 actions (the Box's dtype).
                    cont = a.iter().map(|v| v.as_f64().unwrap_or(f64::NAN) as f32).collect();
                    ActionRef::Continuous(&cont)
                }
                other => return Err(EnvError::InvalidAction(format!("unreadable action {other}"))),
            };
            let tr = match env.step_into(action, &mut obs) {
                Ok(tr) => tr,
                Err(e) => {
                    note(&mut r, format!("step {t}: {e}"));
                    break;
                }
            };
            r.steps += 1;
            let dobs = delta(&obs, &s.obs);
            let drew = (tr.reward - s.reward).abs();
            r.max_obs_delta = r.max_obs_delta.max(dobs);
            r.max_reward_delta = r.max_reward_delta.max(drew);
            if dobs > OBS_TOL {
                note(&mut r, format!("step {t}: obs {obs:?} vs {:?} (|Δ| {dobs:.3e})", s.obs));
            }
            if drew > REWARD_TOL {
                note(&mut r, format!("step {t}: reward {} vs {}", tr.reward, s.reward));
            }
            if tr.terminated != s.terminated || tr.truncated != s.truncated {
                note(
                    &mut r,
                    format!(
                        "step {t}: terminated/truncated {}/{} vs {}/{}",
                        tr.terminated, tr.truncated, s.terminated, s.truncated
                    ),
                );
            }
        }
    }
    Ok(r)
}

/// The table of the typed toy-text environment for `id`, built with Gymnasium-style kwargs
/// (boolean options select the variant, numeric ones set physical parameters).
pub fn toy_text_table(id: &str, kwargs: &Kwargs) -> Result<Table, EnvError> {
    fn with_params<M: TabularModel>(mut e: Tabular<M>, kwargs: &Kwargs) -> Result<Table, EnvError> {
        for (k, v) in kwargs {
            if let Some(x) = v.as_f64() {
                e.params.set(k, x)?;
            }
        }
        e.rebuild();
        Ok(e.table().clone())
    }
    let flag = |key: &str, default: bool| kwargs.get(key).and_then(Value::as_bool).unwrap_or(default);
    match id {
        "CliffWalking-v1" => with_params(CliffWalking::new(), kwargs),
        "FrozenLake-v1" | "FrozenLake8x8-v1" => {
            let big = id == "FrozenLake8x8-v1" || kwargs.get("map_name").and_then(Value::as_str) == Some("8x8");
            let s = flag("is_slippery", true);
            with_params(if big { FrozenLake::new_8x8(s) } else { FrozenLake::new_4x4(s) }, kwargs)
        }
        "Taxi-v4" => with_params(Tabular::from_model(TaxiModel { is_rainy: flag("is_rainy", false) }), kwargs),
        other => Err(EnvError::UnknownEnv {
            id: other.to_string(),
            known: "CliffWalking-v1, FrozenLake-v1, FrozenLake8x8-v1, Taxi-v4".into(),
        }),
    }
}

fn check_table(f: &TableFile) -> Result<ParityReport, EnvError> {
    let table = toy_text_table(&f.env, &f.kwargs)?;
    let mut r = ParityReport {
        env: f.env.clone(),
        table: true,
        episodes: 0,
        steps: 0,
        max_obs_delta: 0.0,
        max_reward_delta: 0.0,
        mismatches: vec![],
    };
    let limit = spec(&f.env)?.max_episode_steps;
    if limit != f.time_limit {
        r.mismatches.push(format!("time limit {limit:?} vs {:?}", f.time_limit));
    }
    if table.n_states != f.n_states || table.n_actions != f.n_actions {
        r.mismatches.push(format!("size {}×{} vs {}×{}", table.n_states, table.n_actions, f.n_states, f.n_actions));
        return Ok(r);
    }
    if table.isd != f.isd {
        r.mismatches.push("initial-state distribution differs".into());
    }
    for s in 0..f.n_states {
        for a in 0..f.n_actions {
            let ours: Vec<(f64, usize, f64, bool)> =
                table.outcomes(s, a).iter().map(|o| (o.prob, o.next_state, o.reward, o.terminated)).collect();
            let theirs = f.p.get(s).and_then(|row| row.get(a));
            r.steps += 1;
            if theirs != Some(&ours) && r.mismatches.len() < 5 {
                r.mismatches.push(format!("P[{s}][{a}]: {ours:?} vs {theirs:?}"));
            }
        }
    }
    Ok(r)
}
