//! Deterministic policies for evaluation, export and deployment: [`Policy`] is an MLP, optional
//! observation normalization and an action head (argmax, tanh-rescaled or clipped), with an
//! [`Actor::act`] that allocates nothing after construction, fit for a real-time control loop.
//! [`evaluate`] runs any [`Actor`] for deterministic episodes on the run's environment spec.
//! [`Policy::act_batch`] maps a batch of observations in one forward pass (the stress test's
//! evaluation of many episodes at once, [`crate::stress`]).
//!
//! Action masks: where the environment gives one (`Info::action_mask`, e.g. Taxi's, or a shield in
//! `prune` mode), [`evaluate`] hands each observation's mask to [`Actor::act_masked`], and an
//! argmax head chooses among the allowed actions only (the greedy side of SB3-contrib's
//! `MaskablePPO`); a policy trained on masks is exported with `"action_mask": true` (see
//! [`crate::export`]).

use crate::collect::Stepper;
use crate::export::ActionHead;
use crate::LearnError;
use trustrl_env::vector::VecActions;
use trustrl_env::wrappers::ObsNormStats;
use trustrl_env::{ActionRef, EnvMaker};
use trustrl_nn::{Mlp, Workspace};

/// Anything that maps an observation to an action.
pub trait Actor {
    fn act(&mut self, obs: &[f32]) -> Result<ActionRef<'_>, LearnError>;
    /// The action for `obs` given the action mask of its state (bit `a`: action `a` allowed;
    /// `None`: the environment gives none). The default ignores the mask.
    fn act_masked(&mut self, obs: &[f32], mask: Option<u64>) -> Result<ActionRef<'_>, LearnError> {
        let _ = mask;
        self.act(obs)
    }
}

/// Whether the stepper's environments give an action mask for their current observations.
pub fn gives_masks(stepper: &Stepper) -> bool {
    stepper.masks().iter().any(Option::is_some)
}

/// An exported-style policy: `head(net(normalize(obs)))`.
#[derive(Debug, Clone)]
pub struct Policy {
    pub net: Mlp<f32>,
    pub normalize: Option<ObsNormStats>,
    pub head: ActionHead,
    ws: Workspace<f32>,
    obs: Vec<f32>,
    action: Vec<f32>,
}

impl Policy {
    pub fn new(net: Mlp<f32>, normalize: Option<ObsNormStats>, head: ActionHead) -> Self {
        let ws = net.workspace(1);
        let (obs, action) = (vec![0.0; net.input_dim()], vec![0.0; net.output_dim()]);
        Policy { net, normalize, head, ws, obs, action }
    }
}

impl Actor for Policy {
    fn act(&mut self, obs: &[f32]) -> Result<ActionRef<'_>, LearnError> {
        self.act_masked(obs, None)
    }
    /// An argmax head takes the largest output among the allowed actions (whether or not the head
    /// declares the mask input: a mask given is honoured); continuous heads ignore the mask.
    fn act_masked(&mut self, obs: &[f32], mask: Option<u64>) -> Result<ActionRef<'_>, LearnError> {
        if obs.len() != self.obs.len() {
            return Err(LearnError::Config(format!(
                "observation of {} values, policy takes {}",
                obs.len(),
                self.obs.len()
            )));
        }
        self.obs.copy_from_slice(obs);
        if let Some(n) = &self.normalize {
            n.normalize(&mut self.obs);
        }
        let y = self.net.forward(&mut self.ws, &self.obs)?;
        Ok(match apply_head(&self.head, y, mask, &mut self.action) {
            Some(a) => ActionRef::Discrete(a),
            None => ActionRef::Continuous(&self.action),
        })
    }
}

/// The head applied to one row `y` of the network's output: `Some(index)` for an argmax head
/// (among the actions `mask` allows), else `None` with the continuous action written into `out`.
fn apply_head(head: &ActionHead, y: &[f32], mask: Option<u64>, out: &mut [f32]) -> Option<usize> {
    match head {
        ActionHead::Argmax | ActionHead::MaskedArgmax => {
            let mask = mask.unwrap_or(crate::distributions::ALL_ACTIONS);
            Some(crate::distributions::Categorical::masked_mode(y, mask))
        }
        ActionHead::Tanh { low, high } => {
            for (i, a) in out.iter_mut().enumerate() {
                *a = low[i] + 0.5 * (y[i].tanh() + 1.0) * (high[i] - low[i]);
            }
            None
        }
        ActionHead::Clip { low, high } => {
            for (i, a) in out.iter_mut().enumerate() {
                *a = y[i].clamp(low[i], high[i]);
            }
            None
        }
    }
}

/// The actions [`Policy::act_batch`] chose, one per observation row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BatchActions<'a> {
    /// One action index per row.
    Discrete(&'a [usize]),
    /// Rows of the action width, row-major.
    Continuous(&'a [f32]),
}

/// Scratch memory of [`Policy::act_batch`] for batches of up to `capacity` rows: the network's
/// workspace, the normalized observations and the actions. One per thread; the policy itself is
/// shared read-only.
#[derive(Debug, Clone)]
pub struct BatchScratch {
    ws: Workspace<f32>,
    obs: Vec<f32>,
    discrete: Vec<usize>,
    continuous: Vec<f32>,
}

impl BatchScratch {
    /// The most rows a batch may have with this scratch.
    pub fn capacity(&self) -> usize {
        self.discrete.len()
    }
}

impl Policy {
    /// Scratch for batches of up to `capacity` rows.
    pub fn batch_scratch(&self, capacity: usize) -> BatchScratch {
        let capacity = capacity.max(1);
        BatchScratch {
            ws: self.net.workspace(capacity),
            obs: vec![0.0; capacity * self.net.input_dim()],
            discrete: vec![0; capacity],
            continuous: vec![0.0; capacity * self.net.output_dim()],
        }
    }

    /// The deterministic actions for a batch of observations (`obs`: rows of the observation width,
    /// row-major) in one forward pass, each row's action what [`Actor::act_masked`] gives for that
    /// row (up to the rounding of the batched product). `masks` is empty (no masks) or holds one
    /// entry per row. Allocates nothing beyond `scratch`.
    pub fn act_batch<'s>(
        &self,
        scratch: &'s mut BatchScratch,
        obs: &[f32],
        masks: &[Option<u64>],
    ) -> Result<BatchActions<'s>, LearnError> {
        let d = self.net.input_dim();
        let rows = obs.len() / d;
        if rows * d != obs.len() || rows * d > scratch.obs.len() || !(masks.is_empty() || masks.len() == rows) {
            return Err(LearnError::Config(format!(
                "a batch of {} observation values and {} masks does not fit rows of {d} values (at most {} rows)",
                obs.len(),
                masks.len(),
                scratch.obs.len() / d
            )));
        }
        let x = &mut scratch.obs[..obs.len()];
        x.copy_from_slice(obs);
        if let Some(n) = &self.normalize {
            x.chunks_exact_mut(d).for_each(|row| n.normalize(row));
        }
        let y = self.net.forward(&mut scratch.ws, x)?;
        let o = self.net.output_dim();
        let discrete = matches!(self.head, ActionHead::Argmax | ActionHead::MaskedArgmax);
        if discrete {
            for (r, a) in scratch.discrete[..rows].iter_mut().enumerate() {
                let mask = masks.get(r).copied().flatten();
                *a = apply_head(&self.head, &y[r * o..(r + 1) * o], mask, &mut []).unwrap_or(0);
            }
            Ok(BatchActions::Discrete(&scratch.discrete[..rows]))
        } else {
            for (r, out) in scratch.continuous[..rows * o].chunks_exact_mut(o).enumerate() {
                apply_head(&self.head, &y[r * o..(r + 1) * o], None, out);
            }
            Ok(BatchActions::Continuous(&scratch.continuous[..rows * o]))
        }
    }
}

/// A discrete policy given as a closure `obs → action index`.
pub struct FnActor<F>(pub F);

impl<F: FnMut(&[f32]) -> usize> Actor for FnActor<F> {
    fn act(&mut self, obs: &[f32]) -> Result<ActionRef<'_>, LearnError> {
        Ok(ActionRef::Discrete((self.0)(obs)))
    }
}

/// A discrete policy given as a closure `(obs, mask) → action index`, for policies that honour
/// the action mask themselves (a Q-table's masked argmax).
pub struct MaskedFnActor<F>(pub F);

impl<F: FnMut(&[f32], Option<u64>) -> usize> Actor for MaskedFnActor<F> {
    fn act(&mut self, obs: &[f32]) -> Result<ActionRef<'_>, LearnError> {
        Ok(ActionRef::Discrete((self.0)(obs, None)))
    }
    fn act_masked(&mut self, obs: &[f32], mask: Option<u64>) -> Result<ActionRef<'_>, LearnError> {
        Ok(ActionRef::Discrete((self.0)(obs, mask)))
    }
}

/// Longest evaluation episode where the environment sets no time limit (CliffWalking-v1): a greedy
/// policy may walk in circles forever.
pub const EVAL_MAX_STEPS: u32 = 10_000;

/// Deterministic evaluation: mean and std of the return, mean cost, over `episodes` episodes (episode
/// `i` reset with `seed + i`), each cut at the environment's time limit or [`EVAL_MAX_STEPS`]. The
/// environment is built from the run's spec and stepped by the same [`Stepper`] as training, so
/// every layer the spec declares is evaluated too.
pub fn evaluate(
    actor: &mut dyn Actor,
    env: &EnvMaker,
    episodes: usize,
    seed: u64,
) -> Result<(f64, f64, f64), LearnError> {
    let mut envs = Stepper::new(env, 1, seed)?;
    let limit = env.max_episode_steps().unwrap_or(EVAL_MAX_STEPS);
    let mut obs = vec![0.0f32; envs.obs_dim()];
    let (mut rets, mut costs) = (Vec::new(), Vec::new());
    for e in 0..episodes {
        envs.reset(Some(seed.wrapping_add(e as u64)))?;
        obs.copy_from_slice(envs.obs());
        let (mut r, mut cst) = (0.0, 0.0);
        for _ in 0..limit {
            match actor.act_masked(&obs, envs.masks()[0])? {
                ActionRef::Discrete(a) => envs.step(VecActions::Discrete(&[a]))?,
                ActionRef::Continuous(a) => envs.step(VecActions::Continuous(a))?,
                ActionRef::MultiDiscrete(_) => {
                    return Err(LearnError::Config("evaluation of multi-discrete actions is not supported".into()))
                }
            }
            r += envs.rewards()[0];
            cst += envs.costs()[0];
            if envs.done(0) {
                break;
            }
            obs.copy_from_slice(envs.obs());
        }
        rets.push(r);
        costs.push(cst);
    }
    let k = episodes.max(1) as f64;
    let mean = rets.iter().sum::<f64>() / k;
    let std = (rets.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / k).sqrt();
    Ok((mean, std, costs.iter().sum::<f64>() / k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use trustrl_nn::Activation;

    #[test]
    fn heads_map_the_last_layer_as_policy_json_says() {
        let mut net = Mlp::<f32>::new(&[1, 2], &[Activation::Identity]).unwrap();
        net.params.copy_from_slice(&[1.0, -3.0, 0.0, 0.0]); // y = (x, −3x)
        let mut p = Policy::new(net.clone(), None, ActionHead::Argmax);
        assert_eq!(p.act(&[1.0]).unwrap(), ActionRef::Discrete(0));
        assert_eq!(p.act(&[-1.0]).unwrap(), ActionRef::Discrete(1));
        let mut p = Policy::new(net.clone(), None, ActionHead::Clip { low: vec![-2.0; 2], high: vec![2.0; 2] });
        assert_eq!(p.act(&[1.0]).unwrap(), ActionRef::Continuous(&[1.0, -2.0]));
        let mut p = Policy::new(net.clone(), None, ActionHead::Tanh { low: vec![0.0; 2], high: vec![4.0; 2] });
        match p.act(&[0.0]).unwrap() {
            ActionRef::Continuous(a) => assert_eq!(a, &[2.0, 2.0]),
            other => panic!("{other:?}"),
        }
        assert!(p.act(&[0.0, 1.0]).is_err());
        // A mask narrows the argmax: y = (1, −3) prefers 0; with 0 disallowed, 1.
        let mut p = Policy::new(net, None, ActionHead::MaskedArgmax);
        assert_eq!(p.act_masked(&[1.0], Some(0b10)).unwrap(), ActionRef::Discrete(1));
        assert_eq!(p.act_masked(&[1.0], Some(0b11)).unwrap(), ActionRef::Discrete(0));
        assert_eq!(p.act_masked(&[1.0], None).unwrap(), ActionRef::Discrete(0));
    }

    #[test]
    fn a_batch_gives_each_row_the_action_of_act() {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let mut net = Mlp::<f32>::new(&[3, 16, 2], &[Activation::Tanh, Activation::Identity]).unwrap();
        net.init_default(&mut rng);
        let obs: Vec<f32> = (0..30).map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0).collect();
        let norm = ObsNormStats {
            rms: trustrl_env::wrappers::RunningMeanStd { mean: vec![0.5; 3], var: vec![2.0; 3], count: 1.0 },
            epsilon: 1e-8,
            clip: Some(1.5),
        };
        let heads = [
            ActionHead::Argmax,
            ActionHead::Tanh { low: vec![-2.0, 0.0], high: vec![2.0, 1.0] },
            ActionHead::Clip { low: vec![-0.1; 2], high: vec![0.1; 2] },
        ];
        for head in heads {
            let mut single = Policy::new(net.clone(), Some(norm.clone()), head.clone());
            let batch = single.clone();
            let mut scratch = batch.batch_scratch(10);
            let got = batch.act_batch(&mut scratch, &obs, &[]).unwrap();
            for (r, row) in obs.chunks_exact(3).enumerate() {
                match (single.act(row).unwrap(), got) {
                    (ActionRef::Discrete(a), BatchActions::Discrete(b)) => assert_eq!(a, b[r]),
                    (ActionRef::Continuous(a), BatchActions::Continuous(b)) => {
                        for (x, y) in a.iter().zip(&b[2 * r..2 * r + 2]) {
                            assert!((x - y).abs() < 1e-5, "row {r}: {x} vs {y}");
                        }
                    }
                    other => panic!("{other:?}"),
                }
            }
        }
        // Masks apply per row; a batch larger than the scratch, or masks of another length, are errors.
        let p = Policy::new(net, None, ActionHead::MaskedArgmax);
        let mut scratch = p.batch_scratch(2);
        let two = [0.3, -0.2, 0.9, 0.3, -0.2, 0.9];
        let free = match p.act_batch(&mut scratch, &two, &[]).unwrap() {
            BatchActions::Discrete(a) => a[0],
            other => panic!("{other:?}"),
        };
        let only_other = Some(if free == 0 { 0b10 } else { 0b01 });
        let got = p.act_batch(&mut scratch, &two, &[None, only_other]).unwrap();
        assert_eq!(got, BatchActions::Discrete(&[free, 1 - free]));
        assert!(p.act_batch(&mut scratch, &[0.0; 9], &[]).is_err(), "3 rows in a scratch for 2");
        assert!(p.act_batch(&mut scratch, &two, &[None]).is_err());
        assert!(p.act_batch(&mut scratch, &[0.0; 4], &[]).is_err(), "not whole rows");
    }
}
