//! Generalized advantage estimation (Schulman et al. 2016), time-major `[t][env]` buffers.

/// Computes advantages and returns in place.
///
/// `values[t][i]` are V(s_t); `last_values[i]` is V of the observation after the last step.
/// `dones[t][i]` marks a step that ended an episode (terminated **or** truncated): nothing is carried
/// across it. Truncation is bootstrapped by the caller, who adds `γ·V(final_obs)` to that step's
/// reward (as Stable-Baselines3 does); termination is not, so its value is 0.
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = last_values.len();
    let steps = rewards.len() / n;
    let mut last_gae = vec![0.0f32; n];
    for t in (0..steps).rev() {
        for i in 0..n {
            let k = t * n + i;
            let next_value = if t + 1 == steps { last_values[i] } else { values[k + n] };
            let not_done = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * next_value * not_done - values[k];
            last_gae[i] = delta + gamma * lambda * not_done * last_gae[i];
            advantages[k] = last_gae[i];
            returns[k] = advantages[k] + values[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn termination_cuts_the_bootstrap_and_truncation_keeps_it() {
        // One env, three steps; the episode ends at t = 1.
        let values = [1.0, 2.0, 3.0];
        let (gamma, lambda) = (0.9, 1.0);
        let (mut adv, mut ret) = ([0.0; 3], [0.0; 3]);
        // Terminated at t = 1: step 1's target is its reward alone.
        gae(&[1.0, 1.0, 1.0], &values, &[false, true, false], &[4.0], gamma, lambda, &mut adv, &mut ret);
        assert!((ret[1] - 1.0).abs() < 1e-6, "{ret:?}");
        assert!((ret[2] - (1.0 + 0.9 * 4.0)).abs() < 1e-6);
        assert!((ret[0] - (1.0 + 0.9 * 1.0)).abs() < 1e-6, "t=0 sees step 1's return through λ=1");
        // Truncated at t = 1 with V(final_obs) = 5: the caller folds γ·5 into the reward.
        let r_trunc = [1.0, 1.0 + 0.9 * 5.0, 1.0];
        gae(&r_trunc, &values, &[false, true, false], &[4.0], gamma, lambda, &mut adv, &mut ret);
        assert!((ret[1] - (1.0 + 4.5)).abs() < 1e-6, "bootstrapped from the final observation: {ret:?}");
        // No episode end: plain discounted bootstrap.
        gae(&[1.0, 1.0, 1.0], &values, &[false, false, false], &[4.0], gamma, 0.0, &mut adv, &mut ret);
        assert!((adv[0] - (1.0 + 0.9 * 2.0 - 1.0)).abs() < 1e-6);
    }
}
