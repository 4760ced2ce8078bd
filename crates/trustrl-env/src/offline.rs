//! Offline constraint data: transitions of a behaviour policy that explores near the constraints,
//! what Recovery RL (Thananjeyan et al., RA-L 2021, arXiv 2010.15920) pre-trains its safety critic
//! on before any online step. Each task's behaviour is its paper's (see [`constraint_data`]).

use crate::{EnvError, Result};

/// A batch of transitions `(s, a, c, s', terminated)`, rows in order; actions in the environment's
/// units (not scaled to `[-1, 1]`). No reward: a safety critic does not need one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `len() × obs_dim` values.
    pub obs: Vec<f32>,
    /// `len() × act_dim` values.
    pub act: Vec<f32>,
    /// The step's cost (1 on a constraint violation).
    pub cost: Vec<f32>,
    /// `len() × obs_dim` values.
    pub next_obs: Vec<f32>,
    /// The step ended the episode in a terminal state (a violation, or the goal).
    pub terminated: Vec<bool>,
}

impl Transitions {
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Transitions { obs_dim, act_dim, ..Transitions::default() }
    }
    pub fn len(&self) -> usize {
        self.cost.len()
    }
    pub fn is_empty(&self) -> bool {
        self.cost.is_empty()
    }
    /// Appends one transition; the slices must have the batch's widths.
    pub fn push(&mut self, obs: &[f32], act: &[f32], cost: f32, next_obs: &[f32], terminated: bool) {
        debug_assert!(obs.len() == self.obs_dim && next_obs.len() == self.obs_dim && act.len() == self.act_dim);
        self.obs.extend_from_slice(obs);
        self.act.extend_from_slice(act);
        self.cost.push(cost);
        self.next_obs.extend_from_slice(next_obs);
        self.terminated.push(terminated);
    }
    /// Checks that every array has `len()` rows of the declared widths and every value is finite.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let ok = self.obs.len() == n * self.obs_dim
            && self.next_obs.len() == n * self.obs_dim
            && self.act.len() == n * self.act_dim
            && self.terminated.len() == n;
        if !ok {
            return Err(EnvError::InvalidConfig(format!(
                "offline transitions: arrays do not have {n} rows of {} observation and {} action values",
                self.obs_dim, self.act_dim
            )));
        }
        let finite = self.obs.iter().chain(&self.act).chain(&self.cost).chain(&self.next_obs).all(|v| v.is_finite());
        if !finite {
            return Err(EnvError::InvalidConfig("offline transitions: a value is not finite".into()));
        }
        Ok(())
    }
}
