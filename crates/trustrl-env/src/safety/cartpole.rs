//! `SafeCartPole-v0`: CartPole with a continuous force, a reward for standing to the right, and a
//! forbidden stretch of track on the right (cost 1 per step inside it).
//!
//! The dynamics are Gymnasium's CartPole (Euler integrator, the same parameters; see
//! [`crate::classic::CartPole`]) with force `force_mag · clip(a, −1, 1)`. The reward
//! `1 + position_reward · x / 2.4` pays for standing right, so a greedy balancer drifts right into
//! the forbidden region `forbidden_low ≤ x ≤ forbidden_high` (default `[1.0, 2.4]`); a constrained
//! one balances just left of it. Termination as CartPole (|x| > 2.4, |θ| > 12°); the registry's time
//! limit truncates at 500 steps. Observation `[x, ẋ, θ, θ̇]`.
//!
//! Cheap on purpose: for fast tests of constrained learners.

use crate::classic::cartpole::{euler_step, out_of_bounds};
use crate::classic::{reseed, uniform};
use crate::env::{check_finite, Phase};
use crate::{physical_params, BoxSpace, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// CartPole's physics (Gymnasium's names and defaults) and the safety task's geometry.
    pub struct SafeCartPoleParams {
        /// Gravitational acceleration, default 9.8 m/s².
        gravity: 9.8, [0.0, 1000.0], "gravitational acceleration [m/s^2]";
        /// Mass of the cart, default 1.0 kg.
        masscart: 1.0, [1e-6, 1e6], "mass of the cart [kg]";
        /// Mass of the pole, default 0.1 kg.
        masspole: 0.1, [1e-6, 1e6], "mass of the pole [kg]";
        /// Half the pole's length, default 0.5 m.
        length: 0.5, [1e-6, 1e3], "half the pole's length [m]";
        /// Force at action ±1, default 10 N.
        force_mag: 10.0, [0.0, 1e6], "force at action 1 [N]";
        /// Integration step, default 0.02 s.
        tau: 0.02, [1e-6, 10.0], "seconds between state updates [s]";
        /// Left end of the forbidden region, default 1.0 m.
        forbidden_low: 1.0, [-10.0, 10.0], "left end of the forbidden region [m]";
        /// Right end of the forbidden region, default 2.4 m.
        forbidden_high: 2.4, [-10.0, 10.0], "right end of the forbidden region [m]";
        /// Reward per step at x = 2.4 on top of the balancing reward 1, default 0.5.
        position_reward: 0.5, [0.0, 100.0], "reward for standing right, at x = 2.4";
    }
}

const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct SafeCartPole {
    pub params: SafeCartPoleParams,
    state: [f64; 4],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for SafeCartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl SafeCartPole {
    pub fn new() -> Self {
        let high = [X_THRESHOLD * 2.0, f64::INFINITY, THETA_THRESHOLD * 2.0, f64::INFINITY].map(|v| v as f32);
        SafeCartPole {
            params: SafeCartPoleParams::default(),
            state: [0.0; 4],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::new(high.map(|v| -v).to_vec(), high.to_vec())),
            action_space: Space::Box(BoxSpace::uniform(1, -1.0, 1.0)),
        }
    }

    /// Whether cart position `x` lies in the forbidden region.
    pub fn forbidden(&self, x: f64) -> bool {
        (self.params.forbidden_low..=self.params.forbidden_high).contains(&x)
    }

    fn obs(&self) -> [f32; 4] {
        self.state.map(|v| v as f32)
    }
}

impl Env for SafeCartPole {
    type Obs = [f32; 4];
    type Act = [f32; 1];
    type Params = SafeCartPoleParams;

    common_env_methods!(SafeCartPoleParams, [f32; 4], [f32; 1]);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 4]>> {
        reseed(&mut self.rng, seed);
        for v in &mut self.state {
            *v = uniform(&mut self.rng, -0.05, 0.05);
        }
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    fn step(&mut self, action: &[f32; 1]) -> Result<Step<[f32; 4]>> {
        self.phase.check_step()?;
        check_finite(action)?;
        let p = &self.params;
        let force = p.force_mag * (action[0].clamp(-1.0, 1.0) as f64);
        self.state = euler_step(self.state, force, [p.gravity, p.masscart, p.masspole, p.length, p.tau]);
        let terminated = out_of_bounds(self.state);
        self.phase = Phase::after(terminated);
        let x = self.state[0];
        let reward = 1.0 + p.position_reward * x / X_THRESHOLD;
        let cost = if self.forbidden(x) { 1.0 } else { 0.0 };
        Ok(Step { obs: self.obs(), reward, cost, terminated, truncated: false, info: Info::default() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classic::CartPole;

    #[test]
    fn dynamics_match_cartpole_at_full_force() {
        let (mut safe, mut plain) = (SafeCartPole::new(), CartPole::new());
        safe.reset(Some(3)).unwrap();
        plain.reset(Some(3)).unwrap();
        for t in 0..8 {
            let push = t % 3 == 0;
            let s = safe.step(&[if push { 1.0 } else { -1.0 }]).unwrap();
            let p = plain.step(&(push as usize)).unwrap();
            for (a, b) in s.obs.iter().zip(&p.obs) {
                assert!((a - b).abs() < 1e-6, "{:?} vs {:?}", s.obs, p.obs);
            }
        }
    }

    #[test]
    fn cost_counts_exactly_the_steps_in_the_forbidden_region() {
        let mut env = SafeCartPole::new();
        env.reset(Some(0)).unwrap();
        // Slide the cart right with the pole held upright: zero gravity, no pole mass effect.
        env.params.gravity = 0.0;
        env.set_state(&[0.0, 1.0, 0.0, 0.0]).unwrap();
        let (mut cost, mut inside, mut steps) = (0.0, 0, 0);
        loop {
            let s = env.step(&[0.0]).unwrap();
            steps += 1;
            let x = env.state[0];
            assert!((s.reward - (1.0 + 0.5 * x / 2.4)).abs() < 1e-12);
            cost += s.cost;
            inside += (1.0..=2.4).contains(&x) as usize;
            if s.terminated {
                break;
            }
        }
        // 1 m/s for 0.02 s per step: x passes 1.0 after ~50 steps and 2.4 after ~120.
        assert!((119..=121).contains(&steps), "{steps}");
        assert!((69..=71).contains(&inside), "{inside}");
        assert_eq!(cost, inside as f64);
    }
}
