//! Lagrange multipliers for constrained RL (a CMDP: maximise return subject to expected episode
//! cost ≤ a limit), as components that any learner composes: it asks the multiplier for λ after
//! feeding it the measured episode cost, and uses λ in its loss (PPO-Lag's `(A_r − λA_c)/(1 + λ)`,
//! RCPO's `r − λc`, SAC-Lag's `λ·Q_c`).
//!
//! - [`Lagrange`]: projected gradient ascent on λ for the loss `−λ·(J_c − d)` (Tessler et al. 2019,
//!   "Reward Constrained Policy Optimization"), with plain SGD or Adam; [`LagrangeConfig::omnisafe`]
//!   gives OmniSafe's PPO-Lag defaults (Adam, lr 0.035, λ₀ = 0.001, d = 25).
//! - [`PidLagrangian`]: the PID controller on the constraint violation of Stooke, Achiam & Abbeel
//!   2020, "Responsive Safety in Reinforcement Learning by PID Lagrangian Methods":
//!   `I ← max(0, I + K_i·Δ)`, `P = EMA(Δ)`, `D = max(0, EMA(J_c) − EMA(J_c) delayed)`,
//!   `λ = clip(K_p·P + I + K_d·D, 0, λ_max)`, with `Δ = J_c − d`.
//!
//! Both refuse a non-finite cost with an error instead of silently poisoning λ (OmniSafe PR #385).

use crate::config::{Keys, MAX_PER_UNIT, NON_NEGATIVE, POSITIVE, SMOOTHING};
use crate::LearnError;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// How [`Lagrange`] steps λ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LambdaOptimizer {
    /// `λ ← λ + lr·(J_c − d)`.
    Sgd,
    /// Adam on the loss `−λ·(J_c − d)` (β = 0.9, 0.999, ε = 1e-8), as OmniSafe.
    #[default]
    Adam,
}

/// Settings of a [`Lagrange`] multiplier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LagrangeConfig {
    /// The limit d on the expected episode cost, in [0, 1e6]; default 25.
    pub cost_limit: f64,
    /// λ at the start, in [0, 1e6]; default 0.001.
    pub lambda_init: f64,
    /// Step size, in (0, 1e6]; default 0.035.
    pub lr: f64,
    /// Optimizer; default adam.
    pub optimizer: LambdaOptimizer,
    /// Upper clamp of λ, in [0, 1e6]; default none.
    pub lambda_max: Option<f64>,
}

impl Default for LagrangeConfig {
    fn default() -> Self {
        Self::omnisafe()
    }
}

impl LagrangeConfig {
    /// OmniSafe's PPO-Lag defaults: Adam, lr 0.035, λ₀ 0.001, cost limit 25.
    pub fn omnisafe() -> Self {
        LagrangeConfig {
            cost_limit: 25.0,
            lambda_init: 0.001,
            lr: 0.035,
            optimizer: LambdaOptimizer::Adam,
            lambda_max: None,
        }
    }
    /// Checks every setting; errors name the key (`lagrange.lr`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("lagrange");
        k.float("cost_limit", self.cost_limit, NON_NEGATIVE)?;
        k.float("lambda_init", self.lambda_init, NON_NEGATIVE)?;
        k.float("lr", self.lr, POSITIVE)?;
        k.opt_float("lambda_max", self.lambda_max, NON_NEGATIVE)
    }
}

fn finite_cost(cost: f64) -> Result<f64, LearnError> {
    if cost.is_finite() {
        Ok(cost)
    } else {
        Err(LearnError::Config(format!("Lagrange multiplier fed a non-finite episode cost ({cost})")))
    }
}

/// A Lagrange multiplier learned by projected gradient ascent; see the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lagrange {
    pub cfg: LagrangeConfig,
    lambda: f64,
    m: f64,
    v: f64,
    t: u64,
}

impl Lagrange {
    pub fn new(cfg: LagrangeConfig) -> Result<Self, LearnError> {
        cfg.validate()?;
        Ok(Lagrange { lambda: cfg.lambda_init, cfg, m: 0.0, v: 0.0, t: 0 })
    }
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// One ascent step from the mean episode cost `j_c`; returns the new λ (never below 0).
    pub fn update(&mut self, j_c: f64) -> Result<f64, LearnError> {
        let violation = finite_cost(j_c)? - self.cfg.cost_limit;
        let step = match self.cfg.optimizer {
            LambdaOptimizer::Sgd => self.cfg.lr * violation,
            LambdaOptimizer::Adam => {
                // Adam descends the loss −λ·violation, whose gradient is −violation.
                let g = -violation;
                self.t += 1;
                self.m = 0.9 * self.m + 0.1 * g;
                self.v = 0.999 * self.v + 0.001 * g * g;
                let m_hat = self.m / (1.0 - 0.9f64.powi(self.t as i32));
                let v_hat = self.v / (1.0 - 0.999f64.powi(self.t as i32));
                -self.cfg.lr * m_hat / (v_hat.sqrt() + 1e-8)
            }
        };
        self.lambda = (self.lambda + step).max(0.0);
        if let Some(max) = self.cfg.lambda_max {
            self.lambda = self.lambda.min(max);
        }
        Ok(self.lambda)
    }
}

/// Settings of a [`PidLagrangian`] (Stooke et al. 2020's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidConfig {
    /// The cost limit d, in [0, 1e6]; default 25.
    pub cost_limit: f64,
    /// Proportional gain, in [0, 1e6]; default 0.1.
    pub kp: f64,
    /// Integral gain, in [0, 1e6]; default 0.01.
    pub ki: f64,
    /// Derivative gain, in [0, 1e6]; default 0.01.
    pub kd: f64,
    /// Updates between the cost and the delayed cost of the derivative term, in [1, 10,000];
    /// default 10.
    pub d_delay: usize,
    /// EMA coefficient of the proportional term's violation (the weight on the previous value:
    /// `P ← α·P + (1 − α)·Δ`), in [0, 1); default 0.95. At 0.95 the P term lags ~20 updates, a large share of a
    /// run with few multiplier updates (SafetyPointGoal's 250 use 0.8).
    pub delta_p_ema_alpha: f64,
    /// EMA coefficient of the derivative term's cost, in [0, 1); default 0.95.
    pub delta_d_ema_alpha: f64,
    /// Upper clamp of λ, in [0, 1e6]; default 100.
    pub lambda_max: f64,
}

impl PidConfig {
    /// Checks every setting; errors name the key (`pid.kp`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("pid");
        k.float("cost_limit", self.cost_limit, NON_NEGATIVE)?;
        k.float("kp", self.kp, NON_NEGATIVE)?;
        k.float("ki", self.ki, NON_NEGATIVE)?;
        k.float("kd", self.kd, NON_NEGATIVE)?;
        k.int("d_delay", self.d_delay as u64, 1..=MAX_PER_UNIT)?;
        k.float("delta_p_ema_alpha", self.delta_p_ema_alpha, SMOOTHING)?;
        k.float("delta_d_ema_alpha", self.delta_d_ema_alpha, SMOOTHING)?;
        k.float("lambda_max", self.lambda_max, NON_NEGATIVE)
    }
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            cost_limit: 25.0,
            kp: 0.1,
            ki: 0.01,
            kd: 0.01,
            d_delay: 10,
            delta_p_ema_alpha: 0.95,
            delta_d_ema_alpha: 0.95,
            lambda_max: 100.0,
        }
    }
}

/// The PID Lagrangian; see the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PidLagrangian {
    pub cfg: PidConfig,
    integral: f64,
    delta_p: f64,
    cost_d: f64,
    /// The last `d_delay` smoothed costs, oldest first.
    cost_ds: VecDeque<f64>,
    lambda: f64,
}

impl PidLagrangian {
    pub fn new(cfg: PidConfig) -> Result<Self, LearnError> {
        cfg.validate()?;
        Ok(PidLagrangian { cfg, integral: 0.0, delta_p: 0.0, cost_d: 0.0, cost_ds: VecDeque::from([0.0]), lambda: 0.0 })
    }
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// One controller step from the mean episode cost `j_c`; returns the new λ.
    pub fn update(&mut self, j_c: f64) -> Result<f64, LearnError> {
        let j_c = finite_cost(j_c)?;
        let c = &self.cfg;
        let delta = j_c - c.cost_limit;
        self.integral = (self.integral + c.ki * delta).max(0.0);
        self.delta_p = c.delta_p_ema_alpha * self.delta_p + (1.0 - c.delta_p_ema_alpha) * delta;
        self.cost_d = c.delta_d_ema_alpha * self.cost_d + (1.0 - c.delta_d_ema_alpha) * j_c;
        let oldest = self.cost_ds.front().copied().unwrap_or(0.0);
        let derivative = (self.cost_d - oldest).max(0.0);
        self.lambda = (c.kp * self.delta_p + self.integral + c.kd * derivative).clamp(0.0, c.lambda_max);
        if self.cost_ds.len() == c.d_delay {
            self.cost_ds.pop_front();
        }
        self.cost_ds.push_back(self.cost_d);
        Ok(self.lambda)
    }
}

/// Either multiplier, for learners that take their pick from the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Multiplier {
    Lagrange(Lagrange),
    Pid(PidLagrangian),
}

impl Multiplier {
    pub fn lambda(&self) -> f64 {
        match self {
            Multiplier::Lagrange(l) => l.lambda(),
            Multiplier::Pid(p) => p.lambda(),
        }
    }
    /// Feeds the mean episode cost `j_c`; returns the new λ.
    pub fn update(&mut self, j_c: f64) -> Result<f64, LearnError> {
        match self {
            Multiplier::Lagrange(l) => l.update(j_c),
            Multiplier::Pid(p) => p.update(j_c),
        }
    }
    pub fn cost_limit(&self) -> f64 {
        match self {
            Multiplier::Lagrange(l) => l.cfg.cost_limit,
            Multiplier::Pid(p) => p.cfg.cost_limit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_rises_above_the_limit_and_falls_to_zero_never_below() {
        for optimizer in [LambdaOptimizer::Sgd, LambdaOptimizer::Adam] {
            let mut l = Lagrange::new(LagrangeConfig { optimizer, lr: 0.05, ..LagrangeConfig::omnisafe() }).unwrap();
            let mut prev = l.lambda();
            for _ in 0..50 {
                let now = l.update(40.0).unwrap();
                assert!(now > prev, "{optimizer:?}: λ must rise while cost > limit");
                prev = now;
            }
            for i in 0..2000 {
                let now = l.update(5.0).unwrap();
                // Adam's momentum carries λ up for a few steps after the violation flips sign.
                let settled = optimizer == LambdaOptimizer::Sgd || i >= 20;
                assert!(now >= 0.0, "{optimizer:?}: λ never goes below 0");
                assert!(!settled || now <= prev, "{optimizer:?}: λ must fall while cost < limit");
                prev = now;
            }
            assert_eq!(l.lambda(), 0.0, "{optimizer:?}: λ reaches 0 under a satisfied constraint");
        }
    }

    #[test]
    fn non_finite_costs_are_errors_and_leave_lambda_alone() {
        let mut l = Lagrange::new(LagrangeConfig::omnisafe()).unwrap();
        let mut p = PidLagrangian::new(PidConfig::default()).unwrap();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(l.update(bad).is_err());
            assert!(p.update(bad).is_err());
        }
        assert_eq!((l.lambda(), p.lambda()), (0.001, 0.0));
        assert!(Lagrange::new(LagrangeConfig { lr: f64::NAN, ..LagrangeConfig::omnisafe() }).is_err());
    }

    #[test]
    fn pid_matches_a_hand_computed_sequence() {
        let cfg = PidConfig {
            cost_limit: 10.0,
            kp: 0.5,
            ki: 0.1,
            kd: 1.0,
            d_delay: 2,
            delta_p_ema_alpha: 0.5,
            delta_d_ema_alpha: 0.5,
            lambda_max: 100.0,
        };
        let mut p = PidLagrangian::new(cfg).unwrap();
        // Step 1, J = 20: Δ = 10; I = 1; P = 5; cost_d = 10; D = max(0, 10 − 0) = 10; λ = 2.5 + 1 + 10.
        assert!((p.update(20.0).unwrap() - 13.5).abs() < 1e-12);
        // Step 2, J = 30: Δ = 20; I = 3; P = 12.5; cost_d = 20; delayed (oldest of [0, 10]) = 0; D = 20.
        assert!((p.update(30.0).unwrap() - (6.25 + 3.0 + 20.0)).abs() < 1e-12);
        // Step 3, J = 0: Δ = −10; I = 2; P = 1.25; cost_d = 10; delayed (of [10, 20]) = 10; D = 0.
        assert!((p.update(0.0).unwrap() - (0.625 + 2.0)).abs() < 1e-12);
        // Step 4, J = 0: Δ = −10; I = 1; P = −4.375; cost_d = 5; delayed 20; D = 0; λ = max(0, −2.1875 + 1).
        assert_eq!(p.update(0.0).unwrap(), 0.0);
    }
}
