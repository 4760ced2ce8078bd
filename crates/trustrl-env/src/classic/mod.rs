//! Classic-control environments, operation-for-operation ports of Gymnasium 1.4.0's
//! `gymnasium/envs/classic_control`: internal state in `f64`, observations in `f32`, the same formula
//! order (no fused multiply-add), libm's `sin`/`cos`, and libm's `pow` wherever Gymnasium writes `x**2`
//! (it is not always `x * x`). Replaying Gymnasium's recorded episodes from
//! their initial states reproduces every observation (see `tests/parity.rs`).

pub use acrobot::{Acrobot, AcrobotParams};
pub use cartpole::{CartPole, CartPoleParams, CartPoleVec, CARTPOLE_MAX_DISTURBANCE};
pub use continuous_mountain_car::{MountainCarContinuous, MountainCarContinuousParams};
pub use mountain_car::{MountainCar, MountainCarParams};
pub use pendulum::{Pendulum, PendulumParams, PENDULUM_MAX_DISTURBANCE};

use crate::{EnvError, EnvRng, Result};
use rand::{Rng, SeedableRng};

/// Python's and NumPy's `x ** 2` for a float: libm's `pow(x, 2)`, which is not always the rounded
/// product `x * x` (about 1 in 1200 values differ by an ulp). `black_box` keeps LLVM from folding the
/// call into a multiply.
#[inline]
pub(crate) fn py_sq(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// `reset(Some(seed))` reseeds the environment's RNG; `None` continues it.
pub(crate) fn reseed(rng: &mut EnvRng, seed: Option<u64>) {
    if let Some(s) = seed {
        *rng = EnvRng::seed_from_u64(s);
    }
}

/// The [`crate::Env`] methods every classic-control environment implements alike, over its fields
/// `params`, `state`, `phase`, `rng`, `observation_space`, `action_space` and its method `obs()`.
macro_rules! common_env_methods {
    ($params:ty, $obs:ty, $act:ty; snapshot $($field:ident),+) => {
        fn set_state(&mut self, state: &[f64]) -> Result<()> {
            self.state = crate::classic::state_array(state)?;
            self.phase = Phase::Running;
            Ok(())
        }
        crate::env::snapshot_methods!($($field),+);
        common_env_methods!($params, $obs, $act; base);
    };
    ($params:ty, $obs:ty, $act:ty) => {
        common_env_methods!($params, $obs, $act; snapshot state, phase, rng);
    };
    // The caller writes `set_state`, `snapshot` and `restore`.
    ($params:ty, $obs:ty, $act:ty; custom set_state) => {
        common_env_methods!($params, $obs, $act; base);
    };
    ($params:ty, $obs:ty, $act:ty; base) => {
        fn observation_space(&self) -> &Space {
            &self.observation_space
        }
        fn action_space(&self) -> &Space {
            &self.action_space
        }
        fn params(&self) -> &$params {
            &self.params
        }
        fn params_mut(&mut self) -> &mut $params {
            &mut self.params
        }
        fn state(&self) -> Vec<f64> {
            self.state.to_vec()
        }
        fn observe(&self) -> Option<$obs> {
            (self.phase != Phase::Fresh).then(|| self.obs())
        }
        fn sample_action(&mut self) -> $act {
            crate::Action::sample(&self.action_space, &mut self.rng)
        }
    };
}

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

mod acrobot;
pub(crate) mod cartpole;
mod continuous_mountain_car;
mod mountain_car;
mod pendulum;

#[cfg(test)]
mod tests {
    use super::py_sq;

    /// Pinned against glibc's libm, which Gymnasium's NumPy uses on this platform.
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn squares_follow_libm_pow_not_multiplication() {
        // Values where CPython/NumPy's `x**2` (libm pow) and `x * x` differ by an ulp.
        let x = 7.2249061795510094_f64;
        assert_eq!(py_sq(x), 52.19926930331436);
        assert_ne!(py_sq(x), x * x);
        let u = -1.387_047_3_f32;
        assert_eq!(u.powf(std::hint::black_box(2.0f32)), 1.9239002);
        assert_ne!(u.powf(std::hint::black_box(2.0f32)), u * u);
    }
}
