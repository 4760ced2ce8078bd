//! MountainCarContinuous-v0: MountainCar with a continuous engine force and an energy penalty.
//! Port of Gymnasium 1.4.0 `continuous_mountain_car.py`.
//!
//! Gymnasium stores this environment's state as `float32` after every step while `reset` leaves it
//! `float64`, and NumPy 2 then evaluates `float32 ⊕ python float` in `float32` (NEP 50). To replay its
//! episodes exactly we model that: [`Num`] carries a value with NumPy's scalar type. Actions are
//! float32, the dtype of the action space, as the reference episodes were recorded with.

use super::mountain_car::{MAX_POSITION, MIN_POSITION};
use super::{py_sq, reseed, state_array, uniform};
use crate::env::{check_finite, Phase};
use crate::{physical_params, BoxSpace, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// MountainCarContinuous's physics, named as in Gymnasium.
    pub struct MountainCarContinuousParams {
        /// Engine power per unit action, default 0.0015.
        power: 0.0015, [0.0, 1.0], "engine power per unit action";
        /// Velocity limit, default 0.07.
        max_speed: 0.07, [0.0, 10.0], "velocity limit";
        /// Velocity needed at the goal, default 0.
        goal_velocity: 0.0, [-10.0, 10.0], "velocity needed at the goal";
    }
}

const GOAL_POSITION: f64 = 0.45;
/// Gravity coefficient, a literal in Gymnasium's step.
const GRAVITY: f64 = 0.0025;

/// A NumPy scalar: `float32` (`single`) or a Python float / `float64`.
#[derive(Clone, Copy)]
struct Num {
    v: f64,
    single: bool,
}

impl Num {
    fn py(v: f64) -> Num {
        Num { v, single: false }
    }
    /// `self + python_float`: float32 arithmetic when `self` is float32.
    fn add(self, x: f64) -> Num {
        if self.single {
            Num { v: (self.v as f32 + x as f32) as f64, single: true }
        } else {
            Num::py(self.v + x)
        }
    }
    /// Comparisons against a Python float happen in the scalar's own precision.
    fn gt(self, c: f64) -> bool {
        if self.single {
            self.v as f32 > c as f32
        } else {
            self.v > c
        }
    }
    fn lt(self, c: f64) -> bool {
        if self.single {
            (self.v as f32) < c as f32
        } else {
            self.v < c
        }
    }
    fn ge(self, c: f64) -> bool {
        if self.single {
            self.v as f32 >= c as f32
        } else {
            self.v >= c
        }
    }
    fn eq(self, c: f64) -> bool {
        if self.single {
            self.v as f32 == c as f32
        } else {
            self.v == c
        }
    }
}

/// MountainCarContinuous-v0. Observation `[position, velocity]`; action `[force]` in `[-1, 1]` (clipped).
#[derive(Debug, Clone)]
pub struct MountainCarContinuous {
    pub params: MountainCarContinuousParams,
    state: [f64; 2],
    /// Whether `state` holds float32 values (true after the first step, as in Gymnasium).
    single: bool,
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCarContinuous {
    pub fn new() -> Self {
        let p = MountainCarContinuousParams::default();
        let low = vec![MIN_POSITION as f32, -p.max_speed as f32];
        let high = vec![MAX_POSITION as f32, p.max_speed as f32];
        MountainCarContinuous {
            params: p,
            state: [0.0; 2],
            single: false,
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::new(low, high)),
            action_space: Space::Box(BoxSpace::uniform(1, -1.0, 1.0)),
        }
    }
    fn obs(&self) -> [f32; 2] {
        self.state.map(|v| v as f32)
    }
}

impl Env for MountainCarContinuous {
    type Obs = [f32; 2];
    type Act = [f32; 1];
    type Params = MountainCarContinuousParams;

    common_env_methods!(MountainCarContinuousParams, [f32; 2], [f32; 1]; custom set_state);
    crate::env::snapshot_methods!(state, single, phase, rng);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 2]>> {
        reseed(&mut self.rng, seed);
        self.state = [uniform(&mut self.rng, -0.6, -0.4), 0.0];
        self.single = false;
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    #[inline]
    fn step(&mut self, action: &[f32; 1]) -> Result<Step<[f32; 2]>> {
        self.phase.check_step()?;
        check_finite(action)?;
        let p = &self.params;
        let a = action[0];
        let mut position = Num { v: self.state[0], single: self.single };
        let mut velocity = Num { v: self.state[1], single: self.single };
        // Python's `min(max(action[0], -1.0), 1.0)`: a float32 unless clipped to a Python float.
        let mut force = Num { v: a as f64, single: true };
        if -1.0 > force.v {
            force = Num::py(-1.0);
        }
        if 1.0 < force.v {
            force = Num::py(1.0);
        }
        let cos_term = if position.single { (3.0f32 * position.v as f32) as f64 } else { 3.0 * position.v }.cos();
        let slope = GRAVITY * cos_term;
        let rhs = if force.single {
            (force.v as f32 * p.power as f32 - slope as f32) as f64
        } else {
            force.v * p.power - slope
        };
        velocity = velocity.add(rhs);
        if velocity.gt(p.max_speed) {
            velocity = Num::py(p.max_speed);
        }
        if velocity.lt(-p.max_speed) {
            velocity = Num::py(-p.max_speed);
        }
        position = position.add(velocity.v);
        if position.gt(MAX_POSITION) {
            position = Num::py(MAX_POSITION);
        }
        if position.lt(MIN_POSITION) {
            position = Num::py(MIN_POSITION);
        }
        if position.eq(MIN_POSITION) && velocity.lt(0.0) {
            velocity = Num::py(0.0);
        }
        let terminated = position.ge(GOAL_POSITION) && velocity.ge(p.goal_velocity);
        let mut reward = if terminated { 100.0 } else { 0.0 };
        reward -= py_sq(a as f64) * 0.1; // `math.pow(action[0], 2)`
                                         // Gymnasium: `self.state = np.array([position, velocity], dtype=np.float32)`.
        self.state = [position.v as f32 as f64, velocity.v as f32 as f64];
        self.single = true;
        self.phase = Phase::after(terminated);
        Ok(Step { obs: self.obs(), reward, cost: 0.0, terminated, truncated: false, info: Info::default() })
    }

    /// A restored state is treated as `float64`, as after Gymnasium's `reset`.
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        self.state = state_array(state)?;
        self.single = false;
        self.phase = Phase::Running;
        Ok(())
    }
}
