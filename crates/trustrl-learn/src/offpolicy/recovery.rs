//! Recovery RL (Thananjeyan et al., RA-L 2021, "Recovery RL: Safe Reinforcement Learning with
//! Learned Recovery Zones", arXiv 2010.15920; code abalakrishna123/recovery-rl), model-free
//! variant: a task policy (this crate's SAC) proposes `a_task`; when the safety critic says
//! `Q_risk(s, a_task) > ε_risk` a recovery policy's action is executed instead.
//!
//! - The safety critic ([`SafetyCritic`]) pre-trains on the offline constraint data
//!   (`risk.offline_data`, `risk.pretrain_steps` steps, with the untrained task policy giving `a'`)
//!   before the first environment step, then takes one step per environment step after
//!   `sac.learning_starts`, on the recovery buffer: the offline data plus every online transition
//!   with the EXECUTED action and the cost. Its `a'` is always the task policy's
//!   (`experiment.py:292-295,411-414`).
//! - The recovery policy ([`RecoveryPolicy`], `model.py` `StochasticPolicy`): a ReLU MLP for the
//!   mean `tanh(·)` and a state-independent learnable log-std (initialized to `recovery.std_init`
//!   in the environment's units), trained on the same batch states with the loss
//!   `mean max(Q1, Q2)(s, μ(s) + σ ε)` (reparameterized, no entropy term), Adam.
//!   Training samples; evaluation uses the mean.
//! - The switch (`experiment.py:546-577`) also applies during SAC's random warm-up and in
//!   evaluation. The task buffer stores the PROPOSED action with the environment's reward
//!   (action relabeling). A recovery step counts as an intervention of the run (`interventions`
//!   in `metrics.csv` / `summary.json` = steps the recovery policy acted). The critic's and
//!   recovery policy's steps (the offline pre-training included) count in the run's
//!   `update_seconds` and `update_gflops` beside SAC's.
//!
//! Departures from the code: actions are in `[-1, 1]` (the policies' units, mapped affinely to the
//! environment's bounds), so the recovery mean's `tanh(·)·scale` is `tanh(·)` and its std is the
//! configured one divided by the half-range; the online updates wait for `sac.learning_starts`
//! where the code starts them once the recovery buffer holds a batch (which the offline data
//! already does); SAC's update follows the environment step where the code's precedes it.
//! The deployed policy (task actor + switch + recovery mean) is not one network, so the run
//! evaluates it but exports no `policy.json`.

use crate::collect::Finished;
use crate::config::{Keys, LEARNING_RATE, POSITIVE};
use crate::distributions::{SquashedGaussian, SquashedSample};
use crate::offpolicy::sac::{Sac, SacRun, StepHook};
use crate::offpolicy::safety_critic::{risk_of, RiskBuffer, SafetyCritic};
use crate::offpolicy::{critic_input, ActionScale, Collector, Critic};
use crate::policy::Actor;
use crate::runner::checkpoint::{load_adam, put_adam, Checkpoint};
use crate::runner::{free, guarded, Column, Greedy, Learner, Report};
use crate::LearnError;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use trustrl_env::{ActionRef, EnvMaker};
use trustrl_nn::{Adam, Mlp, Workspace};

/// The recovery policy's settings: the `[recovery]` section (Recovery RL's code's defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryConfig {
    /// Hidden widths (ReLU) of the mean network, capped as
    /// [`crate::offpolicy::sac::SacConfig::hidden`]; default [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate of the mean network and log-std, > 0 (finite); default 3e-4.
    pub learning_rate: f64,
    /// Initial standard deviation of the recovery actions, in the environment's action units (the
    /// code's absolute 0.1, not scaled by the action bound), in (0, 1e6]; default 0.1.
    pub std_init: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        RecoveryConfig { hidden: vec![256, 256], learning_rate: 3e-4, std_init: 0.1 }
    }
}

impl RecoveryConfig {
    /// Checks every setting; errors name the key (`recovery.std_init`). `batch` is the safety
    /// critic's batch size (the recovery policy trains on its batches).
    pub fn validate(&self, batch: usize) -> Result<(), LearnError> {
        let k = Keys("recovery");
        k.network("hidden", &self.hidden, "risk.batch_size", batch as u64)?;
        k.float("learning_rate", self.learning_rate, LEARNING_RATE)?;
        k.float("std_init", self.std_init, POSITIVE)
    }
}

/// The lower clamp of the log-std (`model.py`'s `log 1e-6`).
const LOG_STD_MIN: f32 = -13.815_511;

/// The model-free recovery policy `π_rec(s) = tanh(f(s)) + σ ε` (actions in `[-1, 1]` units,
/// unclipped: the environment clips).
pub struct RecoveryPolicy {
    pub net: Mlp<f32>,
    /// State-independent, in `[-1, 1]` units.
    pub log_std: Vec<f32>,
    adam: Adam<f32>,
    adam_std: Adam<f32>,
    ws: Workspace<f32>,
    ws1: Workspace<f32>,
    obs: Vec<f32>,
    eps: Vec<f32>,
    tanh: Vec<f32>,
    act: Vec<f32>,
    x_pi: Vec<f32>,
    risk: Vec<f32>,
    d_act: Vec<f32>,
    d_out: Vec<f32>,
    grads: Vec<f32>,
    /// Mean risk of its actions on the last batch (its loss).
    pub loss: f64,
}

impl RecoveryPolicy {
    pub fn new(
        cfg: &RecoveryConfig,
        scale: &ActionScale,
        obs_dim: usize,
        batch: usize,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x00EC_0E11);
        let a = scale.dim();
        let net = crate::nets::relu_default(obs_dim, &cfg.hidden, a, &mut rng)?;
        let log_std =
            (0..a).map(|i| (cfg.std_init / (0.5 * (scale.high[i] - scale.low[i])) as f64).ln() as f32).collect();
        Ok(RecoveryPolicy {
            adam: Adam::new(net.num_params(), cfg.learning_rate),
            adam_std: Adam::new(a, cfg.learning_rate),
            ws: net.workspace(batch),
            ws1: net.workspace(1),
            obs: vec![0.0; batch * obs_dim],
            eps: vec![0.0; batch * a],
            tanh: vec![0.0; batch * a],
            act: vec![0.0; batch * a],
            x_pi: vec![0.0; batch * (obs_dim + a)],
            risk: vec![0.0; batch],
            d_act: vec![0.0; batch * a],
            d_out: vec![0.0; batch * a],
            grads: vec![0.0; net.num_params()],
            log_std,
            net,
            loss: f64::NAN,
        })
    }
    /// A sampled action (training: `mean + σ ε`) or, with no `rng`, the mean (evaluation).
    pub fn act(
        &mut self,
        obs: &[f32],
        rng: Option<&mut rand_pcg::Pcg64Mcg>,
        out: &mut [f32],
    ) -> Result<(), LearnError> {
        mean_action(&self.net, &mut self.ws1, obs, out)?;
        if let Some(rng) = rng {
            for (o, &ls) in out.iter_mut().zip(&self.log_std) {
                *o += ls.exp() * trustrl_nn::normal(rng) as f32;
            }
        }
        Ok(())
    }
    /// One Adam step on `mean_j risk(s_j, π_rec(s_j))` over the states `obs` (a full batch).
    pub fn update(
        &mut self,
        critic: &mut SafetyCritic,
        obs: &[f32],
        rng: &mut rand_pcg::Pcg64Mcg,
    ) -> Result<(), LearnError> {
        let (d, a) = (critic.obs_dim(), critic.act_dim());
        let b = obs.len() / d;
        self.obs[..obs.len()].copy_from_slice(obs);
        let out = self.net.forward(&mut self.ws, &self.obs[..b * d])?;
        for (j, (t, &o)) in self.tanh.iter_mut().zip(out).enumerate() {
            *t = o.tanh();
            self.eps[j] = trustrl_nn::normal(rng) as f32;
        }
        for (j, act) in self.act[..b * a].iter_mut().enumerate() {
            *act = self.tanh[j] + self.log_std[j % a].exp() * self.eps[j];
        }
        critic_input(&self.obs, &self.act, d, a, &mut self.x_pi);
        critic.risk_and_action_grad(&self.x_pi[..b * (d + a)], &mut self.risk[..b], &mut self.d_act[..b * a])?;
        self.loss = self.risk[..b].iter().map(|&r| r as f64).sum::<f64>() / b as f64;
        let inv_b = 1.0 / b as f32;
        let mut d_log_std = vec![0.0f32; a];
        for j in 0..b * a {
            let g = self.d_act[j] * inv_b;
            self.d_out[j] = g * (1.0 - self.tanh[j] * self.tanh[j]);
            d_log_std[j % a] += g * self.log_std[j % a].exp() * self.eps[j];
        }
        self.net.backward(&mut self.ws, &self.d_out[..b * a], Some(&mut self.grads), None)?;
        self.adam.step(&mut self.net.params, &self.grads);
        self.adam_std.step(&mut self.log_std, &d_log_std);
        self.log_std.iter_mut().for_each(|l| *l = l.max(LOG_STD_MIN));
        Ok(())
    }
    fn save(&self, ck: &mut Checkpoint) {
        ck.put_f32("recovery.net", &self.net.params);
        ck.put_f32("recovery.log_std", &self.log_std);
        put_adam(ck, "recovery.adam", &self.adam);
        put_adam(ck, "recovery.adam_std", &self.adam_std);
    }
    fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("recovery.net", &mut self.net.params)?;
        ck.load_f32("recovery.log_std", &mut self.log_std)?;
        load_adam(ck, "recovery.adam", &mut self.adam)?;
        load_adam(ck, "recovery.adam_std", &mut self.adam_std)
    }
}

/// `tanh(net(obs))` for one observation.
fn mean_action(net: &Mlp<f32>, ws: &mut Workspace<f32>, obs: &[f32], out: &mut [f32]) -> Result<(), LearnError> {
    let y = net.forward(ws, obs)?;
    out.iter_mut().zip(y).for_each(|(o, &m)| *o = m.tanh());
    Ok(())
}

/// `a' ~ π_task(s')` for rows of `next` (the safety critic's target actions), SAC's squashed sample.
fn sac_sample(
    sac: &Sac,
    ws: &mut Workspace<f32>,
    smp: &mut SquashedSample<f32>,
    next: &[f32],
    out: &mut [f32],
    rng: &mut rand_pcg::Pcg64Mcg,
) -> Result<(), LearnError> {
    let a = smp.action.len();
    let y = sac.actor.forward(ws, next)?;
    for (row, o) in y.chunks_exact(2 * a).zip(out.chunks_exact_mut(a)) {
        smp.eps.iter_mut().for_each(|e| *e = trustrl_nn::normal(rng) as f32);
        let eps = std::mem::take(&mut smp.eps);
        SquashedGaussian::forward(&row[..a], &row[a..], &eps, smp);
        smp.eps = eps;
        o.copy_from_slice(&smp.action);
    }
    Ok(())
}

/// What Recovery RL adds to a SAC run: the safety critic, the recovery policy and buffer, the
/// switch ([`StepHook`]).
pub struct Recovery {
    pub critic: SafetyCritic,
    pub policy: RecoveryPolicy,
    pub buf: RiskBuffer,
    rng: rand_pcg::Pcg64Mcg,
    /// The offline dataset's digest (a resume under another dataset is refused).
    digest: u64,
    pretrained: bool,
    learning_starts: u64,
    ws_next: Workspace<f32>,
    smp: SquashedSample<f32>,
    batch_obs: Vec<f32>,
    obs: Vec<f32>,
    /// Recovery steps since the last report, and the critic's and policy's losses summed over them.
    recoveries: u64,
    risk_loss: f64,
    recovery_loss: f64,
    updates: u64,
    /// Wall-clock and floating-point work of the critic's and recovery policy's steps since the
    /// last report (added to SAC's in the run's `update_seconds` / `update_gflops`; timing, so
    /// not checkpointed).
    train_seconds: f64,
    train_flops: f64,
}

#[derive(Serialize, Deserialize)]
struct RecoveryState {
    rng: rand_pcg::Pcg64Mcg,
    digest: u64,
    pretrained: bool,
    recoveries: u64,
    risk_loss: f64,
    recovery_loss: f64,
    updates: u64,
}

impl Recovery {
    /// One safety-critic step (a' from the task policy) and one recovery-policy step on its batch.
    fn train_step(&mut self, sac: &Sac) -> Result<(), LearnError> {
        let start = std::time::Instant::now();
        let (ws, smp) = (&mut self.ws_next, &mut self.smp);
        let mut next = |s: &[f32], out: &mut [f32], rng: &mut rand_pcg::Pcg64Mcg| sac_sample(sac, ws, smp, s, out, rng);
        self.critic.update(&self.buf, &mut self.rng, &mut next)?;
        self.batch_obs.copy_from_slice(self.critic.batch_obs());
        self.policy.update(&mut self.critic, &self.batch_obs, &mut self.rng)?;
        let b = self.critic.cfg.batch_size;
        self.train_flops += self.critic.update_flops()
            + sac.actor.forward_flops(b)
            + self.critic.action_grad_flops(b)
            + self.policy.net.train_flops(b);
        self.train_seconds += start.elapsed().as_secs_f64();
        Ok(())
    }
    /// The offline pre-training (once, before the first step).
    fn pretrain(&mut self, sac: &Sac) -> Result<(), LearnError> {
        for _ in 0..self.critic.cfg.pretrain_steps {
            self.train_step(sac)?;
        }
        self.pretrained = true;
        Ok(())
    }
}

impl StepHook for Recovery {
    fn choose(&mut self, sac: &Sac, obs: &[f32], proposed: &[f32], executed: &mut [f32]) -> Result<bool, LearnError> {
        if !self.pretrained {
            self.pretrain(sac)?;
        }
        self.obs.copy_from_slice(obs);
        if !self.critic.unsafe_action(obs, proposed)? {
            return Ok(false);
        }
        self.policy.act(obs, Some(&mut self.rng), executed)?;
        self.recoveries += 1;
        Ok(true)
    }
    fn observed(&mut self, sac: &Sac, collector: &Collector, executed: &[f32]) -> Result<(), LearnError> {
        let st = &collector.stepper;
        let (cost, term) = (st.costs()[0] as f32, st.flags(0).terminated);
        self.buf.push(&self.obs, executed, cost, st.next_obs(0), term)?;
        if collector.t > self.learning_starts {
            self.train_step(sac)?;
            self.updates += 1;
            self.risk_loss += self.critic.loss;
            self.recovery_loss += self.policy.loss;
        }
        Ok(())
    }
}

/// A Recovery RL run: SAC with the [`Recovery`] hook.
pub struct RecoveryRun {
    pub sac: SacRun,
    pub recovery: Recovery,
}

impl RecoveryRun {
    /// Builds the run on `env`: `sac` the task agent, `data` the offline dataset (checked against
    /// the environment's id and widths).
    pub fn new(
        sac: Sac,
        critic: SafetyCritic,
        cfg: &RecoveryConfig,
        data: &crate::offline::Dataset,
        env: &EnvMaker,
        total_timesteps: u64,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let learning_starts = sac.cfg.learning_starts;
        let sac = SacRun::new(sac, env, total_timesteps, seed)?;
        let (d, a) = (sac.collector.obs_dim(), sac.collector.act_dim());
        data.check("risk.offline_data", &env.config().id, d, a)?;
        if (critic.obs_dim(), critic.act_dim()) != (d, a) {
            return Err(LearnError::Config(format!("{}: spaces do not match the safety critic", env.config())));
        }
        let scale = sac.collector.scale.clone();
        let b = critic.cfg.batch_size;
        cfg.validate(b)?;
        let extra = usize::try_from(total_timesteps).unwrap_or(usize::MAX);
        let buf = RiskBuffer::from_dataset(data, &scale, extra)?;
        if buf.is_empty() && critic.cfg.pretrain_steps > 0 {
            return Err(LearnError::Config("risk.offline_data: the dataset holds no transitions".into()));
        }
        let smp = SquashedSample::zeros(a);
        let recovery = Recovery {
            policy: RecoveryPolicy::new(cfg, &scale, d, b, seed)?,
            ws_next: sac.agent.actor.workspace(b),
            smp,
            batch_obs: vec![0.0; b * d],
            obs: vec![0.0; d],
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x0EC0_7E11),
            digest: data.digest(),
            pretrained: false,
            learning_starts,
            recoveries: 0,
            risk_loss: 0.0,
            recovery_loss: 0.0,
            updates: 0,
            train_seconds: 0.0,
            train_flops: 0.0,
            critic,
            buf,
        };
        Ok(RecoveryRun { sac, recovery })
    }
    pub fn finished(&self) -> bool {
        self.sac.finished()
    }
    pub fn timesteps(&self) -> u64 {
        self.sac.timesteps()
    }
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.sac.save(ck)?;
        let r = &self.recovery;
        r.critic.save(ck)?;
        r.policy.save(ck);
        r.buf.save(ck, "risk_replay");
        ck.put_json(
            "recovery_state",
            &RecoveryState {
                rng: r.rng.clone(),
                digest: r.digest,
                pretrained: r.pretrained,
                recoveries: r.recoveries,
                risk_loss: r.risk_loss,
                recovery_loss: r.recovery_loss,
                updates: r.updates,
            },
        )
    }
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let st: RecoveryState = ck.json("recovery_state")?;
        let r = &mut self.recovery;
        if st.digest != r.digest {
            return Err(LearnError::Config(format!(
                "risk.offline_data: the dataset is not the one this run was trained on (digest {:016x}, the checkpoint's \
                 {:016x}); resume with the original file, or start a fresh run",
                r.digest, st.digest
            )));
        }
        self.sac.load(ck)?;
        r.critic.load(ck)?;
        r.policy.load(ck)?;
        r.buf.load(ck, "risk_replay")?;
        (r.rng, r.pretrained, r.recoveries) = (st.rng, st.pretrained, st.recoveries);
        (r.risk_loss, r.recovery_loss, r.updates) = (st.risk_loss, st.recovery_loss, st.updates);
        Ok(())
    }
}

/// The deployed policy: the task actor's mean, replaced by the recovery mean where it is unsafe.
struct RecoveryGreedy<'a> {
    sac: &'a Sac,
    critics: &'a [Critic],
    eps_risk: f64,
    policy: &'a RecoveryPolicy,
    scale: &'a ActionScale,
    ws_task: Workspace<f32>,
    ws_rec: Workspace<f32>,
    ws_risk: Workspace<f32>,
    x: Vec<f32>,
    unit: Vec<f32>,
    out: Vec<f32>,
}

impl Actor for RecoveryGreedy<'_> {
    fn act(&mut self, obs: &[f32]) -> Result<ActionRef<'_>, LearnError> {
        self.sac.act(&mut self.ws_task, obs, &mut self.unit)?;
        if risk_of(self.critics, &mut self.ws_risk, &mut self.x, obs, &self.unit)? as f64 > self.eps_risk {
            mean_action(&self.policy.net, &mut self.ws_rec, obs, &mut self.unit)?;
        }
        self.scale.to_env(&self.unit, &mut self.out);
        Ok(ActionRef::Continuous(&self.out))
    }
}

impl Learner for RecoveryRun {
    crate::runner::forward_learner!(sac.collector.stepper);
    fn columns(&self) -> &'static [Column] {
        const C: &[Column] = &[
            guarded("actor_loss"),
            guarded("critic_loss"),
            guarded("ent_coef"),
            guarded("ent_coef_loss"),
            free("risk_loss"),
            free("recovery_loss"),
            free("recoveries"),
        ];
        C
    }
    fn advance(&mut self) -> Result<Option<Report>, LearnError> {
        let Some(s) = self.sac.iterate_with(&mut self.recovery)? else { return Ok(None) };
        let r = &mut self.recovery;
        let n = r.updates.max(1) as f64;
        let (risk_loss, recovery_loss) =
            if r.updates == 0 { (f64::NAN, f64::NAN) } else { (r.risk_loss / n, r.recovery_loss / n) };
        let recoveries = r.recoveries as f64;
        (r.recoveries, r.risk_loss, r.recovery_loss, r.updates) = (0, 0.0, 0.0, 0);
        let (train_seconds, train_flops) = (std::mem::take(&mut r.train_seconds), std::mem::take(&mut r.train_flops));
        Ok(Some(Report {
            episodes: Finished { mean_return: s.episode_return, mean_cost: s.episode_cost, count: s.episodes },
            values: vec![
                s.actor_loss,
                s.critic_loss,
                s.ent_coef,
                s.ent_coef_loss,
                risk_loss,
                recovery_loss,
                recoveries,
            ],
            gradient_steps: s.gradient_steps,
            update_seconds: s.update_seconds + train_seconds,
            update_flops: s.update_flops + train_flops,
        }))
    }
    fn planned_timesteps(&self) -> u64 {
        self.sac.collector.total_timesteps
    }
    fn greedy(&self) -> Greedy<'_> {
        let (sac, r) = (&self.sac.agent, &self.recovery);
        let a = self.sac.collector.act_dim();
        let (ws_risk, x) = r.critic.workspace();
        Greedy::Actor(Box::new(RecoveryGreedy {
            sac,
            critics: &r.critic.critics,
            eps_risk: r.critic.cfg.eps_risk,
            policy: &r.policy,
            scale: &self.sac.collector.scale,
            ws_task: sac.actor.workspace(1),
            ws_rec: r.policy.net.workspace(1),
            ws_risk,
            x,
            unit: vec![0.0; a],
            out: vec![0.0; a],
        }))
    }
    fn nonfinite_parameter(&self) -> Option<&'static str> {
        let r = &self.recovery;
        self.sac.nonfinite_parameter().or_else(|| r.critic.nonfinite()).or_else(|| {
            crate::runner::nonfinite([
                ("recovery policy parameters", &r.policy.net.params[..]),
                ("recovery policy log-std", &r.policy.log_std[..]),
            ])
        })
    }
}
