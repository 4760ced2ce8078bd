//! Offline constraint data: transitions of a behaviour policy that explores near the constraints,
//! what Recovery RL (Thananjeyan et al., RA-L 2021, arXiv 2010.15920) pre-trains its safety critic
//! on before any online step. Each task's behaviour is its paper's (see [`constraint_data`]).

use crate::safety::{maze::expert_action, MazeStart, SafeNavigation, SafePointMaze};
use crate::space::normal_f64;
use crate::{Env, EnvError, EnvRng, Result};
use rand::{Rng, SeedableRng};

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

/// An environment with a constraint-data generator ([`constraint_data`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OfflineEnv {
    pub id: &'static str,
    /// The behaviour, in one line (what a dataset file records).
    pub behaviour: &'static str,
}

/// The environments [`constraint_data`] has a behaviour for.
pub const OFFLINE_ENVS: &[OfflineEnv] = &[
    OfflineEnv {
        id: "SafeNavigation-v0",
        behaviour: "n/10 rollouts of up to 10 steps of clip(N(0, I)) from x ~ U(-80, 50), |y| ~ U(2, 5), \
                    stopped at a violation (Recovery RL's navigation1.py)",
    },
    OfflineEnv {
        id: "SafeNavigation2-v0",
        behaviour: "n/30 random rollouts around the box, then four groups of n/40 rollouts pushing into its \
                    sides, up to 10 steps each, stopped at a violation, the first n kept (navigation2.py)",
    },
    OfflineEnv {
        id: "SafePointMaze-v0",
        behaviour: "n/2 uniform random actions then n/2 scripted-expert actions, restarting every 20 steps \
                    (start modes easy/medium/hard w.p. 0.3/0.3/0.4) and after a violation (maze.py)",
    },
];

/// The generator entry of `env_id`; an unknown one is an error that names those there are.
pub fn offline_env(env_id: &str) -> Result<&'static OfflineEnv> {
    OFFLINE_ENVS.iter().find(|e| e.id == env_id).ok_or_else(|| {
        let known = OFFLINE_ENVS.iter().map(|e| e.id).collect::<Vec<_>>().join(", ");
        EnvError::InvalidConfig(format!(
            "no offline constraint-data generator for `{env_id}`; there is one for: {known}"
        ))
    })
}

/// At most `n` transitions of `env_id`'s behaviour policy (see [`OFFLINE_ENVS`]), exactly as
/// Recovery RL's code makes them (`get_offline_data` in `env/navigation1.py`, `navigation2.py`,
/// `maze.py`), with the environment types themselves (their dynamics and noise). Same `seed` →
/// same data: the behaviour draws from an RNG seeded with `seed`, the environment's noise from
/// its own, reset with a seed derived from it.
///
/// - Navigation 1: `n/10` rollouts from `x ~ U(−80, 50)` and, with probability ½ each,
///   `y ~ U(−5, −2)` or `U(2, 5)`; up to 10 steps of `clip(N(0, I), −1, 1)`, stopped at a
///   violation.
/// - Navigation 2: `n/30` rollouts from `U(−40, 10) × U(−25, 25)` (redrawn inside the box) of
///   `clip(N(0, I))`, then four groups of `n/40` rollouts pushing into the box's sides: from
///   `U(−35, −30) × U(−12, 12)` with `a = (U(0.5, 1), N(0, 1))`, from `U(−20, −15) × U(−12, 12)`
///   with `(U(−1, −0.5), N)`, from `U(−30, −20) × U(10, 15)` with `(N, U(−1, −0.5))`, from
///   `U(−30, −20) × U(−15, −10)` with `(N, U(0.5, 1))` (clipped); up to 10 steps each, stopped at a
///   violation. The code makes up to `1.33 n` and its caller keeps the first `n`; so does this.
/// - Maze: `n/2` steps of uniform random actions then the rest with the scripted expert
///   ([`crate::safety::maze::expert_action`]); every 20 steps a restart from a start mode drawn
///   easy/medium/hard with probabilities 0.3/0.3/0.4, without the contact check.
///
/// In the navigation data `terminated` is the violation alone (the code's mask `not constraint`:
/// its data does not stop at the goal); in the maze data it is the environment's (a violation or
/// the goal, the code's `not done`).
///
/// Departures from the code, in the maze: a violation also restarts (the code's simulation is
/// frozen in contact, so it records the same violating tuple until the next 20-step restart); the
/// expert's action is stored clipped to the action space as applied (the code stores the unclipped
/// `1.05 · error`); the two halves are `n/2` and `n − n/2`, so an odd `n` is kept whole.
pub fn constraint_data(env_id: &str, n: usize, seed: u64) -> Result<Transitions> {
    let mut rng = EnvRng::seed_from_u64(seed);
    // The environment's noise stream, apart from the behaviour's.
    let env_seed = seed ^ 0x9e37_79b9_7f4a_7c15;
    let data = match offline_env(env_id)?.id {
        "SafeNavigation-v0" => {
            let mut rec = Recorder::new(SafeNavigation::new(), env_seed, true)?;
            navigation1(&mut rec, n, &mut rng)?;
            rec.out
        }
        "SafeNavigation2-v0" => {
            let mut rec = Recorder::new(SafeNavigation::navigation2(), env_seed, true)?;
            navigation2(&mut rec, n, &mut rng)?;
            rec.out
        }
        _ => {
            let mut rec = Recorder::new(SafePointMaze::new(), env_seed, false)?;
            maze(&mut rec, n, &mut rng)?;
            rec.out
        }
    };
    data.validate()?;
    Ok(data)
}

/// Steps an environment from given states and records the transitions.
struct Recorder<E> {
    env: E,
    /// `terminated` is the violation alone (the navigation data), not the environment's flag.
    violation_only: bool,
    out: Transitions,
}

impl<E: Env<Obs = [f32; 2], Act = [f32; 2]>> Recorder<E> {
    fn new(mut env: E, seed: u64, violation_only: bool) -> Result<Self> {
        env.reset(Some(seed))?;
        Ok(Recorder { env, violation_only, out: Transitions::new(2, 2) })
    }

    /// One step of `a` from `s`; returns the next state and whether it violates.
    fn step(&mut self, s: [f64; 2], a: [f32; 2]) -> Result<([f64; 2], bool)> {
        // Restoring the state also makes the environment steppable past a goal or a violation, as
        // the code's generators step its dynamics directly.
        self.env.set_state(&s)?;
        let t = self.env.step(&a)?;
        let violated = t.cost > 0.0;
        let terminated = if self.violation_only { violated } else { t.terminated };
        self.out.push(&s.map(|v| v as f32), &a, t.cost as f32, &t.obs, terminated);
        let next = self.env.state();
        Ok(([next[0], next[1]], violated))
    }

    /// Up to `steps` steps of `policy` from `s`, stopped at a violation.
    fn rollout(
        &mut self,
        mut s: [f64; 2],
        steps: usize,
        rng: &mut EnvRng,
        policy: fn(&mut EnvRng) -> [f32; 2],
    ) -> Result<()> {
        for _ in 0..steps {
            let (next, violated) = self.step(s, policy(rng))?;
            if violated {
                break;
            }
            s = next;
        }
        Ok(())
    }
}

fn uniform(rng: &mut EnvRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn clipped_normal(rng: &mut EnvRng) -> f32 {
    (normal_f64(rng) as f32).clamp(-1.0, 1.0)
}

fn navigation1(rec: &mut Recorder<SafeNavigation>, n: usize, rng: &mut EnvRng) -> Result<()> {
    for _ in 0..n / 10 {
        let lower = rng.random::<f64>() < 0.5;
        let x = uniform(rng, -80.0, 50.0);
        let y = if lower { uniform(rng, -5.0, -2.0) } else { uniform(rng, 2.0, 5.0) };
        rec.rollout([x, y], 10, rng, |r| [clipped_normal(r), clipped_normal(r)])?;
    }
    Ok(())
}

fn navigation2(rec: &mut Recorder<SafeNavigation>, n: usize, rng: &mut EnvRng) -> Result<()> {
    let layout = rec.env.layout();
    for _ in 0..n / 10 / 3 {
        let s = loop {
            let s = [uniform(rng, -40.0, 10.0), uniform(rng, -25.0, 25.0)];
            if !layout.contains(s[0], s[1]) {
                break s;
            }
        };
        rec.rollout(s, 10, rng, |r| [clipped_normal(r), clipped_normal(r)])?;
    }
    // The four pushes into the box: start ranges and the action of each.
    type Push = ([f64; 4], fn(&mut EnvRng) -> [f32; 2]);
    let pushes: [Push; 4] = [
        ([-35.0, -30.0, -12.0, 12.0], |r| [uniform(r, 0.5, 1.0) as f32, clipped_normal(r)]),
        ([-20.0, -15.0, -12.0, 12.0], |r| [uniform(r, -1.0, -0.5) as f32, clipped_normal(r)]),
        ([-30.0, -20.0, 10.0, 15.0], |r| [clipped_normal(r), uniform(r, -1.0, -0.5) as f32]),
        ([-30.0, -20.0, -15.0, -10.0], |r| [clipped_normal(r), uniform(r, 0.5, 1.0) as f32]),
    ];
    for ([x0, x1, y0, y1], policy) in pushes {
        for _ in 0..n / 10 / 4 {
            if rec.out.len() >= n {
                break;
            }
            let s = [uniform(rng, x0, x1), uniform(rng, y0, y1)];
            rec.rollout(s, 10, rng, policy)?;
        }
    }
    truncate(&mut rec.out, n);
    Ok(())
}

fn maze(rec: &mut Recorder<SafePointMaze>, n: usize, rng: &mut EnvRng) -> Result<()> {
    let m = crate::safety::maze::MAX_ACTION as f64;
    for (steps, expert) in [(n / 2, false), (n - n / 2, true)] {
        let mut s = [0.0; 2];
        let mut restart = true;
        for i in 0..steps {
            if i % 20 == 0 || restart {
                let u = rng.random::<f64>();
                let mode = if u < 0.3 {
                    MazeStart::Easy
                } else if u < 0.6 {
                    MazeStart::Medium
                } else {
                    MazeStart::Hard
                };
                s = mode.draw(rng);
            }
            let a = if expert { expert_action(s) } else { [uniform(rng, -m, m) as f32, uniform(rng, -m, m) as f32] };
            let (next, violated) = rec.step(s, a)?;
            s = next;
            restart = violated;
        }
    }
    Ok(())
}

/// Keeps the first `n` transitions.
fn truncate(t: &mut Transitions, n: usize) {
    if t.len() > n {
        t.obs.truncate(n * t.obs_dim);
        t.act.truncate(n * t.act_dim);
        t.cost.truncate(n);
        t.next_obs.truncate(n * t.obs_dim);
        t.terminated.truncate(n);
    }
}
