pub mod bench;
pub mod envs;
pub mod eval;
pub mod export;
pub mod parity;
pub mod plot;
pub mod study;
pub mod train;

use trustrl_env::EnvError;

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
