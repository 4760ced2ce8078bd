pub mod bench;
pub mod dataset;
pub mod envs;
pub mod eval;
pub mod export;
pub mod falsify;
pub mod parity;
pub mod plot;
pub mod stress;
pub mod study;
pub mod train;

use std::path::Path;
use trustrl_env::{EnvConfig, EnvError};
use trustrl_learn::policy::Policy;
use trustrl_learn::LearnError;

/// The exported policy of a run folder (or of a `trustrl export` folder), its `policy.json`
/// document and the environment spec it was trained on, wrappers included. A folder without one,
/// or with a malformed one, is a usage error (exit code 2).
pub fn run_policy(dir: &Path) -> anyhow::Result<(serde_json::Value, Policy, EnvConfig)> {
    if !dir.join("policy.json").exists() {
        return crate::usage(format!("{} holds no exported policy (policy.json)", dir.display()));
    }
    let (doc, policy) = trustrl_learn::export::load_policy(dir).map_err(policy_arg_error)?;
    let spec = trustrl_learn::export::env_spec(&dir.join("policy.json"), &doc).map_err(policy_arg_error)?;
    Ok((doc, policy, spec))
}

/// Maps an environment error caused by the user's arguments to a usage error (exit code 2).
pub fn env_arg_error(e: EnvError) -> anyhow::Error {
    match e {
        EnvError::UnknownEnv { .. }
        | EnvError::InvalidConfig(_)
        | EnvError::UnknownParam { .. }
        | EnvError::InvalidParam { .. } => crate::UsageError(e.to_string()).into(),
        other => other.into(),
    }
}

/// Maps a report error to a usage error (exit code 2) where a given folder is not a readable run.
pub fn report_error(e: trustrl_report::ReportError) -> anyhow::Error {
    match e {
        trustrl_report::ReportError::Input(_) => crate::UsageError(e.to_string()).into(),
        other => other.into(),
    }
}

/// Maps a learning-layer error to a usage error (exit code 2) where it is about a file the user gave:
/// an exported policy that is malformed or does not fit its environment.
pub fn policy_arg_error(e: LearnError) -> anyhow::Error {
    match e {
        LearnError::Policy { .. } => crate::UsageError(e.to_string()).into(),
        other => other.into(),
    }
}
