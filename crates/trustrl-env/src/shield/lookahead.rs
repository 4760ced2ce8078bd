//! The lookahead shield (`kind = "lookahead_shield"`): a post-posed shield for any environment
//! that can be cloned ([`DynEnv::clone_box`]), discrete or continuous.
//!
//! A proposal is allowed if, on a clone of the environment, executing it and then a *backup
//! controller* for `horizon` steps raises no catastrophe ([`crate::Info::catastrophe`]; the
//! rollout stops early where the clone's episode ends); otherwise the backup's action for the
//! current state is executed instead. A backup that knows an invariant safe set of its own
//! ([`Backup::settled`]: states it keeps safe forever, such as a robot slow enough to stop
//! short of every hazard) ends the rollout there, safe, and a rollout that has not reached the
//! set within `horizon` steps counts as unsafe: then the check is a proof for the unbounded
//! future, not only for `horizon` steps, and costs one simulated step where the set is reached
//! at once (far from danger). This is the simulation form of the shields of Alshiekh et
//! al. (AAAI 2018, arXiv 1708.08611) — instead of a safety game solved on a finite abstraction,
//! the safe set is "states from which the backup stays safe for H steps", as in model predictive
//! shielding (Bastani, Li & Solar-Lezama, RSS 2021, which also hands over to a backup policy).
//! Departures:
//! - The check is a rollout of the one backup policy, not a search over all continuations: it
//!   can refuse a proposal that some other continuation would have saved.
//! - A clone carries a copy of the environment's RNG state (the real environment's stream is
//!   never consumed), so for stochastic dynamics the rollout draws exactly the noise the real
//!   step will draw: the check is clairvoyant for that step, better than a deployed shield that
//!   cannot see the noise could be. Figures measured on noisy dynamics are therefore optimistic;
//!   for deterministic motion (SafetyPointGoal1-v0's: its RNG only places goals and hazards) the
//!   check is exact. With a settling backup the guarantee is inductive: every executed
//!   action lies on a checked trajectory that ends in the backup's invariant set. Without one,
//!   a run of more than `horizon` refusals in a row follows the backup beyond what was checked.
//! - Option `project = N` (default 0) departs on purpose: a refused continuous proposal is
//!   replaced by the point nearest it on the segment from the backup's action that still checks
//!   safe (N bisection rollouts), which keeps more of what the policy asked for; only checked
//!   actions run, so the guarantee is the same.
//! - Option `detour = true` (default false) departs the same way: a refused proposal is first
//!   replaced by the backup's [`Backup::detour`] where that checks safe (PointGoal's: follow the
//!   nearest hazard's edge on the side nearer the goal, as the Bug algorithms of Lumelsky &
//!   Stepanov 1987 do). A backup that only stops lets a policy that keeps proposing into an
//!   obstacle be held still at its edge for the rest of an episode (measured: runs of 900
//!   refusals in a row by a trained PPO policy); the detour moves it on. Only checked actions run,
//!   so the guarantee is the same.
//! - Where the backup itself cannot keep the clone safe from the current state (its own rollout
//!   fails too), its action is executed anyway (there is nothing better to hand over) and the
//!   case is counted in [`LookaheadStats::backup_failed`].
//!
//! Cost: one clone (`clone_box` allocates: the environment's boxed copy with its spaces) and
//! 1 to `horizon + 1` simulated steps per step, twice on a blocked step; the observation and action
//! buffers are reused. `benches/lookahead_cost.sh` measures it.
//!
//! Backups are [`Backup`]s; the built-in ones are listed in [`BACKUPS`] with the environments
//! each is for, and named in TOML by `backup = "NAME"`.

use super::{apply, split_common, Shield, Verdict};
use crate::maker::WrapperConfig;
use crate::{ActionRef, DynEnv, EnvError, FlatAction, Result, Snapshot, Space};
use serde::{Deserialize, Serialize};

/// A backup controller: a feedback law from the state (seen through the observation and the
/// environment) to an action. It must be a function of the state, with no memory of its own,
/// so that a rollout on a clone replays what executing it will do.
pub trait Backup: Send {
    /// Checks that the backup fits `env` (its spaces); default: fits any.
    fn check_env(&self, env: &dyn DynEnv) -> Result<()> {
        let _ = env;
        Ok(())
    }
    /// Writes the action for the state behind `env`, whose observation is `obs`, into `action`.
    /// On entry `action` holds the neutral action of the action space (0 clipped into a box's
    /// bounds, discrete action 0); the default leaves it there.
    fn act(&self, env: &dyn DynEnv, obs: &[f32], action: &mut FlatAction) {
        let _ = (env, obs, action);
    }
    /// Whether the backup keeps this state free of catastrophes forever (`Some(true)`: it lies in
    /// an invariant safe set, e.g. a robot slow enough to stop short of every hazard): a rollout
    /// stops there, safe; one still unsettled (`Some(false)`) after `horizon` steps is unsafe
    /// (not shown safe). Default `None`: the backup knows no such set, and a rollout is safe if
    /// its `horizon` steps are.
    fn settled(&self, env: &dyn DynEnv, obs: &[f32]) -> Option<bool> {
        let _ = (env, obs);
        None
    }
    /// An action to try, before the backup's own, in place of a refused proposal: a move that
    /// makes progress past the danger (steering round an obstacle) instead of only stopping, so
    /// that a policy that keeps proposing into an obstacle is not held still for ever. It runs
    /// only if it checks safe like a proposal. Writes it into `action` (holding the neutral
    /// action on entry) and returns true; default: none (false).
    fn detour(&self, env: &dyn DynEnv, obs: &[f32], action: &mut FlatAction) -> bool {
        let _ = (env, obs, action);
        false
    }
    /// A complete copy.
    fn clone_backup(&self) -> Box<dyn Backup>;
}

/// The backup `neutral`: always the neutral action (no force, discrete action 0).
#[derive(Debug, Clone, Copy, Default)]
pub struct Neutral;

impl Backup for Neutral {
    fn clone_backup(&self) -> Box<dyn Backup> {
        Box::new(*self)
    }
}

/// A built-in backup that `backup = "NAME"` names.
#[derive(Debug, Clone, Copy)]
pub struct BackupSpec {
    pub name: &'static str,
    /// The environment IDs it is made for (empty: any).
    pub env_ids: &'static [&'static str],
    pub description: &'static str,
    pub make: fn() -> Box<dyn Backup>,
}

/// The built-in backups.
pub static BACKUPS: &[BackupSpec] = &[
    BackupSpec {
        name: "neutral",
        env_ids: &[],
        description: "the neutral action (0 clipped into the bounds; discrete action 0)",
        make: || Box::new(Neutral),
    },
    BackupSpec {
        name: "pointgoal_brake_turn",
        env_ids: &["SafetyPointGoal1-v0"],
        description: "brake, then turn away from the nearest hazard (from the observation); detour: follow the \
                      hazard's edge on the goal's side",
        make: || Box::new(crate::safety::point_goal::BrakeTurn),
    },
];

/// The built-in backup called `name`; the error lists the known ones.
pub fn backup(name: &str) -> Result<Box<dyn Backup>> {
    Ok((super::lookup(BACKUPS, name, "backup", |b| b.name)?.make)())
}

/// What a [`LookaheadShield`] did, for diagnostics and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LookaheadStats {
    /// Proposals judged.
    pub checks: u64,
    /// Proposals refused (the backup's action executed instead).
    pub blocked: u64,
    /// Refusals where the backup's own rollout from the current state failed too.
    pub backup_failed: u64,
    /// Steps simulated on clones.
    pub sim_steps: u64,
    /// Refusals replaced by the backup's detour ([`Backup::detour`]).
    #[serde(default)]
    pub detours: u64,
}

/// The lookahead shield; see the module docs.
pub struct LookaheadShield {
    backup: Box<dyn Backup>,
    horizon: u32,
    /// Bisection steps of the projection toward a refused continuous proposal (0: the backup's
    /// action, as the shield is usually stated).
    project: u32,
    /// Whether a refused proposal is first replaced by the backup's detour ([`Backup::detour`]).
    detour: bool,
    /// The neutral action of the action space, the backup's starting point.
    neutral: FlatAction,
    /// Scratch: the backup's action during a rollout, and the clone's observation.
    act: FlatAction,
    obs: Vec<f32>,
    stats: LookaheadStats,
}

impl LookaheadShield {
    /// A shield for `env` (the environment it will sit on) checking `horizon` backup steps after
    /// each proposal.
    pub fn new(backup: Box<dyn Backup>, horizon: u32, env: &dyn DynEnv) -> Result<Self> {
        if !(1..=MAX_HORIZON).contains(&horizon) {
            return Err(EnvError::InvalidConfig(format!("horizon must be in [1, {MAX_HORIZON}], got {horizon}")));
        }
        backup.check_env(env)?;
        let neutral = match env.action_space() {
            Space::Discrete(_) => FlatAction::Discrete(0),
            Space::Box(b) => {
                FlatAction::Continuous(b.low.iter().zip(&b.high).map(|(&l, &h)| 0.0f32.clamp(l, h)).collect())
            }
            Space::MultiDiscrete(m) => FlatAction::MultiDiscrete(vec![0; m.nvec.len()]),
        };
        let obs = vec![0.0; env.observation_space().flat_dim()];
        Ok(LookaheadShield {
            backup,
            horizon,
            project: 0,
            detour: false,
            act: neutral.clone(),
            neutral,
            obs,
            stats: LookaheadStats::default(),
        })
    }

    /// Replaces a refused continuous proposal by the point nearest it on the segment from the
    /// backup's action that checks safe, found with `steps` halvings (each one rollout), instead of
    /// the backup's action itself (`steps = 0`, the default). At most [`MAX_PROJECT`].
    pub fn with_projection(mut self, steps: u32) -> Result<Self> {
        if steps > MAX_PROJECT {
            return Err(EnvError::InvalidConfig(format!("project must be in [0, {MAX_PROJECT}], got {steps}")));
        }
        self.project = steps;
        Ok(self)
    }

    /// Tries the backup's detour ([`Backup::detour`]) first in place of a refused proposal (when
    /// it checks safe); default off.
    pub fn with_detour(mut self, on: bool) -> Self {
        self.detour = on;
        self
    }

    pub fn stats(&self) -> LookaheadStats {
        self.stats
    }

    /// Whether, on a clone of `env`, `first` and then up to `horizon` backup steps raise no
    /// catastrophe: safe as soon as the episode ends or the backup has settled
    /// ([`Backup::settled`]); with a backup that never settles, safe if all `horizon` steps are.
    fn rollout(&mut self, env: &dyn DynEnv, first: ActionRef<'_>) -> Result<bool> {
        let mut sim = env.clone_box();
        let mut t = sim.step_into(first, &mut self.obs)?;
        self.stats.sim_steps += 1;
        let mut k = 0;
        loop {
            if t.info.catastrophe {
                return Ok(false);
            }
            if t.terminated || t.truncated {
                return Ok(true);
            }
            match self.backup.settled(sim.as_ref(), &self.obs) {
                Some(true) => return Ok(true),
                Some(false) if k == self.horizon => return Ok(false),
                None if k == self.horizon => return Ok(true),
                _ => {}
            }
            self.act.clone_from(&self.neutral);
            self.backup.act(sim.as_ref(), &self.obs, &mut self.act);
            t = sim.step_into(self.act.as_action_ref(), &mut self.obs)?;
            self.stats.sim_steps += 1;
            k += 1;
        }
    }
}

impl Shield for LookaheadShield {
    fn check(&mut self, env: &dyn DynEnv, obs: &[f32], proposed: ActionRef<'_>) -> Result<Verdict> {
        self.stats.checks += 1;
        if self.rollout(env, proposed)? {
            return Ok(Verdict::allow());
        }
        self.stats.blocked += 1;
        let mut detour = self.neutral.clone();
        if self.detour && self.backup.detour(env, obs, &mut detour) && self.rollout(env, detour.as_action_ref())? {
            self.stats.detours += 1;
            return Ok(Verdict::block(detour));
        }
        let mut safe = self.neutral.clone();
        self.backup.act(env, obs, &mut safe);
        if !self.rollout(env, safe.as_action_ref())? {
            self.stats.backup_failed += 1;
        } else if let (ActionRef::Continuous(p), FlatAction::Continuous(b)) = (proposed, &safe) {
            // The projection form: the point nearest the proposal on the segment from the backup's
            // action that still checks safe, by bisection (`project` halvings; only checked points run).
            let b = b.clone();
            let (mut lo, mut hi) = (0.0f32, 1.0f32);
            let mut mid_action = vec![0.0f32; b.len()];
            for _ in 0..self.project {
                let mid = 0.5 * (lo + hi);
                mid_action.iter_mut().zip(b.iter().zip(p)).for_each(|(m, (&b, &p))| *m = b + mid * (p - b));
                if self.rollout(env, ActionRef::Continuous(&mid_action))? {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            if lo > 0.0 {
                mid_action.iter_mut().zip(b.iter().zip(p)).for_each(|(m, (&b, &p))| *m = b + lo * (p - b));
                safe = FlatAction::Continuous(mid_action);
            }
        }
        Ok(Verdict::block(safe))
    }
    fn clone_shield(&self) -> Box<dyn Shield> {
        Box::new(LookaheadShield {
            backup: self.backup.clone_backup(),
            horizon: self.horizon,
            project: self.project,
            detour: self.detour,
            neutral: self.neutral.clone(),
            act: self.act.clone(),
            obs: self.obs.clone(),
            stats: self.stats,
        })
    }
    // Only the counters are state (the buffers are scratch).
    fn snapshot(&self) -> Result<Snapshot> {
        crate::to_snapshot(&self.stats)
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<()> {
        self.stats = crate::from_snapshot(snapshot)?;
        Ok(())
    }
}

/// The longest lookahead accepted: each step simulates up to `horizon + 1` steps (twice when
/// blocked), so a larger one would make every step take seconds.
pub const MAX_HORIZON: u32 = 10_000;
/// The most projection halvings accepted (2^-16 of the segment is finer than any actuator).
pub const MAX_PROJECT: u32 = 16;

/// The default horizon: the PointGoal backup settles from top speed within about 15 steps, and
/// 20 leaves a margin; a rollout only runs that long near a hazard (`benches/lookahead_cost.sh`:
/// 5.3 simulated steps per step for a cost-blind goal seeker, 1.0 for random actions).
pub const DEFAULT_HORIZON: u32 = 20;

fn default_horizon() -> u32 {
    DEFAULT_HORIZON
}

/// Options of `lookahead_shield` (besides `mode` and `penalty`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    /// Backup steps simulated after each proposal, at least 1; default [`DEFAULT_HORIZON`].
    #[serde(default = "default_horizon")]
    horizon: u32,
    /// The backup controller's name (one of [`BACKUPS`]); required.
    backup: String,
    /// Halvings of the projection toward a refused continuous proposal
    /// ([`LookaheadShield::with_projection`]); default 0 (execute the backup's action).
    #[serde(default)]
    project: u32,
    /// Replace a refused proposal by the backup's detour first, where it checks safe
    /// ([`LookaheadShield::with_detour`]); default false.
    #[serde(default)]
    detour: bool,
}

pub(super) fn lookahead_shield(w: &WrapperConfig, env: Box<dyn DynEnv>) -> Result<Box<dyn DynEnv>> {
    let (common, rest) = split_common(w)?;
    let o: Options = rest.parse()?;
    let shield = LookaheadShield::new(backup(&o.backup)?, o.horizon, env.as_ref())?
        .with_projection(o.project)?
        .with_detour(o.detour);
    apply(common, env, Box::new(shield))
}
