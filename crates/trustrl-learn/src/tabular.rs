//! Tabular TD control (Sutton & Barto 2018, ch. 6): Q-learning (Watkins 1989), SARSA and Expected
//! SARSA, with ε-greedy behaviour and optional linear schedules for ε and the step size α.
//!
//! Targets bootstrap from the next state unless the step terminated; a truncated step (time limit)
//! still bootstraps, since the state it reached has value.

use crate::collect::{Finished, Stepper, StepperState};
use crate::config::{Keys, SIGNED, UNIT, UNIT_POSITIVE};
use crate::runner::checkpoint::Checkpoint;
use crate::runner::{forward_learner, free, Column, Greedy, Learner, Report};
use crate::schedule::Schedule;
use crate::LearnError;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use trustrl_env::vector::VecActions;
use trustrl_env::EnvMaker;

/// Which TD control target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TdTarget {
    /// `r + γ max_a Q(s', a)`.
    QLearning,
    /// `r + γ Q(s', a')` with `a'` the action actually taken next.
    Sarsa,
    /// `r + γ Σ_a π(a|s') Q(s', a)` under the ε-greedy policy.
    ExpectedSarsa,
}

/// Hyperparameters of the tabular methods (defaults: Sutton & Barto's Example 6.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TabularConfig {
    /// Step size α, in (0, 1]; default 0.5.
    pub alpha: f64,
    /// α schedule; default constant.
    pub alpha_schedule: Schedule,
    /// Exploration rate ε of the ε-greedy behaviour policy, in [0, 1]; default 0.1.
    pub epsilon: f64,
    /// ε schedule; default constant.
    pub epsilon_schedule: Schedule,
    /// Discount factor, in [0, 1]; default 1 (undiscounted, as in the book's cliff-walking example).
    pub gamma: f64,
    /// Initial action values, in [-1e6, 1e6]; default 0.
    pub initial_q: f64,
}

impl Default for TabularConfig {
    fn default() -> Self {
        TabularConfig {
            alpha: 0.5,
            alpha_schedule: Schedule::Constant,
            epsilon: 0.1,
            epsilon_schedule: Schedule::Constant,
            gamma: 1.0,
            initial_q: 0.0,
        }
    }
}

impl TabularConfig {
    /// Checks every setting; errors name the key (`tabular.alpha`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("tabular");
        k.float("alpha", self.alpha, UNIT_POSITIVE)?;
        k.float("epsilon", self.epsilon, UNIT)?;
        k.float("gamma", self.gamma, UNIT)?;
        k.float("initial_q", self.initial_q, SIGNED)
    }
}

/// One finished training episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeLog {
    pub episode: usize,
    pub timesteps: u64,
    pub ret: f64,
    pub cost: f64,
    pub length: usize,
    pub epsilon: f64,
    pub alpha: f64,
}

/// A Q-table over a discrete-observation, discrete-action environment.
#[derive(Debug, Clone, PartialEq)]
pub struct QTable {
    pub n_states: usize,
    pub n_actions: usize,
    pub q: Vec<f64>,
}

impl QTable {
    fn row(&self, s: usize) -> &[f64] {
        &self.q[s * self.n_actions..(s + 1) * self.n_actions]
    }
    /// The greedy action (ties: the first).
    pub fn greedy(&self, s: usize) -> usize {
        let row = self.row(s);
        (0..self.n_actions).fold(0, |b, a| if row[a] > row[b] { a } else { b })
    }
    fn epsilon_greedy<R: Rng>(&self, s: usize, eps: f64, rng: &mut R) -> usize {
        if rng.random::<f64>() < eps {
            rng.random_range(0..self.n_actions)
        } else {
            self.greedy(s)
        }
    }
    fn expected(&self, s: usize, eps: f64) -> f64 {
        let row = self.row(s);
        let g = self.greedy(s);
        let uniform = eps / self.n_actions as f64;
        row.iter().enumerate().map(|(a, &q)| q * (uniform + if a == g { 1.0 - eps } else { 0.0 })).sum()
    }
}

fn index(obs: &[f32]) -> usize {
    obs[0] as usize
}

/// Trains for `total_timesteps` environment steps; `on_episode` sees every finished episode.
pub fn train(
    target: TdTarget,
    cfg: &TabularConfig,
    env: &EnvMaker,
    total_timesteps: u64,
    seed: u64,
    mut on_episode: impl FnMut(&EpisodeLog),
) -> Result<QTable, LearnError> {
    let mut run = TabularRun::new(target, cfg, env, total_timesteps, seed)?;
    while !run.finished() {
        on_episode(&run.iterate()?);
    }
    Ok(run.table)
}

/// A tabular training run in progress, advanced one episode at a time.
pub struct TabularRun {
    pub table: QTable,
    target: TdTarget,
    cfg: TabularConfig,
    stepper: Stepper,
    rng: rand_pcg::Pcg64Mcg,
    obs: [f32; 1],
    t: u64,
    episode: usize,
    total_timesteps: u64,
}

#[derive(Serialize, Deserialize)]
struct TabularRunState {
    stepper: StepperState,
    rng: rand_pcg::Pcg64Mcg,
    obs: [f32; 1],
    t: u64,
    episode: usize,
    total_timesteps: u64,
}

impl TabularRun {
    pub fn new(
        target: TdTarget,
        cfg: &TabularConfig,
        env: &EnvMaker,
        total_timesteps: u64,
        seed: u64,
    ) -> Result<Self, LearnError> {
        cfg.validate()?;
        let id = env.config();
        let n_states =
            env.observation_space().as_discrete().map(|d| d.n).ok_or_else(|| {
                LearnError::Config(format!("{id}: tabular methods need a discrete observation space"))
            })?;
        let n_actions = env
            .action_space()
            .as_discrete()
            .map(|d| d.n)
            .ok_or_else(|| LearnError::Config(format!("{id}: tabular methods need a discrete action space")))?;
        let len = crate::alloc::checked_len(n_states, n_actions, "the Q-table")?;
        let table = QTable { n_states, n_actions, q: crate::alloc::try_vec(len, cfg.initial_q, "the Q-table")? };
        let stepper = Stepper::new(env, 1, seed)?;
        let obs = [stepper.obs()[0]];
        Ok(TabularRun {
            table,
            target,
            cfg: cfg.clone(),
            stepper,
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x7AB1E),
            obs,
            t: 0,
            episode: 0,
            total_timesteps,
        })
    }

    pub fn finished(&self) -> bool {
        self.t >= self.total_timesteps
    }
    pub fn timesteps(&self) -> u64 {
        self.t
    }

    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f64("q", &self.table.q);
        ck.put_json(
            "tabular_run",
            &TabularRunState {
                stepper: self.stepper.save()?,
                rng: self.rng.clone(),
                obs: self.obs,
                t: self.t,
                episode: self.episode,
                total_timesteps: self.total_timesteps,
            },
        )
    }

    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let st: TabularRunState = ck.json("tabular_run")?;
        let q = ck.f64("q")?;
        if st.total_timesteps != self.total_timesteps || q.len() != self.table.q.len() {
            return Err(LearnError::Config("checkpoint of a different tabular run (steps or table size)".into()));
        }
        self.table.q.copy_from_slice(q);
        self.stepper.load(st.stepper)?;
        (self.rng, self.obs, self.t, self.episode) = (st.rng, st.obs, st.t, st.episode);
        Ok(())
    }

    /// Runs one episode (cut short at the end of the budget), learning online at every step.
    pub fn iterate(&mut self) -> Result<EpisodeLog, LearnError> {
        let (cfg, table, total) = (&self.cfg, &mut self.table, self.total_timesteps);
        let n_actions = table.n_actions;
        let remaining = 1.0 - self.t as f64 / total as f64;
        let (eps, alpha) =
            (cfg.epsilon_schedule.at(cfg.epsilon, remaining), cfg.alpha_schedule.at(cfg.alpha, remaining));
        let mut s = index(&self.obs);
        let mut a = table.epsilon_greedy(s, eps, &mut self.rng);
        let (mut ret, mut cost, mut len) = (0.0, 0.0, 0usize);
        loop {
            let envs = &mut self.stepper;
            envs.step(VecActions::Discrete(&[a]))?;
            let (reward, terminated, done) = (envs.rewards()[0], envs.terminated()[0], envs.done(0));
            // What the table learns from, where a safety layer replaced the action.
            let (learned_a, learned_r) = (envs.learned_discrete(0, a), envs.learned_reward(0));
            self.t += 1;
            len += 1;
            ret += reward;
            cost += envs.costs()[0];
            let s2 = index(envs.next_obs(0));
            self.obs = [envs.obs()[0]];
            let a2 = table.epsilon_greedy(s2, eps, &mut self.rng);
            let next = if terminated {
                0.0
            } else {
                match self.target {
                    TdTarget::QLearning => table.row(s2)[table.greedy(s2)],
                    TdTarget::Sarsa => table.row(s2)[a2],
                    TdTarget::ExpectedSarsa => table.expected(s2, eps),
                }
            };
            let q = &mut table.q[s * n_actions + learned_a];
            *q += alpha * (learned_r + cfg.gamma * next - *q);
            if done {
                break; // the stepper has reset the environment
            }
            if self.t >= total {
                // The budget cut the episode: start the next one (as an ended one would).
                self.stepper.reset(None)?;
                self.obs = [self.stepper.obs()[0]];
                break;
            }
            (s, a) = (s2, a2);
        }
        self.episode += 1;
        Ok(EpisodeLog { episode: self.episode, timesteps: self.t, ret, cost, length: len, epsilon: eps, alpha })
    }
}
impl Learner for TabularRun {
    forward_learner!(stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[free("episode"), free("length"), free("epsilon"), free("alpha")];
        C
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        let e = self.iterate()?;
        // The episode just run (cut ones included, as the table learned from them).
        self.stepper.take_finished();
        Ok(Some(Report {
            episodes: Finished { mean_return: e.ret, mean_cost: e.cost, count: 1 },
            values: vec![e.episode as f64, e.length as f64, e.epsilon, e.alpha],
            gradient_steps: e.length,
            update_seconds: 0.0,
            update_flops: 0.0,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        self.total_timesteps
    }
    fn greedy(&self) -> Greedy<'_> {
        Greedy::Table(&self.table)
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        self.table.q.iter().any(|v| !v.is_finite()).then_some("Q-table")
    }
}
