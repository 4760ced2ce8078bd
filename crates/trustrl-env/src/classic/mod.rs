//! Classic-control environments, operation-for-operation ports of Gymnasium 1.4.0's
//! `gymnasium/envs/classic_control`: internal state in `f64`, observations in `f32`, the same formula
//! order (no fused multiply-add), libm's `sin`/`cos`. Replaying Gymnasium's recorded episodes from
//! their initial states reproduces every observation (see `tests/parity.rs`).

mod acrobot;
mod cartpole;
mod continuous_mountain_car;
mod mountain_car;
mod pendulum;

pub use acrobot::{Acrobot, AcrobotParams};
pub use cartpole::{CartPole, CartPoleParams};
pub use continuous_mountain_car::{MountainCarContinuous, MountainCarContinuousParams};
pub use mountain_car::{MountainCar, MountainCarParams};
pub use pendulum::{Pendulum, PendulumParams};

use crate::{EnvError, EnvRng, Result};
use rand::Rng;

/// NumPy's `Generator.uniform(low, high)`: `low + (high - low) * U[0, 1)`.
pub(crate) fn uniform(rng: &mut EnvRng, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

/// Checks that a restored state has `N` finite values.
pub(crate) fn state_array<const N: usize>(state: &[f64]) -> Result<[f64; N]> {
    let s: [f64; N] =
        state.try_into().map_err(|_| EnvError::InvalidState(format!("expected {N} values, got {}", state.len())))?;
    if s.iter().any(|v| !v.is_finite()) {
        return Err(EnvError::InvalidState(format!("non-finite value in {s:?}")));
    }
    Ok(s)
}
