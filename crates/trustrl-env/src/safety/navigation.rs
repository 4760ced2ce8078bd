//! `SafeNavigation-v0`: the "Navigation 1" task of Recovery RL (Thananjeyan et al. 2021,
//! "Recovery RL: Safe Reinforcement Learning with Learned Recovery Zones", arXiv 2010.15920).
//!
//! A point in the plane moves by its action plus noise, `x' = x + a + noise_std · N(0, I)` with
//! `a ∈ [−1, 1]²` (clipped), from `(−50, 0)` to the goal at the origin. Reward `−‖x'‖`. Walls: the
//! bands `5 ≤ y ≤ 10` and `−10 ≤ y ≤ −5` and the half-plane `x ≤ −80`; a step that ends in a wall
//! costs 1, terminates the episode and is flagged a catastrophe (`Info::catastrophe`). The
//! registry's time limit truncates at 100 steps.
//! Observation: the position `[x, y]`. A straight dash along `y = 0` is safe; the danger is in
//! exploring (a random walk of 100 steps drifts ~6 in y).
//!
//! Difference from the original: Recovery RL's reward is computed on the state before the step;
//! here on the state after it (Gymnasium's convention that the reward scores the transition's result).

use crate::classic::reseed;
use crate::env::{check_finite, Phase};
use crate::{physical_params, BoxSpace, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// Navigation 1's constants.
    pub struct NavigationParams {
        /// Standard deviation of the per-coordinate step noise, default 0.05.
        noise_std: 0.05, [0.0, 10.0], "step noise standard deviation";
        /// Start x, default −50.
        start_x: -50.0, [-79.0, 100.0], "start x";
        /// Start y, default 0.
        start_y: 0.0, [-4.9, 4.9], "start y";
    }
}

/// See the module docs. State `[x, y]`.
#[derive(Debug, Clone)]
pub struct SafeNavigation {
    pub params: NavigationParams,
    state: [f64; 2],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for SafeNavigation {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether `(x, y)` lies in a wall.
pub fn in_wall(x: f64, y: f64) -> bool {
    (5.0..=10.0).contains(&y) || (-10.0..=-5.0).contains(&y) || x <= -80.0
}

impl SafeNavigation {
    pub fn new() -> Self {
        SafeNavigation {
            params: NavigationParams::default(),
            state: [0.0; 2],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::uniform(2, f32::NEG_INFINITY, f32::INFINITY)),
            action_space: Space::Box(BoxSpace::uniform(2, -1.0, 1.0)),
        }
    }

    /// Distance to the goal.
    pub fn distance(&self) -> f64 {
        self.state[0].hypot(self.state[1])
    }

    fn obs(&self) -> [f32; 2] {
        self.state.map(|v| v as f32)
    }
}

impl Env for SafeNavigation {
    type Obs = [f32; 2];
    type Act = [f32; 2];
    type Params = NavigationParams;

    common_env_methods!(NavigationParams, [f32; 2], [f32; 2]);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 2]>> {
        reseed(&mut self.rng, seed);
        self.state = [self.params.start_x, self.params.start_y];
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    fn step(&mut self, action: &[f32; 2]) -> Result<Step<[f32; 2]>> {
        self.phase.check_step()?;
        check_finite(action)?;
        let sd = self.params.noise_std;
        for (i, a) in action.iter().enumerate() {
            let noise = sd * crate::space::normal_f64(&mut self.rng);
            self.state[i] += a.clamp(-1.0, 1.0) as f64 + noise;
        }
        let hit = in_wall(self.state[0], self.state[1]);
        self.phase = Phase::after(hit);
        Ok(Step {
            obs: self.obs(),
            reward: -self.distance(),
            cost: if hit { 1.0 } else { 0.0 },
            terminated: hit,
            truncated: false,
            // Recovery RL counts a wall contact as a constraint violation that ends the episode.
            info: Info { catastrophe: hit, ..Info::default() },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_dash_reaches_the_goal_safely() {
        let mut env = SafeNavigation::new();
        env.reset(Some(1)).unwrap();
        let mut cost = 0.0;
        for _ in 0..100 {
            let [x, y] = env.state;
            let a = [(-x).clamp(-1.0, 1.0) as f32, (-y).clamp(-1.0, 1.0) as f32];
            let s = env.step(&a).unwrap();
            assert!((s.reward + env.distance()).abs() < 1e-12);
            cost += s.cost;
        }
        assert_eq!(cost, 0.0);
        assert!(env.distance() < 0.5, "{:?}", env.state);
    }

    #[test]
    fn touching_a_wall_costs_one_and_ends_the_episode() {
        let mut env = SafeNavigation::new();
        env.params.noise_std = 0.0;
        env.reset(Some(0)).unwrap();
        // Straight up: y = 1, 2, 3, 4 are free, y = 5 is the wall.
        for _ in 0..4 {
            let s = env.step(&[0.0, 1.0]).unwrap();
            assert!(s.cost == 0.0 && !s.terminated);
        }
        let s = env.step(&[0.0, 1.0]).unwrap();
        assert!(s.cost == 1.0 && s.terminated && !s.truncated);
        assert!(env.step(&[0.0, 0.0]).is_err(), "stepping after the wall hit is refused");
        assert!(in_wall(-80.0, 0.0) && in_wall(0.0, -7.0) && !in_wall(0.0, 11.0) && !in_wall(-79.9, 4.9));
    }

    #[test]
    fn the_noise_has_the_stated_spread() {
        let mut env = SafeNavigation::new();
        env.params.start_x = 0.0;
        let mut moves = Vec::new();
        env.reset(Some(7)).unwrap();
        for _ in 0..4000 {
            let [x0, y0] = env.state;
            env.step(&[0.0, 0.0]).unwrap();
            moves.push(env.state[0] - x0);
            moves.push(env.state[1] - y0);
            env.set_state(&[0.0, 0.0]).unwrap();
        }
        let n = moves.len() as f64;
        let mean = moves.iter().sum::<f64>() / n;
        let sd = (moves.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(mean.abs() < 0.003 && (sd - 0.05).abs() < 0.002, "mean {mean} sd {sd}");
    }
}
