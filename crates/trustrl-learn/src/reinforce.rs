//! REINFORCE with a learned baseline (Williams 1992; Sutton & Barto 2018, §13.4): Monte-Carlo
//! returns of whole episodes, policy gradient `(G_t − V(s_t))·∇log π(a_t|s_t)`, and a value network
//! fitted to `G_t` as the baseline.
//!
//! Episodes cut by a time limit are completed with the baseline: the return of their last step
//! bootstraps from `V(final_obs)`, terminated ones do not.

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
    /// Episodes per update; default 8.
    pub episodes_per_update: usize,
    /// Discount; default 0.99.
    pub gamma: f64,
    /// Policy learning rate (Adam); default 1e-3.
    pub learning_rate: f64,
    /// Baseline learning rate (Adam); default 1e-3.
    pub baseline_learning_rate: f64,
    /// Entropy bonus; default 0.
    pub ent_coef: f64,
    /// Normalize the advantages of each update; default true.
    pub normalize_advantage: bool,
    /// Global gradient-norm clip per network; default 0.5.
    pub max_grad_norm: f64,
    /// Hidden widths of policy and baseline (tanh); default [64, 64].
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
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |k: &str, why: &str| Err(LearnError::Config(format!("reinforce.{k}: {why}")));
        if self.episodes_per_update == 0 {
            return bad("episodes_per_update", "must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if self.learning_rate.is_nan() || self.learning_rate <= 0.0 {
            return bad("learning_rate", "must be positive");
        }
        if self.baseline_learning_rate.is_nan() || self.baseline_learning_rate <= 0.0 {
            return bad("baseline_learning_rate", "must be positive");
        }
        if self.hidden.contains(&0) {
            return bad("hidden", "widths must be positive");
        }
        Ok(())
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
        let c = self.cfg.clone();
        let (d, na) = (self.obs_dim, self.n_actions);
        let mut env = make(env_id)?;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x2E1F);
        let mut ws1 = self.policy.workspace(1);
        let mut wsv1 = self.baseline.workspace(1);
        let mut obs = vec![0.0f32; d];
        env.reset_into(Some(seed), &mut obs)?;
        let mut lp = vec![0.0f32; na];
        let (mut t, mut updates) = (0u64, 0usize);
        // Batch workspaces grow to the longest batch seen, then stay.
        let (mut ws_pi, mut ws_v) = (self.policy.workspace(1), self.baseline.workspace(1));
        while t < total_timesteps {
            // ---- collect whole episodes ----
            let (mut b_obs, mut b_act, mut b_ret) = (Vec::new(), Vec::new(), Vec::new());
            let mut returns = Vec::new();
            for _ in 0..c.episodes_per_update {
                let (start, mut rewards) = (b_act.len(), Vec::new());
                let mut bootstrap = 0.0f32;
                loop {
                    b_obs.extend_from_slice(&obs);
                    let logits = self.policy.forward(&mut ws1, &obs)?;
                    Categorical::log_probs(logits, &mut lp);
                    let a = Categorical::sample(&lp, &mut rng);
                    b_act.push(a);
                    let tr = env.step_into(ActionRef::Discrete(a), &mut obs)?;
                    t += 1;
                    rewards.push(tr.reward as f32);
                    if tr.terminated || tr.truncated {
                        if tr.truncated && !tr.terminated {
                            bootstrap = self.baseline.forward(&mut wsv1, &obs)?[0];
                        }
                        returns.push(rewards.iter().map(|&r| r as f64).sum::<f64>());
                        env.reset_into(None, &mut obs)?;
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
            if ws_pi.capacity() < n {
                (ws_pi, ws_v) =
                    (self.policy.workspace(n.next_power_of_two()), self.baseline.workspace(n.next_power_of_two()));
            }
            let values = self.baseline.forward(&mut ws_v, &b_obs)?.to_vec();
            let mut adv: Vec<f32> = b_ret.iter().zip(&values).map(|(g, v)| g - v).collect();
            if c.normalize_advantage && n > 1 {
                let mean = adv.iter().sum::<f32>() / n as f32;
                let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / (n - 1) as f32).sqrt() + 1e-8;
                adv.iter_mut().for_each(|a| *a = (*a - mean) / std);
            }
            let logits = self.policy.forward(&mut ws_pi, &b_obs)?;
            let mut dlogits = vec![0.0f32; n * na];
            let mut ent = 0.0f64;
            for j in 0..n {
                Categorical::log_probs(&logits[j * na..(j + 1) * na], &mut lp);
                ent += Categorical::entropy(&lp) as f64;
                // loss = −mean(A·log π) − ent_coef·mean(H)
                Categorical::backward(
                    &lp,
                    b_act[j],
                    -adv[j] / n as f32,
                    -(c.ent_coef as f32) / n as f32,
                    &mut dlogits[j * na..(j + 1) * na],
                );
            }
            let mut g_pi = vec![0.0f32; self.policy.num_params()];
            self.policy.backward(&mut ws_pi, &dlogits, Some(&mut g_pi), None)?;
            clip_grad_norm(&mut g_pi, c.max_grad_norm);
            self.opt_pi.step(&mut self.policy.params, &g_pi);
            let dv: Vec<f32> = values.iter().zip(&b_ret).map(|(v, g)| 2.0 * (v - g) / n as f32).collect();
            let vloss = values.iter().zip(&b_ret).map(|(v, g)| ((v - g) as f64).powi(2)).sum::<f64>() / n as f64;
            let mut g_v = vec![0.0f32; self.baseline.num_params()];
            self.baseline.backward(&mut ws_v, &dv, Some(&mut g_v), None)?;
            clip_grad_norm(&mut g_v, c.max_grad_norm);
            self.opt_v.step(&mut self.baseline.params, &g_v);
            updates += 1;
            on_update(&ReinforceStats {
                timesteps: t,
                updates,
                episode_return: returns.iter().sum::<f64>() / returns.len() as f64,
                baseline_loss: vloss,
                entropy: ent / n as f64,
            });
        }
        Ok(())
    }
}
