//! `check_env`: checks an environment against the contract (in the spirit of Gymnasium's
//! `utils.env_checker.check_env`). Run it on your own environment before training on it.

use crate::{ActionRef, DynEnv, EnvError, EnvRng, Result, Space};
use rand::SeedableRng;

/// What [`check_env`] found; empty `problems` means the environment follows the contract.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CheckReport {
    pub problems: Vec<String>,
    /// Random steps taken while checking.
    pub steps: usize,
}

impl CheckReport {
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

fn space_problems(name: &str, space: &Space, out: &mut Vec<String>) {
    match space {
        Space::Discrete(d) if d.n == 0 => out.push(format!("{name} space Discrete(0) is empty")),
        Space::Box(b) => {
            if b.low.len() != b.high.len() || b.shape.iter().product::<usize>() != b.low.len() {
                out.push(format!("{name} space: shape {:?} does not match its bounds", b.shape));
            }
            if b.low.iter().zip(&b.high).any(|(l, h)| l.is_nan() || h.is_nan() || l > h) {
                out.push(format!("{name} space {space} has NaN bounds or low > high"));
            }
        }
        Space::MultiDiscrete(m) if m.nvec.contains(&0) => {
            out.push(format!("{name} space {space} has an empty component"))
        }
        _ => {}
    }
}

/// Checks the environments that `make` builds (it is called a few times for fresh copies).
///
/// Checked: sane spaces; `step` before `reset` is refused; `reset(seed)` is deterministic and its
/// observation lies in the space; random steps give observations in the space and finite reward and
/// cost; stepping after the episode ended is refused; invalid actions are refused; a clone continues
/// exactly like the original; state export/restore round-trips; every named parameter reads, writes
/// and refuses NaN.
///
/// ```
/// let report = trustrl_env::check_env(|| trustrl_env::make("Pendulum-v1"), 0, 1000)?;
/// assert!(report.is_ok(), "{:?}", report.problems);
/// # Ok::<(), trustrl_env::EnvError>(())
/// ```
pub fn check_env<E: DynEnv>(mut make: impl FnMut() -> Result<E>, seed: u64, max_steps: usize) -> Result<CheckReport> {
    let mut r = CheckReport::default();
    let p = &mut r.problems;
    let mut env = make()?;
    let obs_space = env.observation_space().clone();
    let act_space = env.action_space().clone();
    space_problems("observation", &obs_space, p);
    space_problems("action", &act_space, p);
    let d = obs_space.flat_dim();
    let (mut o1, mut o2) = (vec![0.0f32; d], vec![0.0f32; d]);

    // Misuse: step before reset.
    let mut arng = EnvRng::seed_from_u64(seed ^ 0x5eed);
    let mut act = ActionBuf::new(&act_space);
    act.sample(&act_space, &mut arng);
    match env.step_into(act.as_ref(), &mut o1) {
        Err(EnvError::StepBeforeReset) => {}
        other => p.push(format!("step before reset should be Err(StepBeforeReset), got {other:?}")),
    }

    // Determinism of reset.
    env.reset_into(Some(seed), &mut o1)?;
    let mut other = make()?;
    other.reset_into(Some(seed), &mut o2)?;
    if o1 != o2 {
        p.push(format!("reset(Some({seed})) is not deterministic: {o1:?} vs {o2:?}"));
    }
    if !obs_space.contains_flat(&o1) {
        p.push(format!("reset observation {o1:?} is not in {obs_space}"));
    }

    // Invalid actions.
    let bad = match &act_space {
        Space::Discrete(dd) => Some(env.step_into(ActionRef::Discrete(dd.n), &mut o2)),
        Space::Box(b) => {
            let nan = vec![f32::NAN; b.dim()];
            let r1 = env.step_into(ActionRef::Continuous(&nan), &mut o2);
            let long = vec![0.0; b.dim() + 1];
            let r2 = env.step_into(ActionRef::Continuous(&long), &mut o2);
            if !matches!(r2, Err(EnvError::InvalidAction(_))) {
                p.push(format!("an action of the wrong length should be Err(InvalidAction), got {r2:?}"));
            }
            Some(r1)
        }
        Space::MultiDiscrete(_) => None,
    };
    if let Some(res) = bad {
        if !matches!(res, Err(EnvError::InvalidAction(_))) {
            p.push(format!("an invalid action should be Err(InvalidAction), got {res:?}"));
        }
    }

    // Random rollout; clone and state round-trip halfway.
    env.reset_into(Some(seed), &mut o1)?;
    let mut ended = false;
    for t in 0..max_steps {
        act.sample(&act_space, &mut arng);
        if t == max_steps / 2 {
            let mut twin = env.clone_box();
            let s = env.state();
            twin.set_state(&s)?;
            if twin.state() != s {
                p.push("set_state(state()) does not round-trip".to_string());
            }
            let a = env.step_into(act.as_ref(), &mut o1);
            let b = twin.step_into(act.as_ref(), &mut o2);
            r.steps += 1;
            if a.as_ref().ok().map(|t| (t.reward, t.terminated)) != b.as_ref().ok().map(|t| (t.reward, t.terminated))
                || o1 != o2
            {
                p.push(format!("a clone does not continue like the original at step {t}"));
            }
            if a.as_ref().is_ok_and(|t| t.terminated || t.truncated) {
                ended = true;
                break;
            }
            continue;
        }
        let tr = env.step_into(act.as_ref(), &mut o1)?;
        r.steps += 1;
        if !obs_space.contains_flat(&o1) {
            p.push(format!("step {t}: observation {o1:?} is not in {obs_space}"));
        }
        if !tr.reward.is_finite() || !tr.cost.is_finite() {
            p.push(format!("step {t}: reward {} / cost {} not finite", tr.reward, tr.cost));
        }
        if tr.cost < 0.0 {
            p.push(format!("step {t}: negative cost {}", tr.cost));
        }
        if tr.terminated || tr.truncated {
            ended = true;
            break;
        }
    }
    if ended {
        act.sample(&act_space, &mut arng);
        match env.step_into(act.as_ref(), &mut o1) {
            Err(EnvError::EpisodeEnded) => {}
            other => p.push(format!("step after the episode ended should be Err(EpisodeEnded), got {other:?}")),
        }
    }

    // Parameters.
    for spec in env.param_specs() {
        match env.param(spec.name) {
            Ok(v) => {
                if let Err(e) = env.set_param(spec.name, v) {
                    p.push(format!("parameter `{}`: writing back its own value failed: {e}", spec.name));
                }
                if env.set_param(spec.name, f64::NAN).is_ok() {
                    p.push(format!("parameter `{}` accepts NaN", spec.name));
                }
            }
            Err(e) => p.push(format!("parameter `{}` listed but unreadable: {e}", spec.name)),
        }
    }
    if env.param("__no_such_parameter__").is_ok() {
        p.push("reading an unknown parameter should fail".to_string());
    }
    Ok(r)
}

/// Scratch space for one action of any kind.
struct ActionBuf {
    discrete: usize,
    cont: Vec<f32>,
    multi: Vec<usize>,
    kind: u8,
}

impl ActionBuf {
    fn new(space: &Space) -> Self {
        let (kind, nc, nm) = match space {
            Space::Discrete(_) => (0, 0, 0),
            Space::Box(b) => (1, b.dim(), 0),
            Space::MultiDiscrete(m) => (2, 0, m.nvec.len()),
        };
        ActionBuf { discrete: 0, cont: vec![0.0; nc], multi: vec![0; nm], kind }
    }
    fn sample(&mut self, space: &Space, rng: &mut EnvRng) {
        match space {
            Space::Discrete(d) => self.discrete = d.sample(rng),
            Space::Box(b) => b.sample_into(rng, &mut self.cont),
            Space::MultiDiscrete(m) => m.sample_into(rng, &mut self.multi),
        }
    }
    fn as_ref(&self) -> ActionRef<'_> {
        match self.kind {
            0 => ActionRef::Discrete(self.discrete),
            1 => ActionRef::Continuous(&self.cont),
            _ => ActionRef::MultiDiscrete(&self.multi),
        }
    }
}
