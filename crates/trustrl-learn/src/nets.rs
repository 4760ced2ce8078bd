//! Network builders shared by the learners: the two MLP families of Stable-Baselines3.

use crate::LearnError;
use rand::Rng;
use trustrl_nn::{Activation, Mlp};

/// `input → hidden… → output` with tanh hidden layers and orthogonal initialization (gain √2 on
/// hidden layers, `last_gain` on the output: 0.01 for a policy, 1 for a value), SB3's on-policy nets.
pub fn tanh_orthogonal<R: Rng + ?Sized>(
    input: usize,
    hidden: &[usize],
    output: usize,
    last_gain: f64,
    rng: &mut R,
) -> Result<Mlp<f32>, LearnError> {
    let sizes = [&[input], hidden, &[output]].concat();
    let mut acts = vec![Activation::Tanh; sizes.len() - 2];
    acts.push(Activation::Identity);
    let mut net = Mlp::new(&sizes, &acts)?;
    let mut gains = vec![std::f64::consts::SQRT_2; sizes.len() - 2];
    gains.push(last_gain);
    net.init_orthogonal(&gains, rng);
    Ok(net)
}

/// The larger of two gradient norms, NaN winning (a non-finite gradient must reach the divergence
/// guard, where `f64::max` would drop it).
pub fn worst_norm(so_far: f64, norm: f64) -> f64 {
    if norm.is_nan() || norm > so_far {
        norm
    } else {
        so_far
    }
}

/// `input → hidden… → output` with ReLU hidden layers and PyTorch's default initialization (SB3's
/// DQN and off-policy actor-critic nets).
pub fn relu_default<R: Rng + ?Sized>(
    input: usize,
    hidden: &[usize],
    output: usize,
    rng: &mut R,
) -> Result<Mlp<f32>, LearnError> {
    let sizes = [&[input], hidden, &[output]].concat();
    let mut acts = vec![Activation::Relu; sizes.len() - 2];
    acts.push(Activation::Identity);
    let mut net = Mlp::new(&sizes, &acts)?;
    net.init_default(rng);
    Ok(net)
}

/// Most threads a learner's `threads` setting takes.
pub const MAX_THREADS: u64 = 64;

/// The team an update is split over for a learner's `threads` setting (none for 1: everything on
/// the calling thread). Results do not depend on the choice ([`trustrl_nn::Team`]).
pub fn team(threads: usize) -> Result<Option<std::sync::Arc<trustrl_nn::Team>>, LearnError> {
    if threads <= 1 {
        return Ok(None);
    }
    trustrl_nn::Team::new(threads).map(Some).map_err(|e| LearnError::Io(format!("cannot start update threads: {e}")))
}
