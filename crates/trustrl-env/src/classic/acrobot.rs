//! Acrobot-v1: swing the tip of a two-link pendulum above a line, actuating only the middle joint
//! (Sutton 1996; dynamics from Sutton & Barto, "book" variant). Port of Gymnasium 1.4.0 `acrobot.py`,
//! including its fixed-step RK4 integrator over one `dt`.

use super::{py_sq, reseed, uniform};
use crate::env::{check_discrete, Phase};
use crate::{physical_params, BoxSpace, Discrete, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;
use std::f64::consts::PI;

physical_params! {
    /// Acrobot's physics, named after Gymnasium's class attributes (lower-cased).
    pub struct AcrobotParams {
        /// Integration step, default 0.2 s.
        dt: 0.2, [1e-6, 10.0], "integration step [s]";
        /// Length of link 1, default 1 m.
        link_length_1: 1.0, [1e-6, 1e3], "length of link 1 [m]";
        /// Mass of link 1, default 1 kg.
        link_mass_1: 1.0, [1e-6, 1e6], "mass of link 1 [kg]";
        /// Mass of link 2, default 1 kg.
        link_mass_2: 1.0, [1e-6, 1e6], "mass of link 2 [kg]";
        /// Position of link 1's centre of mass, default 0.5 m.
        link_com_pos_1: 0.5, [0.0, 1e3], "centre of mass of link 1 [m]";
        /// Position of link 2's centre of mass, default 0.5 m.
        link_com_pos_2: 0.5, [0.0, 1e3], "centre of mass of link 2 [m]";
        /// Moment of inertia of each link, default 1 kg·m².
        link_moi: 1.0, [1e-6, 1e6], "moment of inertia of both links [kg m^2]";
        /// Gravitational acceleration, default 9.8 m/s².
        gravity: 9.8, [0.0, 1000.0], "gravitational acceleration [m/s^2]";
        /// Uniform torque noise amplitude, default 0 (off).
        torque_noise_max: 0.0, [0.0, 10.0], "uniform torque noise amplitude [N m]";
    }
}

const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];

/// Acrobot-v1. Observation `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`; actions apply torque −1, 0, +1.
#[derive(Debug, Clone)]
pub struct Acrobot {
    pub params: AcrobotParams,
    state: [f64; 4],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

/// Gymnasium's `wrap`: shift by the range until inside.
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// Python's `min(max(x, m), M)`.
fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let y = if m > x { m } else { x };
    if big_m < y {
        big_m
    } else {
        y
    }
}

impl Acrobot {
    pub fn new() -> Self {
        let high = [1.0, 1.0, 1.0, 1.0, MAX_VEL_1 as f32, MAX_VEL_2 as f32];
        Acrobot {
            params: AcrobotParams::default(),
            state: [0.0; 4],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::new(high.map(|v| -v).to_vec(), high.to_vec())),
            action_space: Space::Discrete(Discrete::new(3)),
        }
    }

    fn obs(&self) -> [f32; 6] {
        let s = &self.state;
        [s[0].cos(), s[0].sin(), s[1].cos(), s[1].sin(), s[2], s[3]].map(|v| v as f32)
    }

    /// Time derivative of `[θ1, θ2, θ̇1, θ̇2]` under torque `a` (Gymnasium's `_dsdt`, "book" dynamics).
    fn dsdt(&self, s: &[f64; 4], a: f64) -> [f64; 4] {
        let p = &self.params;
        let (m1, m2, l1, lc1, lc2) =
            (p.link_mass_1, p.link_mass_2, p.link_length_1, p.link_com_pos_1, p.link_com_pos_2);
        let (i1, i2, g) = (p.link_moi, p.link_moi, p.gravity);
        let [theta1, theta2, dtheta1, dtheta2] = *s;
        let d1 = m1 * py_sq(lc1) + m2 * (py_sq(l1) + py_sq(lc2) + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
        let d2 = m2 * (py_sq(lc2) + l1 * lc2 * theta2.cos()) + i2;
        let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
        let phi1 = -m2 * l1 * lc2 * py_sq(dtheta2) * theta2.sin()
            - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
            + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
            + phi2;
        let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * py_sq(dtheta1) * theta2.sin() - phi2)
            / (m2 * py_sq(lc2) + i2 - py_sq(d2) / d1);
        let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
        [dtheta1, dtheta2, ddtheta1, ddtheta2]
    }

    /// One RK4 step over `[0, dt]`, elementwise in NumPy's order.
    fn rk4(&self, y0: &[f64; 4], a: f64) -> [f64; 4] {
        let dt = self.params.dt - 0.0;
        let dt2 = dt / 2.0;
        let add = |y: &[f64; 4], h: f64, k: &[f64; 4]| std::array::from_fn::<f64, 4, _>(|i| y[i] + h * k[i]);
        let k1 = self.dsdt(y0, a);
        let k2 = self.dsdt(&add(y0, dt2, &k1), a);
        let k3 = self.dsdt(&add(y0, dt2, &k2), a);
        let k4 = self.dsdt(&add(y0, dt, &k3), a);
        let h = dt / 6.0;
        std::array::from_fn(|i| y0[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }
}

impl Env for Acrobot {
    type Obs = [f32; 6];
    type Act = usize;
    type Params = AcrobotParams;

    common_env_methods!(AcrobotParams, [f32; 6], usize);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 6]>> {
        reseed(&mut self.rng, seed);
        // Gymnasium samples in float64 and casts the state to float32.
        for v in &mut self.state {
            *v = uniform(&mut self.rng, -0.1, 0.1) as f32 as f64;
        }
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    #[inline]
    fn step(&mut self, action: &usize) -> Result<Step<[f32; 6]>> {
        self.phase.check_step()?;
        check_discrete(*action, 3)?;
        let mut torque = AVAIL_TORQUE[*action];
        let noise = self.params.torque_noise_max;
        if noise > 0.0 {
            torque += uniform(&mut self.rng, -noise, noise);
        }
        let mut ns = self.rk4(&self.state, torque);
        ns[0] = wrap(ns[0], -PI, PI);
        ns[1] = wrap(ns[1], -PI, PI);
        ns[2] = bound(ns[2], -MAX_VEL_1, MAX_VEL_1);
        ns[3] = bound(ns[3], -MAX_VEL_2, MAX_VEL_2);
        self.state = ns;
        let terminated = -ns[0].cos() - (ns[1] + ns[0]).cos() > 1.0;
        self.phase = Phase::after(terminated);
        let reward = if terminated { 0.0 } else { -1.0 };
        Ok(Step { obs: self.obs(), reward, cost: 0.0, terminated, truncated: false, info: Info::default() })
    }
}
