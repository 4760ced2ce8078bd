//! Toy-text environments: finite MDPs given by an explicit transition table, ports of Gymnasium 1.4.0's
//! `gymnasium/envs/toy_text` (CliffWalking, FrozenLake, Taxi). Tables and initial-state distributions
//! are identical to Gymnasium's, float for float (see `tests/parity.rs`), and sampling follows its
//! `categorical_sample` (first index whose cumulative probability exceeds a uniform draw).
//!
//! [`Tabular`] is the stepping machinery; a [`TabularModel`] builds the table from its parameters.

mod cliff_walking;
mod frozen_lake;
mod taxi;

pub use cliff_walking::{CliffWalking, CliffWalkingModel, CliffWalkingParams};
pub use frozen_lake::{FrozenLake, FrozenLakeModel, FrozenLakeParams, MAP_4X4, MAP_8X8};
pub use taxi::{Taxi, TaxiModel, TaxiParams};

use crate::env::{check_discrete, Phase};
use crate::{Discrete, Env, EnvError, EnvRng, Info, PhysicalParams, Reset, Result, Space, Step};
use rand::{Rng, SeedableRng};

/// One possible result of taking an action in a state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub prob: f64,
    pub next_state: usize,
    pub reward: f64,
    pub terminated: bool,
}

/// A finite MDP: `outcomes(s, a)` lists the possible transitions in Gymnasium's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub n_states: usize,
    pub n_actions: usize,
    /// Indexed by `s * n_actions + a`.
    pub transitions: Vec<Vec<Outcome>>,
    /// Initial-state distribution.
    pub isd: Vec<f64>,
}

impl Table {
    pub fn new(n_states: usize, n_actions: usize) -> Self {
        Table { n_states, n_actions, transitions: vec![Vec::new(); n_states * n_actions], isd: vec![0.0; n_states] }
    }
    pub fn outcomes(&self, s: usize, a: usize) -> &[Outcome] {
        &self.transitions[s * self.n_actions + a]
    }
    pub(crate) fn push(&mut self, s: usize, a: usize, o: Outcome) {
        self.transitions[s * self.n_actions + a].push(o);
    }
}

/// Gymnasium's `categorical_sample`: `argmax(cumsum(p) > U[0,1))`, 0 if none exceeds the draw.
fn categorical_sample(probs: impl Iterator<Item = f64>, rng: &mut EnvRng) -> usize {
    let u: f64 = rng.random();
    let mut cum = 0.0;
    for (i, p) in probs.enumerate() {
        cum += p;
        if cum > u {
            return i;
        }
    }
    0
}

/// Builds a toy-text MDP from parameters.
pub trait TabularModel: Clone + std::fmt::Debug + Send + 'static {
    type Params: PhysicalParams + Clone + Default;
    fn build(&self, params: &Self::Params) -> Table;
    /// Gymnasium's `action_mask` for state `s`, as a bit set, where the environment defines one.
    fn action_mask(&self, _s: usize) -> Option<u64> {
        None
    }
}

/// A toy-text environment: a [`TabularModel`] plus the current state.
#[derive(Debug, Clone)]
pub struct Tabular<M: TabularModel> {
    pub model: M,
    pub params: M::Params,
    table: Table,
    s: usize,
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl<M: TabularModel> Tabular<M> {
    pub fn from_model(model: M) -> Self {
        let params = M::Params::default();
        let table = model.build(&params);
        Tabular {
            observation_space: Space::Discrete(Discrete::new(table.n_states)),
            action_space: Space::Discrete(Discrete::new(table.n_actions)),
            model,
            params,
            table,
            s: 0,
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
        }
    }
    /// The transition table (as Gymnasium's `env.unwrapped.P` and `initial_state_distrib`).
    pub fn table(&self) -> &Table {
        &self.table
    }
    /// Rebuilds the table after parameters were changed through `params` directly.
    pub fn rebuild(&mut self) {
        self.table = self.model.build(&self.params);
    }
}

impl<M: TabularModel> Env for Tabular<M> {
    type Obs = usize;
    type Act = usize;
    type Params = M::Params;

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }
    fn action_space(&self) -> &Space {
        &self.action_space
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<usize>> {
        crate::classic::reseed(&mut self.rng, seed);
        self.s = categorical_sample(self.table.isd.iter().copied(), &mut self.rng);
        self.phase = Phase::Running;
        let info = Info { prob: Some(1.0), action_mask: self.model.action_mask(self.s), ..Info::default() };
        Ok(Reset { obs: self.s, info })
    }
    #[inline]
    fn step(&mut self, action: &usize) -> Result<Step<usize>> {
        self.phase.check_step()?;
        check_discrete(*action, self.table.n_actions)?;
        let outcomes = self.table.outcomes(self.s, *action);
        let i = categorical_sample(outcomes.iter().map(|o| o.prob), &mut self.rng);
        let o = outcomes[i];
        self.s = o.next_state;
        self.phase = Phase::after(o.terminated);
        let info = Info { prob: Some(o.prob), action_mask: self.model.action_mask(self.s), ..Info::default() };
        Ok(Step { obs: o.next_state, reward: o.reward, cost: 0.0, terminated: o.terminated, truncated: false, info })
    }
    fn params(&self) -> &M::Params {
        &self.params
    }
    fn params_mut(&mut self) -> &mut M::Params {
        &mut self.params
    }
    fn params_changed(&mut self) {
        self.rebuild();
    }
    fn state(&self) -> Vec<f64> {
        vec![self.s as f64]
    }
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        match state {
            [s] if s.fract() == 0.0 && *s >= 0.0 && (*s as usize) < self.table.n_states => {
                self.s = *s as usize;
                self.phase = Phase::Running;
                Ok(())
            }
            _ => Err(EnvError::InvalidState(format!(
                "expected one state index in 0..{}, got {state:?}",
                self.table.n_states
            ))),
        }
    }
    fn observe(&self) -> Option<usize> {
        (self.phase != Phase::Fresh).then_some(self.s)
    }
    fn sample_action(&mut self) -> usize {
        self.rng.random_range(0..self.table.n_actions)
    }
    crate::env::snapshot_methods!(s, phase, rng);
}
