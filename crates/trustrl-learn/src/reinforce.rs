//! REINFORCE with a learned baseline (Williams 1992; Sutton & Barto 2018, §13.4): Monte-Carlo
//! returns of whole episodes, policy gradient `(G_t − V(s_t))·∇log π(a_t|s_t)`, and a value network
//! fitted to `G_t` as the baseline.
//!
//! Episodes cut by a time limit are completed with the baseline: the return of their last step
//! bootstraps from `V(final_obs)`, terminated ones do not.

use crate::checkpoint::{load_adam, put_adam, Checkpoint};
use crate::config::{Keys, MAX_PER_UNIT, NON_NEGATIVE, POSITIVE, UNIT};
use crate::distributions::Categorical;
use crate::LearnError;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use trustrl_env::{make, ActionRef, DynEnv};
use trustrl_nn::{clip_grad_norm, Activation, Adam, Mlp, Workspace};

/// REINFORCE hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReinforceConfig {
    /// Episodes per update, in [1, 10,000]; default 8.
    pub episodes_per_update: usize,
    /// Discount, in [0, 1]; default 0.99.
    pub gamma: f64,
    /// Policy learning rate (Adam), in (0, 1e6]; default 1e-3.
    pub learning_rate: f64,
    /// Baseline learning rate (Adam), in (0, 1e6]; default 1e-3.
    pub baseline_learning_rate: f64,
    /// Entropy bonus, in [0, 1e6]; default 0.
    pub ent_coef: f64,
    /// Normalize the advantages of each update; default true.
    pub normalize_advantage: bool,
    /// Global gradient-norm clip per network, in (0, 1e6]; default 0.5.
    pub max_grad_norm: f64,
    /// Hidden widths of policy and baseline (tanh), capped as [`crate::ppo::PpoConfig::hidden`];
    /// default [64, 64].
    pub hidden: Vec<usize>,
}

impl Default for ReinforceConfig {
    fn default() -> Self {
        ReinforceConfig {
            episodes_per_update: 8,
            gamma: 0.99,
            learning_rate: 1e-3,
            baseline_learning_rate: 1e-3,
            ent_coef: 0.0,
            normalize_advantage: true,
            max_grad_norm: 0.5,
            hidden: vec![64, 64],
        }
    }
}

impl ReinforceConfig {
    /// Checks every setting; errors name the key (`reinforce.gamma`).
    pub fn validate(&self) -> Result<(), LearnError> {
        let k = Keys("reinforce");
        k.int("episodes_per_update", self.episodes_per_update as u64, 1..=MAX_PER_UNIT)?;
        k.float("gamma", self.gamma, UNIT)?;
        k.float("learning_rate", self.learning_rate, POSITIVE)?;
        k.float("baseline_learning_rate", self.baseline_learning_rate, POSITIVE)?;
        k.float("ent_coef", self.ent_coef, NON_NEGATIVE)?;
        k.float("max_grad_norm", self.max_grad_norm, POSITIVE)?;
        // A batch has at least one step per episode (its workspaces grow with the episodes' length).
        k.network("hidden", &self.hidden, "episodes_per_update", self.episodes_per_update as u64)
    }
}

/// A REINFORCE agent: policy (logits) and baseline (value) networks.
pub struct Reinforce {
    pub cfg: ReinforceConfig,
    pub policy: Mlp<f32>,
    pub baseline: Mlp<f32>,
    opt_pi: Adam<f32>,
    opt_v: Adam<f32>,
    obs_dim: usize,
    n_actions: usize,
}

/// Diagnostics of one update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReinforceStats {
    pub timesteps: u64,
    pub updates: usize,
    pub episode_return: f64,
    pub baseline_loss: f64,
    pub entropy: f64,
}

impl Reinforce {
    pub fn new(cfg: ReinforceConfig, obs_dim: usize, n_actions: usize, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let net = |out: usize, gain: f64, rng: &mut rand_pcg::Pcg64Mcg| -> Result<Mlp<f32>, LearnError> {
            let sizes = [vec![obs_dim], cfg.hidden.clone(), vec![out]].concat();
            let mut acts = vec![Activation::Tanh; sizes.len() - 2];
            acts.push(Activation::Identity);
            let mut m = Mlp::new(&sizes, &acts)?;
            let mut gains = vec![std::f64::consts::SQRT_2; sizes.len() - 2];
            gains.push(gain);
            m.init_orthogonal(&gains, rng);
            Ok(m)
        };
        let policy = net(n_actions, 0.01, &mut rng)?;
        let baseline = net(1, 1.0, &mut rng)?;
        let opt_pi = Adam::new(policy.num_params(), cfg.learning_rate);
        let opt_v = Adam::new(baseline.num_params(), cfg.baseline_learning_rate);
        Ok(Reinforce { cfg, policy, baseline, opt_pi, opt_v, obs_dim, n_actions })
    }

    /// The most probable action.
    pub fn act(&self, ws: &mut Workspace<f32>, obs: &[f32]) -> Result<usize, LearnError> {
        Ok(Categorical::mode(self.policy.forward(ws, obs)?))
    }

    /// Trains for at least `total_timesteps` steps (whole episodes); `on_update` sees every update.
    pub fn learn(
        &mut self,
        env_id: &str,
        total_timesteps: u64,
        seed: u64,
        mut on_update: impl FnMut(&ReinforceStats),
    ) -> Result<(), LearnError> {
        let mut run = ReinforceRun::new(self, env_id, total_timesteps, seed)?;
        while !run.finished() {
            on_update(&run.iterate()?);
        }
        Ok(())
    }

    /// Writes the agent: both networks and their Adam moments.
    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        ck.put_f32("policy", &self.policy.params);
        ck.put_f32("baseline", &self.baseline.params);
        put_adam(ck, "adam_policy", &self.opt_pi);
        put_adam(ck, "adam_baseline", &self.opt_v);
        Ok(())
    }

    /// Restores what [`Reinforce::save`] wrote, into an agent built with the same configuration.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        ck.load_f32("policy", &mut self.policy.params)?;
        ck.load_f32("baseline", &mut self.baseline.params)?;
        load_adam(ck, "adam_policy", &mut self.opt_pi)?;
        load_adam(ck, "adam_baseline", &mut self.opt_v)
    }
}

/// A REINFORCE training run in progress, advanced one update (batch of whole episodes) at a time.
pub struct ReinforceRun<'a> {
    pub agent: &'a mut Reinforce,
    env: Box<dyn DynEnv>,
    rng: rand_pcg::Pcg64Mcg,
    obs: Vec<f32>,
    t: u64,
    updates: usize,
    total_timesteps: u64,
    lp: Vec<f32>,
    ws1: Workspace<f32>,
    wsv1: Workspace<f32>,
    // Batch workspaces grow to the longest batch seen, then stay.
    ws_pi: Workspace<f32>,
    ws_v: Workspace<f32>,
}

#[derive(Serialize, Deserialize)]
struct ReinforceRunState {
    env: trustrl_env::Snapshot,
    rng: rand_pcg::Pcg64Mcg,
    obs: Vec<f32>,
    t: u64,
    updates: usize,
    total_timesteps: u64,
}

impl<'a> ReinforceRun<'a> {
    pub fn new(agent: &'a mut Reinforce, env_id: &str, total_timesteps: u64, seed: u64) -> Result<Self, LearnError> {
        let mut env = make(env_id)?;
        if env.action_space().as_discrete().map(|s| s.n) != Some(agent.n_actions)
            || env.observation_space().flat_dim() != agent.obs_dim
        {
            return Err(LearnError::Config(format!("{env_id}: spaces do not match the agent")));
        }
        let mut obs = vec![0.0f32; agent.obs_dim];
        env.reset_into(Some(seed), &mut obs)?;
        Ok(ReinforceRun {
            env,
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x2E1F),
            obs,
            t: 0,
            updates: 0,
            total_timesteps,
            lp: vec![0.0; agent.n_actions],
            ws1: agent.policy.workspace(1),
            wsv1: agent.baseline.workspace(1),
            ws_pi: agent.policy.workspace(1),
            ws_v: agent.baseline.workspace(1),
            agent,
        })
    }

    pub fn finished(&self) -> bool {
        self.t >= self.total_timesteps
    }
    pub fn timesteps(&self) -> u64 {
        self.t
    }

    pub fn save(&self, ck: &mut Checkpoint) -> Result<(), LearnError> {
        self.agent.save(ck)?;
        ck.put_json(
            "reinforce_run",
            &ReinforceRunState {
                env: self.env.snapshot()?,
                rng: self.rng.clone(),
                obs: self.obs.clone(),
                t: self.t,
                updates: self.updates,
                total_timesteps: self.total_timesteps,
            },
        )
    }

    pub fn load(&mut self, ck: &Checkpoint) -> Result<(), LearnError> {
        let st: ReinforceRunState = ck.json("reinforce_run")?;
        if st.total_timesteps != self.total_timesteps || st.obs.len() != self.obs.len() {
            return Err(LearnError::Config("checkpoint of a different REINFORCE run (steps or spaces differ)".into()));
        }
        self.agent.load(ck)?;
        self.env.restore(&st.env)?;
        (self.rng, self.obs, self.t, self.updates) = (st.rng, st.obs, st.t, st.updates);
        Ok(())
    }

    /// Collects `episodes_per_update` whole episodes and updates both networks on them.
    pub fn iterate(&mut self) -> Result<ReinforceStats, LearnError> {
        let agent = &mut *self.agent;
        let c = agent.cfg.clone();
        let na = agent.n_actions;
        let lp = &mut self.lp;
        // ---- collect whole episodes ----
        let (mut b_obs, mut b_act, mut b_ret) = (Vec::new(), Vec::new(), Vec::new());
        let mut returns = Vec::new();
        for _ in 0..c.episodes_per_update {
            let (start, mut rewards) = (b_act.len(), Vec::new());
            let mut bootstrap = 0.0f32;
            loop {
                b_obs.extend_from_slice(&self.obs);
                let logits = agent.policy.forward(&mut self.ws1, &self.obs)?;
                Categorical::log_probs(logits, lp);
                let a = Categorical::sample(lp, &mut self.rng);
                b_act.push(a);
                let tr = self.env.step_into(ActionRef::Discrete(a), &mut self.obs)?;
                self.t += 1;
                rewards.push(tr.reward as f32);
                if tr.terminated || tr.truncated {
                    if tr.truncated && !tr.terminated {
                        bootstrap = agent.baseline.forward(&mut self.wsv1, &self.obs)?[0];
                    }
                    returns.push(rewards.iter().map(|&r| r as f64).sum::<f64>());
                    self.env.reset_into(None, &mut self.obs)?;
                    break;
                }
            }
            // G_t = r_t + γ G_{t+1}, from the end of the episode.
            let mut g = bootstrap;
            let mut gs = vec![0.0f32; rewards.len()];
            for (k, &r) in rewards.iter().enumerate().rev() {
                g = r + c.gamma as f32 * g;
                gs[k] = g;
            }
            b_ret.extend_from_slice(&gs);
            debug_assert_eq!(b_ret.len(), b_act.len(), "episode {start}");
        }
        // ---- update both networks on the batch ----
        let n = b_act.len();
        if self.ws_pi.capacity() < n {
            (self.ws_pi, self.ws_v) =
                (agent.policy.workspace(n.next_power_of_two()), agent.baseline.workspace(n.next_power_of_two()));
        }
        let values = agent.baseline.forward(&mut self.ws_v, &b_obs)?.to_vec();
        let mut adv: Vec<f32> = b_ret.iter().zip(&values).map(|(g, v)| g - v).collect();
        if c.normalize_advantage && n > 1 {
            let mean = adv.iter().sum::<f32>() / n as f32;
            let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / (n - 1) as f32).sqrt() + 1e-8;
            adv.iter_mut().for_each(|a| *a = (*a - mean) / std);
        }
        let logits = agent.policy.forward(&mut self.ws_pi, &b_obs)?;
        let mut dlogits = vec![0.0f32; n * na];
        let mut ent = 0.0f64;
        for j in 0..n {
            Categorical::log_probs(&logits[j * na..(j + 1) * na], lp);
            ent += Categorical::entropy(lp) as f64;
            // loss = −mean(A·log π) − ent_coef·mean(H)
            Categorical::backward(
                lp,
                b_act[j],
                -adv[j] / n as f32,
                -(c.ent_coef as f32) / n as f32,
                &mut dlogits[j * na..(j + 1) * na],
            );
        }
        let mut g_pi = vec![0.0f32; agent.policy.num_params()];
        agent.policy.backward(&mut self.ws_pi, &dlogits, Some(&mut g_pi), None)?;
        clip_grad_norm(&mut g_pi, c.max_grad_norm);
        agent.opt_pi.step(&mut agent.policy.params, &g_pi);
        let dv: Vec<f32> = values.iter().zip(&b_ret).map(|(v, g)| 2.0 * (v - g) / n as f32).collect();
        let vloss = values.iter().zip(&b_ret).map(|(v, g)| ((v - g) as f64).powi(2)).sum::<f64>() / n as f64;
        let mut g_v = vec![0.0f32; agent.baseline.num_params()];
        agent.baseline.backward(&mut self.ws_v, &dv, Some(&mut g_v), None)?;
        clip_grad_norm(&mut g_v, c.max_grad_norm);
        agent.opt_v.step(&mut agent.baseline.params, &g_v);
        self.updates += 1;
        Ok(ReinforceStats {
            timesteps: self.t,
            updates: self.updates,
            episode_return: returns.iter().sum::<f64>() / returns.len() as f64,
            baseline_loss: vloss,
            entropy: ent / n as f64,
        })
    }
}
