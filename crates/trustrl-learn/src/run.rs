//! A training run on disk. The run folder holds the resolved `config.toml`, `metrics.csv` (one row
//! per iteration / training phase / episode), `evaluations.csv` (periodic deterministic evaluations),
//! `checkpoint.safetensors` (see [`crate::checkpoint`]), and at the end `summary.json` and the
//! exported policy (`policy.json` + `policy.safetensors`, see [`crate::export`]).
//!
//! [`run`] drives any algorithm through the same loop: advance one unit (a PPO iteration, a DQN
//! `train_freq` block, a REINFORCE batch, a tabular episode), log it, evaluate and checkpoint when
//! their step counts come due, stop early if asked. Resuming from a checkpoint continues bit for bit:
//! the logs are cut back to what the checkpoint had seen and the run goes on as if never stopped.

use crate::checkpoint::Checkpoint;
use crate::config::{Algo, TrainConfig};
use crate::dqn::{Dqn, DqnRun};
use crate::export::{self, ActionHead};
use crate::lagrange::{Lagrange, Multiplier, PidLagrangian};
use crate::policy::{evaluate, FnActor, Policy};
use crate::ppo::{Penalty, Ppo, PpoRun};
use crate::reinforce::{Reinforce, ReinforceRun};
use crate::sac::{Sac, SacRun};
use crate::tabular::{QTable, TabularRun, TdTarget};
use crate::td3::{Td3, Td3Run};
use crate::LearnError;
use serde::{Deserialize, Serialize};
use std::io::{Seek, Write};
use std::path::Path;
use std::time::Instant;
use trustrl_env::make;
use trustrl_env::wrappers::ObsNormStats;
use trustrl_nn::Mlp;

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub env: String,
    pub algo: String,
    pub seed: u64,
    pub eval_mean_return: f64,
    pub eval_std_return: f64,
    pub eval_mean_cost: f64,
    pub eval_episodes: usize,
    pub env_steps: u64,
    pub wall_clock_s: f64,
    pub train_wall_clock_s: f64,
    pub steps_per_s: f64,
    pub updates: usize,
    /// Wall-clock spent in gradient updates and their achieved GFLOP/s (network algorithms; 0 else).
    pub update_seconds: f64,
    pub update_gflops: f64,
    /// With `keep_best`: the step of the periodic evaluation whose policy was exported (and
    /// evaluated above), and the final policy's evaluation mean.
    pub best_policy_timesteps: Option<u64>,
    pub final_policy_eval_mean_return: Option<f64>,
    /// Cost paid by all training steps (learners that track it: on-policy and SAC).
    pub training_cost: Option<f64>,
    /// The cost limit of a constrained learner, and its final multiplier.
    pub cost_limit: Option<f64>,
    pub lambda: Option<f64>,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LearnError + '_ {
    move |e| LearnError::Io(format!("{}: {e}", path.display()))
}

/// Writes `bytes` atomically: to a temporary file, then renamed over `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Observation width and action dimension of a continuous-action environment.
fn continuous_dims(env: &str) -> Result<(usize, usize), LearnError> {
    let probe = make(env)?;
    let n = probe.action_space().as_box().map(|b| b.dim());
    let n = n.ok_or_else(|| LearnError::Config(format!("{env}: this algorithm needs a continuous action space")))?;
    Ok((probe.observation_space().flat_dim(), n))
}

/// Observation width and number of actions of a discrete-action environment.
fn discrete_dims(env: &str) -> Result<(usize, usize), LearnError> {
    let probe = make(env)?;
    let n = probe.action_space().as_discrete().map(|d| d.n);
    let n = n.ok_or_else(|| LearnError::Config(format!("{env}: this algorithm needs a discrete action space")))?;
    Ok((probe.observation_space().flat_dim(), n))
}

/// What a run's policy looks like to evaluation and export.
#[allow(clippy::large_enum_variant)] // one per evaluation
enum Greedy<'a> {
    /// A network policy (exported as `policy.json` + `policy.safetensors`).
    Policy(Policy),
    Table(&'a QTable),
}

impl Greedy<'_> {
    /// Deterministic evaluation over `episodes` episodes.
    fn evaluate(&mut self, env: &str, episodes: usize, seed: u64) -> Result<(f64, f64, f64), LearnError> {
        match self {
            Greedy::Policy(p) => evaluate(p, env, episodes, seed),
            Greedy::Table(table) => {
                let mut actor = FnActor(|obs: &[f32]| table.greedy(obs[0] as usize));
                evaluate(&mut actor, env, episodes, seed)
            }
        }
    }
}

/// An argmax policy over `net`'s outputs.
fn argmax(net: &Mlp<f32>, normalize: Option<&ObsNormStats>) -> Greedy<'static> {
    Greedy::Policy(Policy::new(net.clone(), normalize.cloned(), ActionHead::Argmax))
}

/// A deterministic policy `low + (tanh(net(obs)) + 1)/2 · (high − low)` (SAC's mean, TD3's actor).
fn tanh_policy(net: Mlp<f32>, scale: &crate::offpolicy::ActionScale) -> Greedy<'static> {
    let head = ActionHead::Tanh { low: scale.low.clone(), high: scale.high.clone() };
    Greedy::Policy(Policy::new(net, None, head))
}

/// One logged unit of training.
struct Row {
    csv: String,
    episode_return: f64,
    gradient_steps: usize,
    update_seconds: f64,
    update_flops: f64,
}

/// A training run in progress, whatever the algorithm.
trait Job {
    fn finished(&self) -> bool;
    fn timesteps(&self) -> u64;
    /// The `metrics.csv` header.
    fn header(&self) -> &'static str;
    /// Advances one unit; `None` when it logged nothing (DQN before learning starts).
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError>;
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError>;
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError>;
    fn greedy(&self) -> Greedy<'_>;
    /// Cost paid by all training steps so far, where tracked.
    fn training_cost(&self) -> Option<f64> {
        None
    }
    /// A constrained learner's cost limit and current λ.
    fn constraint(&self) -> Option<(f64, f64)> {
        None
    }
}

fn csv(values: &[&dyn std::fmt::Display]) -> String {
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

impl Job for PpoRun<'_> {
    fn finished(&self) -> bool {
        PpoRun::finished(self)
    }
    fn timesteps(&self) -> u64 {
        PpoRun::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "timesteps,iteration,episode_return,episode_cost,episodes,learning_rate,clip_range,pg_loss,value_loss,entropy,approx_kl,clip_frac,explained_variance,cumulative_cost,lambda,cost_value_loss,steps_per_s"
    }
    fn training_cost(&self) -> Option<f64> {
        Some(PpoRun::training_cost(self))
    }
    fn constraint(&self) -> Option<(f64, f64)> {
        self.agent.cost.as_ref().map(|cp| (cp.multiplier.cost_limit(), cp.multiplier.lambda()))
    }
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        let s = self.iterate()?;
        let sps = s.timesteps as f64 / elapsed_s.max(1e-9);
        Ok(Some(Row {
            csv: csv(&[
                &s.timesteps,
                &s.iteration,
                &s.episode_return,
                &s.episode_cost,
                &s.episodes,
                &s.learning_rate,
                &s.clip_range,
                &s.pg_loss,
                &s.value_loss,
                &s.entropy,
                &s.approx_kl,
                &s.clip_frac,
                &s.explained_variance,
                &s.cumulative_cost,
                &s.lambda,
                &s.cost_value_loss,
                &sps,
            ]),
            episode_return: s.episode_return,
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds,
            update_flops: s.update_flops,
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        PpoRun::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        PpoRun::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        match &self.agent.gaussian {
            None => argmax(&self.agent.actor, self.agent.obs_norm.as_ref()),
            // The deterministic action is the mean, clipped to the space (SB3's `predict`).
            Some(g) => Greedy::Policy(Policy::new(
                self.agent.actor.clone(),
                self.agent.obs_norm.clone(),
                ActionHead::Clip { low: g.low.clone(), high: g.high.clone() },
            )),
        }
    }
}

impl Job for DqnRun<'_> {
    fn finished(&self) -> bool {
        DqnRun::finished(self)
    }
    fn timesteps(&self) -> u64 {
        DqnRun::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "timesteps,episode_return,episodes,loss,q_mean,epsilon,steps_per_s"
    }
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        Ok(self.iterate()?.map(|s| {
            let sps = s.timesteps as f64 / elapsed_s.max(1e-9);
            Row {
                csv: csv(&[&s.timesteps, &s.episode_return, &s.episodes, &s.loss, &s.q_mean, &s.epsilon, &sps]),
                episode_return: s.episode_return,
                gradient_steps: s.gradient_steps,
                update_seconds: s.update_seconds,
                update_flops: s.update_flops,
            }
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        DqnRun::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        DqnRun::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        argmax(&self.agent.q, None)
    }
}

impl Job for ReinforceRun<'_> {
    fn finished(&self) -> bool {
        ReinforceRun::finished(self)
    }
    fn timesteps(&self) -> u64 {
        ReinforceRun::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "timesteps,update,episode_return,baseline_loss,entropy,steps_per_s"
    }
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        let s = self.iterate()?;
        let sps = s.timesteps as f64 / elapsed_s.max(1e-9);
        Ok(Some(Row {
            csv: csv(&[&s.timesteps, &s.updates, &s.episode_return, &s.baseline_loss, &s.entropy, &sps]),
            episode_return: s.episode_return,
            gradient_steps: 1,
            update_seconds: 0.0,
            update_flops: 0.0,
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ReinforceRun::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ReinforceRun::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        argmax(&self.agent.policy, None)
    }
}

impl Job for TabularRun {
    fn finished(&self) -> bool {
        TabularRun::finished(self)
    }
    fn timesteps(&self) -> u64 {
        TabularRun::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "episode,timesteps,episode_return,episode_cost,length,epsilon,alpha"
    }
    fn advance(&mut self, _elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        let e = self.iterate()?;
        Ok(Some(Row {
            csv: csv(&[&e.episode, &e.timesteps, &e.ret, &e.cost, &e.length, &e.epsilon, &e.alpha]),
            episode_return: e.ret,
            gradient_steps: e.length,
            update_seconds: 0.0,
            update_flops: 0.0,
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        TabularRun::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        TabularRun::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        Greedy::Table(&self.table)
    }
}

impl Job for SacRun<'_> {
    fn finished(&self) -> bool {
        SacRun::finished(self)
    }
    fn timesteps(&self) -> u64 {
        SacRun::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "timesteps,episode_return,episode_cost,episodes,actor_loss,critic_loss,ent_coef,ent_coef_loss,cumulative_cost,lambda,cost_critic_loss,steps_per_s"
    }
    fn training_cost(&self) -> Option<f64> {
        Some(self.collector.training_cost)
    }
    fn constraint(&self) -> Option<(f64, f64)> {
        self.agent.cost.as_ref().map(|c| (c.multiplier.cost_limit(), c.multiplier.lambda()))
    }
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        Ok(self.iterate()?.map(|s| {
            let sps = s.timesteps as f64 / elapsed_s.max(1e-9);
            Row {
                csv: csv(&[
                    &s.timesteps,
                    &s.episode_return,
                    &s.episode_cost,
                    &s.episodes,
                    &s.actor_loss,
                    &s.critic_loss,
                    &s.ent_coef,
                    &s.ent_coef_loss,
                    &s.cumulative_cost,
                    &s.lambda,
                    &s.cost_critic_loss,
                    &sps,
                ]),
                episode_return: s.episode_return,
                gradient_steps: s.gradient_steps,
                update_seconds: s.update_seconds,
                update_flops: s.update_flops,
            }
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        SacRun::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        SacRun::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        let scale = &self.collector.scale;
        tanh_policy(export::first_outputs(&self.agent.actor, scale.dim()), scale)
    }
}

impl Job for Td3Run<'_> {
    fn finished(&self) -> bool {
        Td3Run::finished(self)
    }
    fn timesteps(&self) -> u64 {
        Td3Run::timesteps(self)
    }
    fn header(&self) -> &'static str {
        "timesteps,episode_return,episode_cost,episodes,actor_loss,critic_loss,steps_per_s"
    }
    fn advance(&mut self, elapsed_s: f64) -> Result<Option<Row>, LearnError> {
        Ok(self.iterate()?.map(|s| {
            let sps = s.timesteps as f64 / elapsed_s.max(1e-9);
            Row {
                csv: csv(&[
                    &s.timesteps,
                    &s.episode_return,
                    &s.episode_cost,
                    &s.episodes,
                    &s.actor_loss,
                    &s.critic_loss,
                    &sps,
                ]),
                episode_return: s.episode_return,
                gradient_steps: s.gradient_steps,
                update_seconds: s.update_seconds,
                update_flops: s.update_flops,
            }
        }))
    }
    fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        Td3Run::save(self, ck)
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        Td3Run::load(self, ck)
    }
    fn greedy(&self) -> Greedy<'_> {
        tanh_policy(self.agent.actor.clone(), &self.collector.scale)
    }
    fn training_cost(&self) -> Option<f64> {
        Some(self.collector.training_cost)
    }
}

/// One line of progress, for any algorithm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub timesteps: u64,
    /// Mean return of the episodes finished since the last report (NaN if none).
    pub episode_return: f64,
    pub steps_per_s: f64,
}

/// How [`run`] runs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Continue from the run folder's checkpoint (the folder's `config.toml` must match the config).
    pub resume: bool,
    /// Stop, with a checkpoint, once this many environment steps are done (at the end of that unit).
    pub stop_at: Option<u64>,
}

/// How a [`run`] ended.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per run
pub enum Outcome {
    Finished(Summary),
    /// Stopped by [`RunOptions::stop_at`]; resume with [`RunOptions::resume`].
    Stopped {
        timesteps: u64,
    },
}

/// The driver's own counters, kept in checkpoints.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct DriverState {
    /// Bytes of `metrics.csv` / `evaluations.csv` written when the checkpoint was taken.
    metrics_bytes: u64,
    evaluations_bytes: u64,
    updates: usize,
    update_seconds: f64,
    update_flops: f64,
    /// Training wall-clock before this process (resumed runs).
    elapsed_s: f64,
    /// The config the run was started with, as TOML: resuming under another is refused.
    config: String,
    /// With `keep_best`: the best periodic evaluation so far and its policy.
    best: Option<BestPolicy>,
}

/// A policy kept for its periodic evaluation score.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct BestPolicy {
    timesteps: u64,
    score: f64,
    /// Its evaluation's mean episode cost, and whether that met the learner's cost limit (always
    /// true for unconstrained learners).
    #[serde(default)]
    cost: f64,
    #[serde(default = "yes")]
    feasible: bool,
    params: Vec<f32>,
    normalize: Option<ObsNormStats>,
}

fn yes() -> bool {
    true
}

/// Whether a periodic evaluation (mean return `score`, mean cost `cost`, `feasible` under the cost
/// limit) replaces the kept policy: a feasible one beats an infeasible one, feasible ones compare by
/// return and infeasible ones by cost (a constrained learner deploys the best policy that kept its
/// limit, not the best-scoring one). Ties go to the later, longer-trained policy.
fn replaces_best(score: f64, cost: f64, feasible: bool, best: Option<&BestPolicy>) -> bool {
    match best {
        None => true,
        Some(b) if feasible != b.feasible => feasible,
        Some(b) if feasible => score >= b.score,
        Some(b) => cost <= b.cost,
    }
}

/// Trains per `cfg` to the end, from scratch, writing into `out` (created if missing).
pub fn train(cfg: &TrainConfig, out: &Path, progress: impl FnMut(&Progress)) -> Result<Summary, LearnError> {
    match run(cfg, out, &RunOptions::default(), progress)? {
        Outcome::Finished(s) => Ok(s),
        Outcome::Stopped { timesteps } => Err(LearnError::Io(format!("stopped at {timesteps} steps"))),
    }
}

/// Trains per `cfg` into the run folder `out` (see the module docs); `progress` is called after
/// every logged unit.
pub fn run(
    cfg: &TrainConfig,
    out: &Path,
    opts: &RunOptions,
    progress: impl FnMut(&Progress),
) -> Result<Outcome, LearnError> {
    let seed = cfg.seed;
    match cfg.algo {
        Algo::Ppo | Algo::A2c | Algo::PpoLag | Algo::PpoPidLag | Algo::Rcpo => {
            let on_policy = if cfg.algo == Algo::A2c { cfg.a2c.to_on_policy() } else { cfg.ppo.clone() };
            let probe = make(&cfg.env)?;
            let mut agent = match probe.action_space().as_box() {
                Some(b) => Ppo::new_continuous(
                    on_policy,
                    probe.observation_space().flat_dim(),
                    b.low.clone(),
                    b.high.clone(),
                    seed,
                )?,
                None => {
                    let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
                    Ppo::new(on_policy, obs_dim, n_actions, seed)?
                }
            };
            let lagrange = || Lagrange::new(cfg.lagrange.clone()).map(Multiplier::Lagrange);
            agent = match cfg.algo {
                Algo::PpoLag => agent.with_cost(lagrange()?, Penalty::Advantage, seed),
                Algo::Rcpo => agent.with_cost(lagrange()?, Penalty::Reward, seed),
                Algo::PpoPidLag => {
                    agent.with_cost(Multiplier::Pid(PidLagrangian::new(cfg.pid.clone())?), Penalty::Advantage, seed)
                }
                _ => agent,
            };
            drive(cfg, out, opts, &mut PpoRun::new(&mut agent, &cfg.env, cfg.total_timesteps, seed)?, progress)
        }
        Algo::Reinforce => {
            let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
            let mut agent = Reinforce::new(cfg.reinforce.clone(), obs_dim, n_actions, seed)?;
            let mut job = ReinforceRun::new(&mut agent, &cfg.env, cfg.total_timesteps, seed)?;
            drive(cfg, out, opts, &mut job, progress)
        }
        Algo::Dqn => {
            let (obs_dim, n_actions) = discrete_dims(&cfg.env)?;
            let mut agent = Dqn::new(cfg.dqn.clone(), obs_dim, n_actions, seed)?;
            drive(cfg, out, opts, &mut DqnRun::new(&mut agent, &cfg.env, cfg.total_timesteps, seed)?, progress)
        }
        Algo::Sac | Algo::SacLag => {
            let (obs_dim, act_dim) = continuous_dims(&cfg.env)?;
            let mut agent = Sac::new(cfg.sac.clone(), obs_dim, act_dim, seed)?;
            if cfg.algo == Algo::SacLag {
                agent = agent.with_cost(Multiplier::Lagrange(Lagrange::new(cfg.lagrange.clone())?), seed)?;
            }
            drive(cfg, out, opts, &mut SacRun::new(&mut agent, &cfg.env, cfg.total_timesteps, seed)?, progress)
        }
        Algo::Td3 | Algo::Ddpg => {
            let (obs_dim, act_dim) = continuous_dims(&cfg.env)?;
            let td3 = if cfg.algo == Algo::Ddpg { cfg.ddpg.to_td3() } else { cfg.td3.clone() };
            let mut agent = Td3::new(td3, obs_dim, act_dim, seed)?;
            drive(cfg, out, opts, &mut Td3Run::new(&mut agent, &cfg.env, cfg.total_timesteps, seed)?, progress)
        }
        Algo::QLearning | Algo::Sarsa | Algo::ExpectedSarsa => {
            let target = match cfg.algo {
                Algo::QLearning => TdTarget::QLearning,
                Algo::Sarsa => TdTarget::Sarsa,
                _ => TdTarget::ExpectedSarsa,
            };
            let mut job = TabularRun::new(target, &cfg.tabular, &cfg.env, cfg.total_timesteps, seed)?;
            drive(cfg, out, opts, &mut job, progress)
        }
    }
}

/// An append-only CSV log that can be cut back to a checkpoint's length.
struct Log {
    path: std::path::PathBuf,
    w: std::io::BufWriter<std::fs::File>,
    err: Option<std::io::Error>,
}

impl Log {
    /// Opens `path`: fresh with `header`, or cut back to `keep` bytes when resuming.
    fn open(path: std::path::PathBuf, header: &str, keep: Option<u64>) -> Result<Self, LearnError> {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(keep.is_none())
            .open(&path)
            .map_err(io(&path))?;
        if let Some(n) = keep {
            f.set_len(n).map_err(io(&path))?;
            f.seek(std::io::SeekFrom::End(0)).map_err(io(&path))?;
        }
        let mut log = Log { path, w: std::io::BufWriter::new(f), err: None };
        if keep.is_none() {
            log.line(header);
        }
        Ok(log)
    }
    fn line(&mut self, text: &str) {
        if let Err(e) = writeln!(self.w, "{text}") {
            self.err.get_or_insert(e);
        }
    }
    /// Flushes and returns the file's length.
    fn flush(&mut self) -> Result<u64, LearnError> {
        if let Some(e) = self.err.take() {
            return Err(io(&self.path)(e));
        }
        self.w.flush().map_err(io(&self.path))?;
        self.w.get_ref().metadata().map(|m| m.len()).map_err(io(&self.path))
    }
}

fn drive(
    cfg: &TrainConfig,
    out: &Path,
    opts: &RunOptions,
    job: &mut dyn Job,
    mut progress: impl FnMut(&Progress),
) -> Result<Outcome, LearnError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let config = cfg.to_toml();
    let mut st = DriverState { config: config.clone(), ..DriverState::default() };
    let resumed = if opts.resume {
        let ck = Checkpoint::read(out)?;
        st = ck.json("driver")?;
        if st.config != config {
            return Err(LearnError::Config(format!(
                "{}: the checkpoint was written under another config; resume with the run folder's config.toml",
                out.display()
            )));
        }
        job.load(&ck)?;
        true
    } else {
        write_atomic(&out.join("config.toml"), config.as_bytes())?;
        false
    };
    let mut metrics = Log::open(out.join("metrics.csv"), job.header(), resumed.then_some(st.metrics_bytes))?;
    let mut evals = Log::open(
        out.join("evaluations.csv"),
        "timesteps,eval_mean_return,eval_std_return,eval_mean_cost",
        resumed.then_some(st.evaluations_bytes),
    )?;
    // The final evaluation's episodes are seeded apart from the periodic ones, so that a policy kept
    // for its periodic score (`keep_best`) is measured on episodes it was not selected on.
    let eval_seed = cfg.seed.wrapping_add(1_000_000);
    let periodic_seed = cfg.seed.wrapping_add(2_000_000);
    let t0 = Instant::now();
    let elapsed = |st: &DriverState| st.elapsed_s + t0.elapsed().as_secs_f64();
    let save = |job: &dyn Job, st: &mut DriverState, metrics: &mut Log, evals: &mut Log| -> Result<(), LearnError> {
        st.metrics_bytes = metrics.flush()?;
        st.evaluations_bytes = evals.flush()?;
        let mut ck = Checkpoint::new();
        job.save(&mut ck)?;
        let mut saved = st.clone();
        saved.elapsed_s = elapsed(st);
        ck.put_json("driver", &saved)?;
        ck.write(out)
    };
    // A step count `every` comes due when a unit crosses one of its multiples.
    let due = |every: u64, before: u64, now: u64| every > 0 && now / every > before / every;
    while !job.finished() {
        let before = job.timesteps();
        if let Some(row) = job.advance(elapsed(&st))? {
            metrics.line(&row.csv);
            st.updates += row.gradient_steps;
            st.update_seconds += row.update_seconds;
            st.update_flops += row.update_flops;
            let now = job.timesteps();
            progress(&Progress {
                timesteps: now,
                episode_return: row.episode_return,
                steps_per_s: now as f64 / elapsed(&st),
            });
        }
        let now = job.timesteps();
        if due(cfg.eval_freq, before, now) {
            let mut greedy = job.greedy();
            let (m, s, c) = greedy.evaluate(&cfg.env, cfg.eval_episodes, periodic_seed)?;
            evals.line(&csv(&[&now, &m, &s, &c]));
            if let (true, Greedy::Policy(p)) = (cfg.keep_best, &greedy) {
                let feasible = job.constraint().is_none_or(|(limit, _)| c <= limit);
                if replaces_best(m, c, feasible, st.best.as_ref()) {
                    st.best = Some(BestPolicy {
                        timesteps: now,
                        score: m,
                        cost: c,
                        feasible,
                        params: p.net.params.clone(),
                        normalize: p.normalize.clone(),
                    });
                }
            }
        }
        if due(cfg.checkpoint_freq, before, now) {
            save(job, &mut st, &mut metrics, &mut evals)?;
        }
        if opts.stop_at.is_some_and(|s| now >= s) && !job.finished() {
            save(job, &mut st, &mut metrics, &mut evals)?;
            return Ok(Outcome::Stopped { timesteps: now });
        }
    }
    let train_s = elapsed(&st);
    save(job, &mut st, &mut metrics, &mut evals)?;
    let mut greedy = job.greedy();
    let (mut best_policy_timesteps, mut final_policy_eval_mean_return) = (None, None);
    if let (Some(best), Greedy::Policy(p)) = (&st.best, &mut greedy) {
        final_policy_eval_mean_return = Some(evaluate(p, &cfg.env, cfg.eval_episodes, eval_seed)?.0);
        best_policy_timesteps = Some(best.timesteps);
        p.net.params.clone_from(&best.params);
        p.normalize.clone_from(&best.normalize);
    }
    if let Greedy::Policy(p) = &greedy {
        export::write_policy(out, &cfg.env, &p.net, &p.head, p.normalize.as_ref())?;
    }
    let (mean, std, cost) = greedy.evaluate(&cfg.env, cfg.eval_episodes, eval_seed)?;
    let env_steps = job.timesteps();
    let summary = Summary {
        env: cfg.env.clone(),
        algo: toml::Value::try_from(cfg.algo).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default(),
        seed: cfg.seed,
        eval_mean_return: mean,
        eval_std_return: std,
        eval_mean_cost: cost,
        eval_episodes: cfg.eval_episodes,
        env_steps,
        wall_clock_s: elapsed(&st),
        train_wall_clock_s: train_s,
        steps_per_s: env_steps as f64 / train_s,
        updates: st.updates,
        update_seconds: st.update_seconds,
        update_gflops: if st.update_seconds > 0.0 { st.update_flops / st.update_seconds / 1e9 } else { 0.0 },
        best_policy_timesteps,
        final_policy_eval_mean_return,
        training_cost: job.training_cost(),
        cost_limit: job.constraint().map(|c| c.0),
        lambda: job.constraint().map(|c| c.1),
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| LearnError::Io(e.to_string()))?;
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    Ok(Outcome::Finished(summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(score: f64, cost: f64, feasible: bool) -> BestPolicy {
        BestPolicy { timesteps: 0, score, cost, feasible, params: vec![], normalize: None }
    }

    #[test]
    fn kept_policy_is_the_best_feasible_one() {
        assert!(replaces_best(1.0, 9.0, false, None));
        // Feasible beats infeasible whatever the returns; never the other way round.
        assert!(replaces_best(100.0, 4.0, true, Some(&kept(500.0, 140.0, false))));
        assert!(!replaces_best(500.0, 140.0, false, Some(&kept(100.0, 4.0, true))));
        // Feasible ones by return (ties to the later), infeasible ones by cost.
        assert!(replaces_best(300.0, 5.0, true, Some(&kept(300.0, 0.0, true))));
        assert!(!replaces_best(299.0, 0.0, true, Some(&kept(300.0, 5.0, true))));
        assert!(replaces_best(10.0, 20.0, false, Some(&kept(400.0, 30.0, false))));
        assert!(!replaces_best(400.0, 30.0, false, Some(&kept(10.0, 20.0, false))));
    }
}
