//! Constrained RL: maximise return subject to expected episode cost ≤ a limit.
//!
//! A constrained learner is a plain learner composed with parts, not a subclass: a cost critic
//! (GAE on costs in [`crate::onpolicy::ppo::Ppo::with_cost`], a cost Q-function in
//! [`crate::offpolicy::sac::Sac::with_cost`]) and a multiplier from [`lagrange`] (projected
//! gradient ascent, [`lagrange::Lagrange`], or the PID Lagrangian of Stooke et al. 2020,
//! [`lagrange::PidLagrangian`]). `algo = "ppo_lag"`, `"ppo_pid_lag"`, `"rcpo"` and `"sac_lag"`
//! assemble them.

pub mod lagrange;
