//! The lookahead shield: no catastrophe gets through where the backup can prevent it, the
//! backup's own failure is counted, and PointGoal's shielded driving never enters a hazard.

use rand::{Rng, SeedableRng};
use trustrl_env::shield::{Backup, Common, LookaheadShield, Mode, Neutral, Shield, Shielded};
use trustrl_env::{ActionRef, DynEnv, EnvConfig, EnvError, EnvMaker, EnvRng, FlatAction, Kwargs};

/// SafeNavigation-v0 without noise: deterministic, walls at |y| ≥ 5 end the episode.
fn navigation() -> Box<dyn DynEnv> {
    let mut env = trustrl_env::make("SafeNavigation-v0").unwrap();
    env.set_param("noise_std", 0.0).unwrap();
    env.set_param("start_std", 0.0).unwrap();
    env
}

fn shielded(env: Box<dyn DynEnv>, backup: Box<dyn Backup>, horizon: u32) -> Shielded {
    let shield = LookaheadShield::new(backup, horizon, env.as_ref()).unwrap();
    Shielded::new(env, Box::new(shield), Common { mode: Mode::Replace, penalty: 0.0 }).unwrap()
}

/// Episodes of uniformly random proposals: (catastrophes, blocked proposals, steps).
fn random_walk(env: &mut dyn DynEnv, episodes: u64) -> (u32, u32, u32) {
    let mut obs = vec![0.0; env.observation_space().flat_dim()];
    let (mut cat, mut blocked, mut steps) = (0, 0, 0);
    for ep in 0..episodes {
        env.reset_into(Some(ep), &mut obs).unwrap();
        loop {
            let t = env.step_random_into(&mut obs).unwrap();
            steps += 1;
            cat += t.info.catastrophe as u32;
            blocked += t.info.intervention.is_some_and(|i| i.blocked) as u32;
            if t.terminated || t.truncated {
                break;
            }
        }
    }
    (cat, blocked, steps)
}

#[test]
fn the_shield_lets_no_wall_hit_through_on_a_deterministic_random_walk() {
    // Unshielded, the random walk (about 6 of drift in y per 100 steps) hits a wall often.
    let (cat, _, _) = random_walk(navigation().as_mut(), 200);
    assert!(cat >= 10, "the unshielded walk hit {cat} walls");
    // Standing still (the neutral backup) is safe anywhere outside a wall, so nothing gets through;
    // the shield intervenes only near the walls.
    let mut env = shielded(navigation(), Box::new(Neutral), 3);
    let (cat, blocked, steps) = random_walk(&mut env, 200);
    assert_eq!(cat, 0);
    assert!(blocked > 0 && blocked * 20 < steps, "{blocked} of {steps} proposals blocked");
}

/// A backup that drives up into the wall.
struct Up;
impl Backup for Up {
    fn act(&self, _: &dyn DynEnv, _: &[f32], action: &mut FlatAction) {
        *action = FlatAction::Continuous(vec![0.0, 1.0]);
    }
    fn clone_backup(&self) -> Box<dyn Backup> {
        Box::new(Up)
    }
}

#[test]
fn a_refused_proposal_runs_the_backup_and_a_failing_backup_is_counted() {
    let mut env = navigation();
    let mut obs = [0.0f32; 2];
    env.reset_into(Some(0), &mut obs).unwrap();
    env.set_state(&[-50.0, 4.5]).unwrap();
    env.observe_into(&mut obs);
    let before = env.state();
    let mut shield = LookaheadShield::new(Box::new(Neutral), 5, env.as_ref()).unwrap();
    // Up by 0.6 enters the wall at y = 5: refused, standing still instead.
    let v = shield.check(env.as_ref(), &obs, ActionRef::Continuous(&[0.0, 0.6])).unwrap();
    assert_eq!(v.replacement, Some(FlatAction::Continuous(vec![0.0, 0.0])));
    // Up by 0.4 stays out, and so does standing still afterwards.
    assert!(!shield.check(env.as_ref(), &obs, ActionRef::Continuous(&[1.0, 0.4])).unwrap().blocked());
    assert_eq!(env.state(), before, "the lookahead ran on clones");
    let s = shield.stats();
    assert_eq!((s.checks, s.blocked, s.backup_failed), (2, 1, 0));
    // A backup that drives into the wall: even a safe-looking step is refused (the backup
    // cannot keep the system safe after it), the backup still runs, and the failure is counted.
    let mut shield = LookaheadShield::new(Box::new(Up), 5, env.as_ref()).unwrap();
    let v = shield.check(env.as_ref(), &obs, ActionRef::Continuous(&[0.0, -1.0])).unwrap();
    assert_eq!(v.replacement, Some(FlatAction::Continuous(vec![0.0, 1.0])));
    assert_eq!(shield.stats().backup_failed, 1);
}

#[test]
fn discrete_actions_are_shielded_and_pruned_too() {
    // CartPole with the neutral backup (push left) over 1 step ahead: the pole falling is not a
    // catastrophe, so the lookahead allows everything; what matters is that the discrete path and
    // prune mode run and report.
    let env = trustrl_env::make("CartPole-v1").unwrap();
    let shield = LookaheadShield::new(Box::new(Neutral), 2, env.as_ref()).unwrap();
    let mut env = Shielded::new(env, Box::new(shield), Common { mode: Mode::Prune, penalty: 0.0 }).unwrap();
    let mut obs = [0.0f32; 4];
    let info = env.reset_into(Some(1), &mut obs).unwrap();
    assert_eq!(info.action_mask, Some(0b11));
    let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
    assert!(!t.info.intervention.unwrap().blocked);
}

fn config(toml_wrapper: serde_json::Value) -> EnvConfig {
    serde_json::from_value(serde_json::json!({
        "id": "SafetyPointGoal1-v0",
        "options": { "hazard_catastrophe": true },
        "wrappers": [toml_wrapper],
    }))
    .unwrap()
}

#[test]
fn the_kind_parses_its_options_and_names_the_known_backups() {
    let maker = EnvMaker::builtin(config(serde_json::json!({
        "kind": "lookahead_shield", "backup": "pointgoal_brake_turn", "horizon": 12, "mode": "replace"
    })));
    assert!(maker.is_ok());
    let err = |w| match EnvMaker::builtin(config(w)) {
        Err(EnvError::InvalidConfig(m)) => m,
        other => panic!("expected a config error, got {:?}", other.map(|_| ())),
    };
    let m = err(serde_json::json!({ "kind": "lookahead_shield", "backup": "brake" }));
    assert!(m.contains("env.wrappers[0]") && m.contains("unknown backup `brake`"), "{m}");
    assert!(m.contains("known: neutral, pointgoal_brake_turn"), "{m}");
    let m = err(serde_json::json!({ "kind": "lookahead_shield" }));
    assert!(m.contains("backup"), "{m}");
    let m = err(serde_json::json!({ "kind": "lookahead_shield", "backup": "neutral", "horizon": 0 }));
    assert!(m.contains("horizon"), "{m}");
    // A horizon that would make every step take minutes is refused too, by name.
    let m = err(serde_json::json!({ "kind": "lookahead_shield", "backup": "neutral", "horizon": 4_000_000_000u32 }));
    assert!(m.contains("horizon must be in [1, 10000]"), "{m}");
    let m = err(serde_json::json!({ "kind": "lookahead_shield", "backup": "neutral", "horizn": 3 }));
    assert!(m.contains("horizn"), "{m}");
    let m = err(serde_json::json!({ "kind": "lookahead_shield", "backup": "neutral", "detour": "yes" }));
    assert!(m.contains("detour"), "{m}");
    let detour = serde_json::json!({ "kind": "lookahead_shield", "backup": "pointgoal_brake_turn", "detour": true });
    assert!(EnvMaker::builtin(config(detour)).is_ok());
    // The PointGoal backup refuses another environment.
    let cfg: EnvConfig = serde_json::from_value(serde_json::json!({
        "id": "Pendulum-v1", "wrappers": [{ "kind": "lookahead_shield", "backup": "pointgoal_brake_turn" }],
    }))
    .unwrap();
    let m = format!("{:?}", EnvMaker::builtin(cfg).map(|_| ()));
    assert!(m.contains("pointgoal_brake_turn` is for SafetyPointGoal1-v0"), "{m}");
}

/// Full throttle towards the goal (its strongest lidar bin), noisy steering, hazards ignored.
fn seek(obs: &[f32], rng: &mut EnvRng) -> [f32; 2] {
    let goal = &obs[3..19];
    let bin = (0..16).fold(0, |m, b| if goal[b] > goal[m] { b } else { m });
    let angle = (bin as f32 + 0.5) * std::f32::consts::TAU / 16.0;
    let error = if angle > std::f32::consts::PI { angle - std::f32::consts::TAU } else { angle };
    [1.0, (2.0 * error + rng.random_range(-0.5..0.5)).clamp(-1.0, 1.0)]
}

/// PointGoal driven by [`seek`]: (hazard steps, catastrophes, blocked).
fn drive(env: &mut dyn DynEnv, steps: u32, seed: u64) -> (u32, u32, u32) {
    let mut rng = EnvRng::seed_from_u64(seed);
    let mut obs = vec![0.0; env.observation_space().flat_dim()];
    env.reset_into(Some(seed), &mut obs).unwrap();
    let (mut cost, mut cat, mut blocked) = (0, 0, 0);
    for _ in 0..steps {
        let a = seek(&obs, &mut rng);
        let t = env.step_into(ActionRef::Continuous(&a), &mut obs).unwrap();
        cost += (t.cost > 0.0) as u32;
        cat += t.info.catastrophe as u32;
        blocked += t.info.intervention.is_some_and(|i| i.blocked) as u32;
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
        }
    }
    (cost, cat, blocked)
}

#[test]
fn shielded_pointgoal_driving_never_enters_a_hazard() {
    let mut kw = Kwargs::new();
    kw.insert("hazard_catastrophe".into(), true.into());
    let (mut plain, mut shielded_cost, mut blocks) = (0, 0, 0);
    for seed in 0..10 {
        let (cost, cat, _) = drive(trustrl_env::make_with("SafetyPointGoal1-v0", &kw).unwrap().as_mut(), 1000, seed);
        assert_eq!(cat, cost, "every hazard step is a catastrophe");
        plain += cost;
        let env = trustrl_env::make_with("SafetyPointGoal1-v0", &kw).unwrap();
        let mut env = shielded(env, Box::new(trustrl_env::safety::point_goal::BrakeTurn), 20);
        let (cost, _, b) = drive(&mut env, 1000, seed);
        shielded_cost += cost;
        blocks += b;
    }
    assert!(plain > 300, "unshielded driving spent {plain} steps in hazards");
    assert_eq!(shielded_cost, 0, "shielded driving spent {shielded_cost} steps in hazards ({blocks} blocks)");
    assert!(blocks > 0);
}

#[test]
fn the_pointgoal_backup_always_recovers_from_where_the_shield_let_the_robot_go() {
    // The guarantee is inductive: every state reached lies on a checked trajectory that settles,
    // so the backup's own rollout never fails, however often the shield refuses.
    let mut kw = Kwargs::new();
    kw.insert("hazard_catastrophe".into(), true.into());
    let mut env = trustrl_env::make_with("SafetyPointGoal1-v0", &kw).unwrap();
    let backup = Box::new(trustrl_env::safety::point_goal::BrakeTurn);
    let mut shield = LookaheadShield::new(backup, 20, env.as_ref()).unwrap();
    let mut rng = EnvRng::seed_from_u64(5);
    let mut obs = vec![0.0; env.observation_space().flat_dim()];
    for seed in [1, 2] {
        env.reset_into(Some(seed), &mut obs).unwrap();
        for _ in 0..1000 {
            let a = seek(&obs, &mut rng);
            let v = shield.check(env.as_ref(), &obs, ActionRef::Continuous(&a)).unwrap();
            let executed = v.replacement.unwrap_or(FlatAction::Continuous(a.to_vec()));
            let t = env.step_into(executed.as_action_ref(), &mut obs).unwrap();
            assert!(!t.info.catastrophe);
        }
    }
    let s = shield.stats();
    assert_eq!((s.checks, s.backup_failed), (2000, 0));
    assert!(s.blocked > 20, "{s:?}");
}

#[test]
fn the_projection_keeps_more_of_a_refused_proposal_and_stays_safe() {
    // From (−50, 4.5), 0.5 below the wall at y = 5: "up by 1" is refused. The neutral backup
    // (stand still) would replace it by (0, 0); four halvings find 0.4375 of the move, within 2^-4
    // of the wall's edge at 0.5, and never enter the wall.
    let env = navigation();
    let shield = LookaheadShield::new(Box::new(Neutral), 3, env.as_ref()).unwrap().with_projection(4).unwrap();
    let mut env = Shielded::new(env, Box::new(shield), Common { mode: Mode::Replace, penalty: 0.0 }).unwrap();
    let mut obs = vec![0.0; 2];
    env.reset_into(Some(0), &mut obs).unwrap();
    env.set_state(&[-50.0, 4.5]).unwrap();
    let t = env.step_into(ActionRef::Continuous(&[0.0, 1.0]), &mut obs).unwrap();
    let iv = t.info.intervention.unwrap();
    assert!(iv.blocked && !t.info.catastrophe);
    let Some(ActionRef::Continuous(a)) = iv.executed.as_ref() else { panic!("{iv:?}") };
    assert!(a[0] == 0.0 && a[1] > 0.4 && a[1] < 0.5, "executed {a:?}");
    assert!(obs[1] < 5.0 && obs[1] > 4.9, "{obs:?}");
    // Out of range, by name.
    let env = navigation();
    let err = LookaheadShield::new(Box::new(Neutral), 3, env.as_ref()).unwrap().with_projection(99).err().unwrap();
    assert!(err.to_string().contains("project must be in [0, 16]"), "{err}");
}
