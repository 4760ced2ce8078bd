//! MountainCar-v0: drive an under-powered car up a hill (Moore 1990).
//! Port of Gymnasium 1.4.0 `mountain_car.py`.

use super::{reseed, uniform};
use crate::env::{check_discrete, Phase};
use crate::{physical_params, BoxSpace, Discrete, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// MountainCar's physics, named as in Gymnasium.
    pub struct MountainCarParams {
        /// Engine force per unit action, default 0.001.
        force: 0.001, [0.0, 1.0], "engine force per unit action";
        /// Gravity coefficient of the slope term, default 0.0025.
        gravity: 0.0025, [0.0, 1.0], "gravity coefficient";
        /// Velocity limit, default 0.07.
        max_speed: 0.07, [0.0, 10.0], "velocity limit";
        /// Velocity needed at the goal, default 0.
        goal_velocity: 0.0, [-10.0, 10.0], "velocity needed at the goal";
    }
}

pub(crate) const MIN_POSITION: f64 = -1.2;
pub(crate) const MAX_POSITION: f64 = 0.6;
const GOAL_POSITION: f64 = 0.5;

/// MountainCar-v0. Observation `[position, velocity]`; actions 0 (left), 1 (none), 2 (right).
#[derive(Debug, Clone)]
pub struct MountainCar {
    pub params: MountainCarParams,
    state: [f64; 2],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCar {
    pub fn new() -> Self {
        let p = MountainCarParams::default();
        let low = vec![MIN_POSITION as f32, -p.max_speed as f32];
        let high = vec![MAX_POSITION as f32, p.max_speed as f32];
        MountainCar {
            params: p,
            state: [0.0; 2],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::new(low, high)),
            action_space: Space::Discrete(Discrete::new(3)),
        }
    }
    fn obs(&self) -> [f32; 2] {
        self.state.map(|v| v as f32)
    }
}

impl Env for MountainCar {
    type Obs = [f32; 2];
    type Act = usize;
    type Params = MountainCarParams;

    common_env_methods!(MountainCarParams, [f32; 2], usize);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 2]>> {
        reseed(&mut self.rng, seed);
        self.state = [uniform(&mut self.rng, -0.6, -0.4), 0.0];
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    #[inline]
    fn step(&mut self, action: &usize) -> Result<Step<[f32; 2]>> {
        self.phase.check_step()?;
        check_discrete(*action, 3)?;
        let p = &self.params;
        let [mut position, mut velocity] = self.state;
        velocity += (*action as f64 - 1.0) * p.force + (3.0 * position).cos() * (-p.gravity);
        velocity = velocity.clamp(-p.max_speed, p.max_speed);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= p.goal_velocity;
        self.state = [position, velocity];
        self.phase = Phase::after(terminated);
        Ok(Step { obs: self.obs(), reward: -1.0, cost: 0.0, terminated, truncated: false, info: Info::default() })
    }
}
