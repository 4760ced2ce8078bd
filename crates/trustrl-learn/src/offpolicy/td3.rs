//! Twin Delayed DDPG (Fujimoto et al. 2018, "Addressing Function Approximation Error in Actor-Critic
//! Methods") and, as its special case, DDPG (Lillicrap et al. 2016), both as Stable-Baselines3 runs
//! them: a deterministic tanh actor explored with Gaussian or Ornstein–Uhlenbeck noise, Polyak
//! targets for actor and critics.
//!
//! One gradient step:
//! 1. target policy smoothing: `a' = clip(μ'(s') + clip(N(0, σ̃²), −c, c), −1, 1)`;
//! 2. clipped double-Q: `y = r + γ (1 − terminated) min_j Q'_j(s', a')`;
//! 3. each critic: one Adam step on `(Q_j(s, a) − y)²`;
//! 4. every `policy_delay` steps: the actor's Adam step on `−Q_1(s, μ(s))`, then Polyak updates of
//!    the target actor and critics.
//!
//! DDPG is `n_critics = 1`, `policy_delay = 1`, no target smoothing ([`DdpgConfig::to_td3`]).
//! Truncated transitions bootstrap, terminated ones do not. With `threads ≥ 2` the critics run
//! side by side and the actor's large products are split over the threads, bitwise as on one.

use crate::collect::Finished;
use crate::config::{Keys, LEARNING_RATE, MAX_PER_UNIT, NON_NEGATIVE, UNIT, UNIT_POSITIVE};
use crate::offpolicy::{critic_input, for_each_critic, Collector, Critic, Noise, NoiseKind};
use crate::runner::checkpoint::{load_adam, put_adam, Checkpoint};
use crate::runner::{forward_learner, free, guarded, tanh_policy, Column, Greedy, Learner, Report};
use crate::LearnError;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use trustrl_env::EnvMaker;
use trustrl_nn::{polyak_update, Adam, Mlp, Workspace};

/// TD3 hyperparameters. Defaults are Stable-Baselines3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Adam learning rate of actor and critics, > 0 (finite); default 1e-3.
    pub learning_rate: f64,
    /// Replay capacity, in [1, 2^31]; default 1,000,000.
    pub buffer_size: usize,
    /// Steps of uniformly random actions before learning (any u64); default 100.
    pub learning_starts: u64,
    /// Minibatch size, in [1, min(2^20, buffer_size)]; default 256.
    pub batch_size: usize,
    /// Polyak coefficient of the targets, in (0, 1]; default 0.005.
    pub tau: f64,
    /// Discount, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// Environment steps between training phases, at least 1; default 1.
    pub train_freq: u64,
    /// Gradient steps per training phase, in [1, 10,000]; default 1.
    pub gradient_steps: usize,
    /// Critic steps per actor (and target) step, at least 1; default 2.
    pub policy_delay: usize,
    /// Std of the target policy smoothing noise σ̃, in [0, 1e6]; default 0.2.
    pub target_policy_noise: f64,
    /// Clip c of the smoothing noise, in [0, 1e6]; default 0.5.
    pub target_noise_clip: f64,
    /// Number of critics (1 = DDPG's single critic), 1 or 2; default 2.
    pub n_critics: usize,
    /// Exploration noise added to the `[-1, 1]` action; default none (SB3's default; the zoo sets it).
    pub noise_type: NoiseKind,
    /// Its σ, in [0, 1e6]; default 0.1.
    pub noise_std: f64,
    /// Hidden widths of actor and critics (ReLU), capped as [`crate::onpolicy::ppo::PpoConfig::hidden`];
    /// default [400, 300].
    pub hidden: Vec<usize>,
    /// Threads of an update, the caller included, in [1, 64]; default 2. With two or more, the
    /// first two critics' work runs side by side and large products (the actor's) are split
    /// further. Results are bitwise the same for every value.
    pub threads: usize,
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            learning_rate: 1e-3,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            train_freq: 1,
            gradient_steps: 1,
            policy_delay: 2,
            target_policy_noise: 0.2,
            target_noise_clip: 0.5,
            n_critics: 2,
            noise_type: NoiseKind::None,
            noise_std: 0.1,
            hidden: vec![400, 300],
            threads: 2,
        }
    }
}

impl Td3Config {
    /// Checks every setting; errors name the key (`td3.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        self.validate_as(Keys("td3"))
    }

    /// [`Td3Config::validate`] with the keys of `section` (DDPG's settings are TD3's).
    fn validate_as(&self, k: Keys) -> Result<(), LearnError> {
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.replay(self.buffer_size, self.batch_size)?;
        k.float("tau", self.tau, UNIT_POSITIVE)?;
        k.float("gamma", self.gamma, UNIT)?;
        // A training phase ends at the run's last step, so a huge `train_freq` cannot hang one.
        k.int("train_freq", self.train_freq, 1..=u64::MAX)?;
        k.int("gradient_steps", self.gradient_steps as u64, 1..=MAX_PER_UNIT)?;
        k.int("policy_delay", self.policy_delay as u64, 1..=u64::MAX)?;
        k.float("target_policy_noise", self.target_policy_noise, NON_NEGATIVE)?;
        k.float("target_noise_clip", self.target_noise_clip, NON_NEGATIVE)?;
        k.int("n_critics", self.n_critics as u64, 1..=2)?;
        k.float("noise_std", self.noise_std, NON_NEGATIVE)?;
        k.network("hidden", &self.hidden, "batch_size", self.batch_size as u64)?;
        k.int("threads", self.threads as u64, 1..=crate::nets::MAX_THREADS)
    }
}

/// DDPG hyperparameters (SB3's defaults): TD3 with one critic, no policy delay, no target smoothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// Adam learning rate of actor and critic, > 0 (finite); default 1e-3.
    pub learning_rate: f64,
    /// Replay capacity, in [1, 2^31]; default 1,000,000.
    pub buffer_size: usize,
    /// Steps of uniformly random actions before learning (any u64); default 100.
    pub learning_starts: u64,
    /// Minibatch size, in [1, min(2^20, buffer_size)]; default 256.
    pub batch_size: usize,
    /// Polyak coefficient of the targets, in (0, 1]; default 0.005.
    pub tau: f64,
    /// Discount, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// Environment steps between training phases, at least 1; default 1.
    pub train_freq: u64,
    /// Gradient steps per training phase, in [1, 10,000]; default 1.
    pub gradient_steps: usize,
    /// Exploration noise; default none.
    pub noise_type: NoiseKind,
    /// Its σ, in [0, 1e6]; default 0.1.
    pub noise_std: f64,
    /// Hidden widths of actor and critic (ReLU), capped as [`crate::onpolicy::ppo::PpoConfig::hidden`];
    /// default [400, 300].
    pub hidden: Vec<usize>,
    /// Threads of an update, in [1, 64], as [`Td3Config::threads`]; default 2.
    pub threads: usize,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        let t = Td3Config::default();
        DdpgConfig {
            learning_rate: t.learning_rate,
            buffer_size: t.buffer_size,
            learning_starts: t.learning_starts,
            batch_size: t.batch_size,
            tau: t.tau,
            gamma: t.gamma,
            train_freq: t.train_freq,
            gradient_steps: t.gradient_steps,
            noise_type: t.noise_type,
            noise_std: t.noise_std,
            hidden: t.hidden,
            threads: t.threads,
        }
    }
}

impl DdpgConfig {
    /// Checks every setting; errors name the key (`ddpg.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        // The settings DDPG fixes (one critic, no delay or smoothing) are valid TD3 ones.
        self.to_td3().validate_as(Keys("ddpg"))
    }

    /// The TD3 configuration that is DDPG.
    pub fn to_td3(&self) -> Td3Config {
        Td3Config {
            learning_rate: self.learning_rate,
            buffer_size: self.buffer_size,
            learning_starts: self.learning_starts,
            batch_size: self.batch_size,
            tau: self.tau,
            gamma: self.gamma,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            policy_delay: 1,
            target_policy_noise: 0.0,
            target_noise_clip: 0.0,
            n_critics: 1,
            noise_type: self.noise_type,
            noise_std: self.noise_std,
            hidden: self.hidden.clone(),
            threads: self.threads,
        }
    }
}

/// A TD3 (or DDPG) agent.
pub struct Td3 {
    pub cfg: Td3Config,
    /// `obs → hidden… → act_dim`; the action is `tanh` of its output.
    pub actor: Mlp<f32>,
    actor_target: Mlp<f32>,
    adam_actor: Adam<f32>,
    pub critics: Vec<Critic>,
    obs_dim: usize,
    act_dim: usize,
    /// The threads an update runs on (`None`: this one), from `cfg.threads`.
    pub(crate) team: Option<std::sync::Arc<trustrl_nn::Team>>,
}

/// Diagnostics of one training phase.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Td3Stats {
    pub timesteps: u64,
    pub actor_loss: f64,
    pub critic_loss: f64,
    pub episode_return: f64,
    pub episode_cost: f64,
    pub episodes: usize,
    pub gradient_steps: usize,
    pub update_seconds: f64,
    pub update_flops: f64,
}

impl Td3 {
    pub fn new(cfg: Td3Config, obs_dim: usize, act_dim: usize, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let actor = crate::nets::relu_default(obs_dim, &cfg.hidden, act_dim, &mut rng)?;
        let mut critics = (0..cfg.n_critics)
            .map(|_| Critic::new(obs_dim, act_dim, &cfg.hidden, cfg.learning_rate, cfg.batch_size, &mut rng))
            .collect::<Result<Vec<_>, _>>()?;
        let team = crate::nets::team(cfg.threads)?;
        for c in &mut critics {
            c.set_team(team.clone());
        }
        Ok(Td3 {
            team,
            adam_actor: Adam::new(actor.num_params(), cfg.learning_rate),
            actor_target: actor.clone(),
            actor,
            critics,
            cfg,
            obs_dim,
            act_dim,
        })
    }
    /// The deterministic `[-1, 1]` action for one observation.
    pub fn act(&self, ws: &mut Workspace<f32>, obs: &[f32], out: &mut [f32]) -> Result<(), LearnError> {
        let y = self.actor.forward(ws, obs)?;
        out.iter_mut().zip(y).for_each(|(o, &m)| *o = m.tanh());
        Ok(())
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f32("actor", &self.actor.params);
        ck.put_f32("actor_target", &self.actor_target.params);
        put_adam(ck, "adam_actor", &self.adam_actor);
        for (j, c) in self.critics.iter().enumerate() {
            c.save(ck, &format!("critic{j}"));
        }
        Ok(())
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("actor", &mut self.actor.params)?;
        ck.load_f32("actor_target", &mut self.actor_target.params)?;
        load_adam(ck, "adam_actor", &mut self.adam_actor)?;
        for (j, c) in self.critics.iter_mut().enumerate() {
            c.load(ck, &format!("critic{j}"))?;
        }
        Ok(())
    }
}

struct Scratch {
    ws_pi: Workspace<f32>,
    ws_t: Workspace<f32>,
    ws1: Workspace<f32>,
    idx: Vec<usize>,
    obs: Vec<f32>,
    act: Vec<f32>,
    next: Vec<f32>,
    a_pi: Vec<f32>,
    a_next: Vec<f32>,
    x: Vec<f32>,
    x_pi: Vec<f32>,
    x_next: Vec<f32>,
    y: Vec<f32>,
    d_out: Vec<f32>,
    grads: Vec<f32>,
    unit: Vec<f32>,
}

/// A TD3 / DDPG training run in progress.
pub struct Td3Run {
    pub agent: Td3,
    pub collector: Collector,
    rng: rand_pcg::Pcg64Mcg,
    noise: Noise,
    updates: u64,
    s: Scratch,
}

impl Td3Run {
    pub fn new(agent: Td3, env: &EnvMaker, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let collector = Collector::new(env, agent.cfg.buffer_size, total_timesteps, seed)?;
        let (d, a, b) = (agent.obs_dim, agent.act_dim, agent.cfg.batch_size);
        if collector.obs_dim() != d || collector.act_dim() != a {
            return Err(LearnError::Config(format!("{}: spaces do not match the agent", env.config())));
        }
        let team = agent.team.clone();
        let with_team = |mut ws: Workspace<f32>| {
            ws.set_team(team.clone());
            ws
        };
        let s = Scratch {
            ws_pi: with_team(agent.actor.workspace(b)),
            ws_t: with_team(agent.actor.workspace(b)),
            ws1: agent.actor.workspace(1),
            idx: vec![0; b],
            obs: vec![0.0; b * d],
            act: vec![0.0; b * a],
            next: vec![0.0; b * d],
            a_pi: vec![0.0; b * a],
            a_next: vec![0.0; b * a],
            x: vec![0.0; b * (d + a)],
            x_pi: vec![0.0; b * (d + a)],
            x_next: vec![0.0; b * (d + a)],
            y: vec![0.0; b],
            d_out: vec![0.0; b * a],
            grads: vec![0.0; agent.actor.num_params()],
            unit: vec![0.0; a],
        };
        let noise = Noise::new(agent.cfg.noise_type, agent.cfg.noise_std, a);
        Ok(Td3Run { agent, collector, rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x7D3), noise, updates: 0, s })
    }
    pub fn finished(&self) -> bool {
        self.collector.finished()
    }
    /// Fills the replay buffer with `n` uniformly random transitions (benchmarks).
    pub fn fill_random(&mut self, n: usize) -> Result<(), LearnError> {
        self.collector.fill_random(&mut self.rng, n)
    }
    /// Runs `n` gradient steps on the current buffer (benchmarks); returns their floating-point work.
    pub fn train_steps(&mut self, n: usize) -> Result<f64, LearnError> {
        let mut stats = Default::default();
        let mut flops = 0.0;
        for _ in 0..n {
            self.gradient_step(&mut stats)?;
            flops += self.step_flops(1.0 / self.agent.cfg.policy_delay as f64);
        }
        Ok(flops)
    }

    pub fn timesteps(&self) -> u64 {
        self.collector.t
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.agent.save(ck)?;
        self.collector.save(ck)?;
        ck.put_json("td3_run", &(&self.rng, &self.noise, self.updates))
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        self.agent.load(ck)?;
        self.collector.load(ck)?;
        (self.rng, self.noise, self.updates) = ck.json("td3_run")?;
        Ok(())
    }

    /// Steps the environment to the next multiple of `train_freq` (or the end), then trains if
    /// learning has started.
    pub fn iterate(&mut self) -> Result<Option<Td3Stats>, LearnError> {
        let c = self.agent.cfg.clone();
        loop {
            if self.collector.t < c.learning_starts {
                Collector::random_action(&mut self.rng, &mut self.s.unit);
            } else {
                self.agent.act(&mut self.s.ws1, &self.collector.obs, &mut self.s.unit)?;
                self.noise.perturb(&mut self.rng, &mut self.s.unit);
            }
            if self.collector.step(&self.s.unit)? {
                self.noise.reset();
            }
            if self.collector.t.is_multiple_of(c.train_freq) || self.collector.finished() {
                break;
            }
        }
        let t = self.collector.t;
        if !t.is_multiple_of(c.train_freq) || t <= c.learning_starts {
            return Ok(None);
        }
        let t_update = std::time::Instant::now();
        let mut stats = Td3Stats { timesteps: t, gradient_steps: c.gradient_steps, ..Default::default() };
        let mut actor_steps = 0usize;
        for _ in 0..c.gradient_steps {
            actor_steps += usize::from(self.gradient_step(&mut stats)?);
        }
        stats.critic_loss /= c.gradient_steps.max(1) as f64;
        stats.actor_loss = if actor_steps == 0 { f64::NAN } else { stats.actor_loss / actor_steps as f64 };
        (stats.episode_return, stats.episode_cost, stats.episodes) = self.collector.take_finished();
        stats.update_seconds = t_update.elapsed().as_secs_f64();
        stats.update_flops =
            c.gradient_steps as f64 * self.step_flops(actor_steps as f64 / c.gradient_steps.max(1) as f64);
        Ok(Some(stats))
    }

    /// Floating-point work of a gradient step, with the actor updated in a fraction `actor` of them.
    fn step_flops(&self, actor: f64) -> f64 {
        let b = self.agent.cfg.batch_size;
        let critics: f64 = self.agent.critics.iter().map(|cr| cr.net.train_flops(b) + cr.net.forward_flops(b)).sum();
        let target_actor = self.agent.actor.forward_flops(b);
        let actor_step = self.agent.actor.train_flops(b) + 2.0 * self.agent.critics[0].net.forward_flops(b);
        critics + target_actor + actor * actor_step
    }

    /// One gradient step; returns whether the actor (and targets) were updated.
    fn gradient_step(&mut self, stats: &mut Td3Stats) -> Result<bool, LearnError> {
        let agent = &mut self.agent;
        let s = &mut self.s;
        let c = &agent.cfg;
        let (d, a, b) = (agent.obs_dim, agent.act_dim, c.batch_size);
        let buf = &self.collector.buf;
        buf.sample(&mut self.rng, &mut s.idx);
        buf.gather(&s.idx, &mut s.obs, &mut s.act, &mut s.next);
        self.updates += 1;
        let policy_step = self.updates.is_multiple_of(c.policy_delay as u64);
        let team = agent.team.as_deref();
        // The target actor on s' and, on a policy step, the actor on s (its weights are those
        // before this step's critic update either way), side by side.
        let (actor, actor_target) = (&agent.actor, &agent.actor_target);
        let (next, pi) = trustrl_nn::join(
            team.filter(|_| policy_step),
            || actor_target.forward(&mut s.ws_t, &s.next).map(|_| ()),
            || if policy_step { actor.forward(&mut s.ws_pi, &s.obs).map(|_| ()) } else { Ok(()) },
        );
        next?;
        pi?;
        // 1–2. Smoothed target actions and clipped double-Q targets.
        let y_next = s.ws_t.output();
        let (sig, clip) = (c.target_policy_noise, c.target_noise_clip as f32);
        for (an, &yn) in s.a_next.iter_mut().zip(y_next) {
            let noise =
                if clip > 0.0 { ((sig * trustrl_nn::normal(&mut self.rng)) as f32).clamp(-clip, clip) } else { 0.0 };
            *an = (yn.tanh() + noise).clamp(-1.0, 1.0);
        }
        critic_input(&s.next, &s.a_next, d, a, &mut s.x_next);
        critic_input(&s.obs, &s.act, d, a, &mut s.x);
        let x_next = &s.x_next;
        for_each_critic(&mut agent.critics, team, |cr| cr.target_q(x_next))?;
        for j in 0..b {
            let q_min = agent.critics.iter().map(|cr| cr.q_next[j]).fold(f32::INFINITY, f32::min);
            let (r, term) = buf.reward_terminated(s.idx[j]);
            s.y[j] = r + if term { 0.0 } else { c.gamma as f32 * q_min };
        }
        // 3. Critics: (Q_j − y)², summed over critics as SB3.
        let (x, y) = (&s.x, &s.y);
        for_each_critic(&mut agent.critics, team, |cr| cr.update(x, y, 1.0))?;
        stats.critic_loss += agent.critics.iter().map(|cr| cr.loss).sum::<f64>();
        if !policy_step {
            return Ok(false);
        }
        // 4. Actor: −mean Q_1(s, tanh(μ(s))), through the critic's input gradient.
        let y_pi = s.ws_pi.output();
        s.a_pi.iter_mut().zip(y_pi).for_each(|(ap, &v)| *ap = v.tanh());
        critic_input(&s.obs, &s.a_pi, d, a, &mut s.x_pi);
        let q1 = &mut agent.critics[0];
        q1.q_and_input_grad(&s.x_pi)?;
        stats.actor_loss += -q1.q_pi[..b].iter().map(|&q| q as f64).sum::<f64>() / b as f64;
        for j in 0..b {
            for i in 0..a {
                let ap = s.a_pi[j * a + i];
                s.d_out[j * a + i] = -q1.dq_dx[j * (d + a) + d + i] / b as f32 * (1.0 - ap * ap);
            }
        }
        agent.actor.backward(&mut s.ws_pi, &s.d_out, Some(&mut s.grads), None)?;
        agent.adam_actor.step_on(team, &mut agent.actor.params, &s.grads);
        // Each critic's target on the thread that updated it, where its weights are cached.
        for_each_critic(&mut agent.critics, team, |cr| {
            cr.polyak(c.tau);
            Ok(())
        })?;
        polyak_update(&mut agent.actor_target.params, &agent.actor.params, c.tau);
        Ok(true)
    }
}
impl Learner for Td3Run {
    forward_learner!(collector.stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[free("actor_loss"), guarded("critic_loss")];
        C
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        let Some(s) = self.iterate()? else { return Ok(None) };
        // The actor loss is NaN in phases without a delayed policy update.
        if s.actor_loss.is_infinite() {
            return Err(LearnError::Diverged { quantity: "actor_loss".into(), step: s.timesteps });
        }
        Ok(Some(Report {
            episodes: Finished { mean_return: s.episode_return, mean_cost: s.episode_cost, count: s.episodes },
            values: vec![s.actor_loss, s.critic_loss],
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds,
            update_flops: s.update_flops,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        self.collector.total_timesteps
    }
    fn greedy(&self) -> Greedy<'_> {
        tanh_policy(self.agent.actor.clone(), &self.collector.scale)
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        crate::offpolicy::nonfinite_actor_critics(&self.agent.actor.params, &self.agent.critics, [])
    }
}
