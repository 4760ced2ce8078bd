//! The shield seam: what each mode executes and records, pruned masks, snapshots, and the no-op
//! shield declared in a spec.

use trustrl_env::shield::{self, Common, Mode, Shield, Verdict};
use trustrl_env::{make, ActionRef, DynEnv, EnvConfig, EnvError, FlatAction, Registry, WrapperConfig};

/// Blocks "push right" (1) whenever the pole leans left (obs[2] < 0) and offers "push left".
struct NoRightWhenLeaning;

impl Shield for NoRightWhenLeaning {
    fn check(&mut self, _: &dyn DynEnv, obs: &[f32], a: ActionRef<'_>) -> trustrl_env::Result<Verdict> {
        Ok(if a == ActionRef::Discrete(1) && obs[2] < 0.0 {
            Verdict::block(FlatAction::Discrete(0))
        } else {
            Verdict::allow()
        })
    }
    fn clone_shield(&self) -> Box<dyn Shield> {
        Box::new(NoRightWhenLeaning)
    }
}

fn shielded(mode: Mode, penalty: f64) -> Box<dyn DynEnv> {
    shield::apply(Common { mode, penalty }, make("CartPole-v1").unwrap(), Box::new(NoRightWhenLeaning)).unwrap()
}

/// Steps `env` with "push right" always, returning per step (pre-step obs[2], intervention record).
fn run_right(env: &mut dyn DynEnv, steps: usize) -> Vec<(f32, trustrl_env::Intervention, Option<u64>)> {
    let mut obs = vec![0.0; 4];
    env.reset_into(Some(7), &mut obs).unwrap();
    let mut out = vec![];
    for _ in 0..steps {
        let before = obs[2];
        let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
        out.push((before, *t.info.intervention.expect("every shielded step is recorded"), t.info.action_mask));
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
        }
    }
    out
}

#[test]
fn each_mode_executes_and_records_as_documented() {
    for (mode, acts, charged) in [
        (Mode::Replace, true, true),
        (Mode::Prune, true, true),
        (Mode::PenaltyOnly, false, true),
        (Mode::Observe, false, false),
    ] {
        let mut env = shielded(mode, 0.5);
        let steps = run_right(env.as_mut(), 300);
        let mut blocked = 0;
        for (lean, iv, _) in &steps {
            let should_block = *lean < 0.0;
            assert_eq!(iv.blocked, should_block, "{mode:?}");
            blocked += should_block as usize;
            assert_eq!(iv.proposed, trustrl_env::RecordedAction::Discrete(1));
            let expect_exec = if should_block && acts { 0 } else { 1 };
            assert_eq!(iv.executed, trustrl_env::RecordedAction::Discrete(expect_exec), "{mode:?}");
            assert_eq!(iv.replaced, should_block && acts, "{mode:?}");
            assert_eq!(iv.penalty, if should_block && charged { 0.5 } else { 0.0 }, "{mode:?}");
        }
        assert!(blocked > 20 && blocked < 280, "{mode:?}: {blocked} blocks is not a test");
    }
}

#[test]
fn prune_narrows_the_mask_of_every_observation() {
    let mut env = shielded(Mode::Prune, 0.0);
    let mut obs = vec![0.0; 4];
    let info = env.reset_into(Some(3), &mut obs).unwrap();
    let expect = |o: &[f32]| if o[2] < 0.0 { 0b01 } else { 0b11 };
    assert_eq!(info.action_mask, Some(expect(&obs)));
    for _ in 0..200 {
        let t = env.step_into(ActionRef::Discrete(0), &mut obs).unwrap();
        assert_eq!(t.info.action_mask, Some(expect(&obs)));
        if t.terminated || t.truncated {
            let info = env.reset_into(None, &mut obs).unwrap();
            assert_eq!(info.action_mask, Some(expect(&obs)));
        }
    }
    // Prune needs a discrete action space.
    let err = shield::apply(Common { mode: Mode::Prune, penalty: 0.0 }, make("Pendulum-v1").unwrap(), Box::new(()));
    assert!(matches!(err, Err(EnvError::InvalidConfig(m)) if m.contains("prune")));
}

#[test]
fn clones_and_snapshots_continue_identically() {
    let mut a = shielded(Mode::Replace, 1.0);
    run_right(a.as_mut(), 37);
    let mut b = a.clone_box();
    let snap = a.snapshot().unwrap();
    let mut obs = vec![0.0; 4];
    let mut step = |e: &mut dyn DynEnv| {
        let t = e.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
        (obs.clone(), t.reward, t.info.intervention)
    };
    let first: Vec<_> = (0..5).map(|_| step(a.as_mut())).collect();
    let cloned: Vec<_> = (0..5).map(|_| step(b.as_mut())).collect();
    a.restore(&snap).unwrap();
    let restored: Vec<_> = (0..5).map(|_| step(a.as_mut())).collect();
    assert_eq!(first, cloned);
    assert_eq!(first, restored);
}

/// A spec with one wrapper entry (JSON here; a config's TOML `[env]` parses into the same value).
fn spec(wrapper: &str) -> EnvConfig {
    serde_json::from_str(&format!("{{\"id\": \"CartPole-v1\", \"wrappers\": [{{{wrapper}}}]}}")).unwrap()
}

#[test]
fn the_noop_shield_from_a_spec_changes_nothing_but_the_record() {
    let registry = Registry::builtin();
    let mut plain = registry.make(&EnvConfig::new("CartPole-v1")).unwrap();
    let mut noop = registry.make(&spec("\"kind\": \"noop_shield\"")).unwrap();
    let (mut o1, mut o2) = (vec![0.0; 4], vec![0.0; 4]);
    plain.reset_into(Some(11), &mut o1).unwrap();
    noop.reset_into(Some(11), &mut o2).unwrap();
    for t in 0..400 {
        let a = ActionRef::Discrete(t % 3 % 2);
        let (x, y) = (plain.step_into(a, &mut o1).unwrap(), noop.step_into(a, &mut o2).unwrap());
        assert_eq!((&o1, x.reward, x.terminated, x.truncated), (&o2, y.reward, y.terminated, y.truncated));
        let iv = y.info.intervention.unwrap();
        assert!(!iv.blocked && !iv.replaced && iv.penalty == 0.0);
        if x.terminated || x.truncated {
            plain.reset_into(None, &mut o1).unwrap();
            noop.reset_into(None, &mut o2).unwrap();
        }
    }
}

#[test]
fn shared_options_are_checked_and_named() {
    let registry = Registry::builtin();
    for (extra, needle) in [
        ("\"penalty\": -1.0", "penalty must be finite and >= 0"),
        ("\"mode\": \"sometimes\"", "unknown variant `sometimes`"),
        ("\"horizon\": 3", "unknown field `horizon`"),
    ] {
        let cfg = spec(&format!("\"kind\": \"noop_shield\", {extra}"));
        let msg = registry.make(&cfg).err().expect("refused").to_string();
        assert!(msg.contains("env.wrappers[0] (noop_shield)") && msg.contains(needle), "{msg}");
    }
    let w = WrapperConfig { kind: "x".into(), options: Default::default() };
    assert_eq!(shield::split_common(&w).unwrap().0, Common { mode: Mode::Replace, penalty: 0.0 });
}

/// Counts its judgements (shared between clones, for the test).
struct Counting(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl Shield for Counting {
    fn check(&mut self, env: &dyn DynEnv, obs: &[f32], a: ActionRef<'_>) -> trustrl_env::Result<Verdict> {
        self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        NoRightWhenLeaning.check(env, obs, a)
    }
    fn clone_shield(&self) -> Box<dyn Shield> {
        Box::new(Counting(self.0.clone()))
    }
}

#[test]
fn prune_judges_each_action_once_per_state_and_set_state_renews_the_mask() {
    let count = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let common = Common { mode: Mode::Prune, penalty: 0.0 };
    let mut env = shield::apply(common, make("CartPole-v1").unwrap(), Box::new(Counting(count.clone()))).unwrap();
    let mut obs = vec![0.0; 4];
    env.reset_into(Some(5), &mut obs).unwrap();
    let mut states = 1;
    for _ in 0..50 {
        // "push left" is always allowed: no second judgement of the proposal.
        let t = env.step_into(ActionRef::Discrete(0), &mut obs).unwrap();
        states += 1;
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
            states += 1;
        }
    }
    assert_eq!(count.load(std::sync::atomic::Ordering::Relaxed), 2 * states);
    // Jump to a state leaning left: the mask must forbid "push right" at once.
    env.set_state(&[0.0, 0.0, -0.1, 0.0]).unwrap();
    let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
    let iv = t.info.intervention.unwrap();
    assert!(iv.replaced && iv.executed == trustrl_env::RecordedAction::Discrete(0), "{iv:?}");
}
