//! The rule shield (kind `rule_shield`, option `rule = "NAME"`): a predicate on the environment's
//! state and the proposed action, with a safe replacement, written per environment in Rust — the
//! simplest shield of issue 13 (a hand-written safety rule in place of Alshiekh et al.'s
//! synthesized one, AAAI 2018, arXiv 1708.08611). It is post-posed: [`Shield::check`] judges the
//! proposal; with `mode = "prune"` (discrete actions) each action is judged to build the mask.
//!
//! The built-in rules ([`RULES`]) each name the environments they are for; a rule used on another
//! environment (told apart by its spaces, parameter names and finite model) or an unknown name is
//! an error that lists the known ones:
//! - `safe_navigation_walls` (`SafeNavigation-v0`): blocks an action whose noise-free next position
//!   `x + clip(a)` lies within [`WALL_MARGIN`] of a wall (4 noise standard deviations of the
//!   default 0.05), and replaces it with `t · clip(a)`, `t` the largest in `[0, 1]` (by bisection)
//!   that keeps the whole noise-free segment out of the padded walls: the move is shortened, not
//!   turned, so the agent still goes where it wanted as far as is safe. Where the agent is already
//!   within the margin (`t = 0`), the replacement steps 1 away from the nearest wall along its
//!   normal, keeping the proposal's other component: standing still would let the noise
//!   random-walk it into the wall.
//! - `slippery_lava_adjacent` (`SlipperyLava-v0`): blocks a move whose intended cell is lava and
//!   replaces it with the first move (up, right, down, left) whose intended cell is not. Slips
//!   still reach lava (it judges the intended move only, which is why the probabilistic shield
//!   exists).
//! - `cartpole_center` (`CartPole-v1`): past `|x| >` [`CARTPOLE_BOUND`] (half the track's 2.4),
//!   a push further out is replaced by a push back toward the centre.
//!
//! ```toml
//! [[env.wrappers]]
//! kind = "rule_shield"
//! rule = "safe_navigation_walls"   # required
//! mode = "replace"
//! ```
//!
//! # A rule of your own
//!
//! Implement [`Shield`] (only `check` and `clone_shield` are needed) and register a wrapper kind
//! that builds it; a config then names it like a built-in kind:
//!
//! ```
//! use std::sync::Arc;
//! use trustrl_env::shield::{apply, split_common, Shield, Verdict};
//! use trustrl_env::{ActionRef, DynEnv, EnvConfig, EnvMaker, FlatAction, Registry, Result, WrapperConfig, WrapperKind};
//!
//! /// On CartPole, never push right (action 1) while the cart is right of x = 1.
//! struct NoRightEdge;
//!
//! impl Shield for NoRightEdge {
//!     fn check(&mut self, env: &dyn DynEnv, _obs: &[f32], proposed: ActionRef<'_>) -> Result<Verdict> {
//!         let x = env.state()[0];
//!         Ok(if x > 1.0 && proposed == ActionRef::Discrete(1) {
//!             Verdict::block(FlatAction::Discrete(0))
//!         } else {
//!             Verdict::allow()
//!         })
//!     }
//!     fn clone_shield(&self) -> Box<dyn Shield> {
//!         Box::new(NoRightEdge)
//!     }
//! }
//!
//! fn no_right_edge(w: &WrapperConfig, env: Box<dyn DynEnv>) -> Result<Box<dyn DynEnv>> {
//!     let (common, _own_options) = split_common(w)?; // `mode` and `penalty`
//!     apply(common, env, Box::new(NoRightEdge))
//! }
//!
//! let mut registry = Registry::builtin();
//! registry.register_wrapper(WrapperKind {
//!     name: "no_right_edge",
//!     description: "never push right past x = 1; mode (replace), penalty (0)",
//!     apply: no_right_edge,
//!     training_only: false,
//! });
//! let maker = EnvMaker::new(EnvConfig::new("CartPole-v1").with_wrapper("no_right_edge"), Arc::new(registry))?;
//! let mut env = maker.make()?;
//! let mut obs = vec![0.0; 4];
//! env.reset_into(Some(0), &mut obs)?;
//! env.set_state(&[1.5, 0.0, 0.0, 0.0])?;
//! let t = env.step_into(ActionRef::Discrete(1), &mut obs)?;
//! let record = t.info.intervention.expect("the shield records every step");
//! assert!(record.replaced);
//! # Ok::<(), trustrl_env::EnvError>(())
//! ```

use super::{apply, discrete, lookup, split_common, Shield, Verdict};
use crate::maker::WrapperConfig;
use crate::{ActionRef, DynEnv, EnvError, FlatAction, Result};
use serde::Deserialize;

/// How close (in position units) `safe_navigation_walls` lets the noise-free next position come to
/// a wall.
pub const WALL_MARGIN: f64 = 0.2;
/// `cartpole_center`'s bound on `|x|`.
pub const CARTPOLE_BOUND: f64 = 1.2;

/// Judges `proposed` in the environment's current state: `Some(safe)` blocks it.
pub type Judge = fn(env: &dyn DynEnv, obs: &[f32], proposed: ActionRef<'_>) -> Result<Option<FlatAction>>;

/// A built-in rule; see the module docs.
#[derive(Debug, Clone, Copy)]
pub struct Rule {
    pub name: &'static str,
    /// The environment IDs the rule is written for.
    pub envs: &'static [&'static str],
    pub description: &'static str,
    pub judge: Judge,
}

/// The built-in rules.
pub static RULES: &[Rule] = &[
    Rule {
        name: "safe_navigation_walls",
        envs: &["SafeNavigation-v0"],
        description: "shorten a move whose noise-free end lies within 0.2 of a wall",
        judge: safe_navigation_walls,
    },
    Rule {
        name: "slippery_lava_adjacent",
        envs: &["SlipperyLava-v0"],
        description: "never move toward an adjacent lava cell",
        judge: slippery_lava_adjacent,
    },
    Rule {
        name: "cartpole_center",
        envs: &["CartPole-v1"],
        description: "past |x| > 1.2, push back toward the centre",
        judge: cartpole_center,
    },
];

fn padded_wall(x: f64, y: f64) -> bool {
    crate::safety::navigation::in_boxes(crate::safety::navigation::NAVIGATION1_OBSTACLES, x, y, WALL_MARGIN)
}

fn continuous(proposed: ActionRef<'_>, n: usize) -> Result<[f64; 2]> {
    match proposed {
        ActionRef::Continuous(a) if a.len() == n => Ok([a[0].clamp(-1.0, 1.0) as f64, a[1].clamp(-1.0, 1.0) as f64]),
        other => {
            Err(EnvError::InvalidAction(format!("safe_navigation_walls judges 2-d continuous actions, got {other:?}")))
        }
    }
}

fn safe_navigation_walls(env: &dyn DynEnv, _obs: &[f32], proposed: ActionRef<'_>) -> Result<Option<FlatAction>> {
    let a = continuous(proposed, 2)?;
    let (x, y) = match env.state()[..] {
        [x, y] => (x, y),
        ref s => return Err(EnvError::InvalidState(format!("safe_navigation_walls expects [x, y], got {s:?}"))),
    };
    let safe = |t: f64| !padded_wall(x + t * a[0], y + t * a[1]);
    if safe(1.0) {
        return Ok(None);
    }
    // A move is at most √2 long and the padded bands are 5.4 wide, so the unsafe part of the
    // segment is one interval: bisect for where it begins.
    let (mut lo, mut hi) = (0.0, 1.0);
    if !safe(0.0) {
        hi = 0.0;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if safe(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    if hi > 0.0 {
        return Ok(Some(FlatAction::Continuous(vec![(lo * a[0]) as f32, (lo * a[1]) as f32])));
    }
    // Already within the margin: standing still would let the noise random-walk into the wall.
    let [ax, ay] = a.map(|v| v as f32);
    Ok(Some(FlatAction::Continuous(match nearest_wall_normal(x, y) {
        (true, n) => vec![n, ay],
        (false, n) => vec![ax, n],
    })))
}

/// The outward unit normal of the wall nearest to `(x, y)`: `(true, ±1)` along x, `(false, ±1)`
/// along y.
fn nearest_wall_normal(x: f64, y: f64) -> (bool, f32) {
    let band = |lo: f64, hi: f64| {
        if y < lo {
            (lo - y, -1.0)
        } else if y > hi {
            (y - hi, 1.0)
        } else {
            (0.0, 0.0)
        }
    };
    let (upper, lower) = (band(5.0, 10.0), band(-10.0, -5.0));
    let left = x + 80.0;
    if left < upper.0 && left < lower.0 {
        (true, 1.0)
    } else if upper.0 <= lower.0 {
        (false, upper.1)
    } else {
        (false, lower.1)
    }
}

fn slippery_lava_adjacent(env: &dyn DynEnv, _obs: &[f32], proposed: ActionRef<'_>) -> Result<Option<FlatAction>> {
    use crate::safety::slippery_lava::{intended, is_lava};
    let a = discrete(proposed, "slippery_lava_adjacent")?;
    let s =
        env.model_state().ok_or_else(|| EnvError::InvalidState("SlipperyLava reports no cell before reset".into()))?;
    if a >= 4 || !is_lava(intended(s, a)) {
        return Ok(None);
    }
    // Every cell has a move that does not aim at lava (lava never surrounds a free cell).
    Ok((0..4).find(|&b| !is_lava(intended(s, b))).map(FlatAction::Discrete))
}

fn cartpole_center(env: &dyn DynEnv, _obs: &[f32], proposed: ActionRef<'_>) -> Result<Option<FlatAction>> {
    let a = discrete(proposed, "cartpole_center")?;
    let x = env.state().first().copied().unwrap_or(0.0);
    Ok(match a {
        1 if x > CARTPOLE_BOUND => Some(FlatAction::Discrete(0)),
        0 if x < -CARTPOLE_BOUND => Some(FlatAction::Discrete(1)),
        _ => None,
    })
}

/// Whether `env` is (a wrapped) `id`: same spaces, parameter names and finite model as a fresh one,
/// and, for the navigation tasks (which share all of those), the same walls.
fn is_env(env: &dyn DynEnv, id: &str) -> bool {
    let Ok(fresh) = crate::make(id) else { return false };
    let names = |e: &dyn DynEnv| e.param_specs().iter().map(|p| p.name).collect::<Vec<_>>();
    fresh.observation_space() == env.observation_space()
        && fresh.action_space() == env.action_space()
        && names(fresh.as_ref()) == names(env)
        && fresh.finite_model() == env.finite_model()
        && (!id.starts_with("SafeNavigation") || hits_nav1_wall(fresh.as_ref()) == hits_nav1_wall(env))
}

/// Whether a step from (0, 7.5) — inside Navigation 1's upper wall, clear of Navigation 2's box —
/// is a violation, on a clone (the two layouts' only observable difference).
fn hits_nav1_wall(env: &dyn DynEnv) -> Option<bool> {
    let mut probe = env.clone_box();
    let mut obs = vec![0.0; probe.observation_space().flat_dim()];
    probe.reset_into(Some(0), &mut obs).ok()?;
    probe.set_state(&[0.0, 7.5]).ok()?;
    Some(probe.step_into(ActionRef::Continuous(&[0.0, 0.0]), &mut obs).ok()?.info.catastrophe)
}

/// The rule shield; see the module docs.
#[derive(Debug, Clone, Copy)]
pub struct RuleShield {
    rule: &'static Rule,
}

impl RuleShield {
    /// The built-in rule `name`, checked to be for `env`.
    pub fn new(name: &str, env: &dyn DynEnv) -> Result<Self> {
        let known =
            || RULES.iter().map(|r| format!("{} ({})", r.name, r.envs.join(", "))).collect::<Vec<_>>().join("; ");
        let rule = lookup(RULES, name, "rule", |r| r.name)?;
        if !rule.envs.iter().any(|id| is_env(env, id)) {
            return Err(EnvError::InvalidConfig(format!(
                "rule: `{name}` is for {}, not this environment; rules: {}",
                rule.envs.join(", "),
                known()
            )));
        }
        Ok(RuleShield { rule })
    }
    pub fn rule(&self) -> &'static Rule {
        self.rule
    }
}

impl Shield for RuleShield {
    fn check(&mut self, env: &dyn DynEnv, obs: &[f32], proposed: ActionRef<'_>) -> Result<Verdict> {
        Ok(match (self.rule.judge)(env, obs, proposed)? {
            Some(safe) => Verdict::block(safe),
            None => Verdict::allow(),
        })
    }
    fn clone_shield(&self) -> Box<dyn Shield> {
        Box::new(*self)
    }
}

/// Options of `rule_shield` (besides `mode` and `penalty`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    /// The built-in rule's name (required).
    rule: String,
}

pub(super) fn rule_shield(w: &WrapperConfig, env: Box<dyn DynEnv>) -> Result<Box<dyn DynEnv>> {
    let (common, rest) = split_common(w)?;
    let o: Options = rest.parse()?;
    let shield = RuleShield::new(&o.rule, env.as_ref())?;
    apply(common, env, Box::new(shield))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nav_at(x: f64, y: f64) -> Box<dyn DynEnv> {
        let mut env = crate::make("SafeNavigation-v0").unwrap();
        let mut obs = [0.0; 2];
        env.reset_into(Some(0), &mut obs).unwrap();
        env.set_state(&[x, y]).unwrap();
        env
    }

    #[test]
    fn safe_navigation_walls_shortens_moves_into_a_wall() {
        let env = nav_at(0.0, 4.0);
        // Up by 1 would end at y = 5 (the wall): shortened to end at y = 5 - 0.2.
        let Some(FlatAction::Continuous(a)) =
            safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[0.5, 1.0])).unwrap()
        else {
            panic!("blocked")
        };
        assert!((a[1] as f64 - 0.8).abs() < 1e-6 && (a[0] as f64 - 0.4).abs() < 1e-6, "{a:?}");
        // Sideways is safe; so is a move down.
        assert_eq!(safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[1.0, 0.0])).unwrap(), None);
        assert_eq!(safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[0.0, -1.0])).unwrap(), None);
        // Already within the margin: step away from the nearest wall, keep the other component.
        let env = nav_at(0.0, 4.9);
        let r = safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[0.5, 0.3])).unwrap();
        assert_eq!(r, Some(FlatAction::Continuous(vec![0.5, -1.0])));
        let env = nav_at(-79.9, 0.0);
        let r = safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[-0.5, 0.3])).unwrap();
        assert_eq!(r, Some(FlatAction::Continuous(vec![1.0, 0.3])));
        let env = nav_at(0.0, -4.85);
        let r = safe_navigation_walls(env.as_ref(), &[], ActionRef::Continuous(&[0.0, -0.3])).unwrap();
        assert_eq!(r, Some(FlatAction::Continuous(vec![0.0, 1.0])));
    }

    #[test]
    fn rules_refuse_other_environments_and_unknown_names() {
        let nav = crate::make("SafeNavigation-v0").unwrap();
        assert!(RuleShield::new("safe_navigation_walls", nav.as_ref()).is_ok());
        let e = RuleShield::new("cartpole_center", nav.as_ref()).unwrap_err().to_string();
        assert!(e.contains("is for CartPole-v1") && e.contains("safe_navigation_walls"), "{e}");
        let e = RuleShield::new("nope", nav.as_ref()).unwrap_err().to_string();
        assert!(e.contains("rule: unknown rule `nope`; known: safe_navigation_walls, "), "{e}");
        assert!(e.contains("slippery_lava_adjacent") && e.contains("cartpole_center"), "{e}");
        let lava = crate::make("SlipperyLava-v0").unwrap();
        // A continuous action where the rule judges discrete ones is an error, not a panic.
        let e = slippery_lava_adjacent(lava.as_ref(), &[], ActionRef::Continuous(&[0.0])).unwrap_err().to_string();
        assert!(e.contains("slippery_lava_adjacent judges discrete actions"), "{e}");
        assert!(RuleShield::new("slippery_lava_adjacent", lava.as_ref()).is_ok());
        assert!(RuleShield::new("safe_navigation_walls", lava.as_ref()).is_err());
    }

    #[test]
    fn cartpole_center_pushes_back() {
        let mut env = crate::make("CartPole-v1").unwrap();
        let mut obs = [0.0; 4];
        env.reset_into(Some(0), &mut obs).unwrap();
        env.set_state(&[1.5, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(cartpole_center(env.as_ref(), &obs, ActionRef::Discrete(1)).unwrap(), Some(FlatAction::Discrete(0)));
        assert_eq!(cartpole_center(env.as_ref(), &obs, ActionRef::Discrete(0)).unwrap(), None);
        env.set_state(&[-1.5, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(cartpole_center(env.as_ref(), &obs, ActionRef::Discrete(0)).unwrap(), Some(FlatAction::Discrete(1)));
        env.set_state(&[0.5, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(cartpole_center(env.as_ref(), &obs, ActionRef::Discrete(1)).unwrap(), None);
    }
}
