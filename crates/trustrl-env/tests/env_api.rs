//! The environment contract: misuse errors, clipping, determinism, parameters, state export, registry.

use trustrl_env::classic::{CartPole, MountainCarContinuous, Pendulum};
use trustrl_env::toy_text::FrozenLake;
use trustrl_env::wrappers::TimeLimit;
use trustrl_env::{check_env, make, make_with, registry, ActionRef, Dyn, DynEnv, Env, EnvError, Kwargs};

fn obs_buf(env: &dyn DynEnv) -> Vec<f32> {
    vec![0.0; env.observation_space().flat_dim()]
}

#[test]
fn step_before_reset_is_an_error_for_every_env() {
    for spec in registry() {
        let mut env = make(spec.id).unwrap();
        let mut obs = obs_buf(env.as_ref());
        let zeros = vec![0.0; env.action_space().flat_dim()];
        let action = match env.action_space().as_discrete() {
            Some(_) => ActionRef::Discrete(0),
            None => ActionRef::Continuous(&zeros),
        };
        assert_eq!(env.step_into(action, &mut obs), Err(EnvError::StepBeforeReset), "{}", spec.id);
    }
}

#[test]
fn discrete_action_out_of_range_is_an_error() {
    for spec in registry() {
        let mut env = make(spec.id).unwrap();
        let Some(d) = env.action_space().as_discrete().copied() else { continue };
        let mut obs = obs_buf(env.as_ref());
        env.reset_into(Some(0), &mut obs).unwrap();
        let err = env.step_into(ActionRef::Discrete(d.n), &mut obs).unwrap_err();
        assert!(matches!(err, EnvError::InvalidAction(_)), "{}: {err:?}", spec.id);
        // A continuous action for a discrete env is a kind mismatch, also refused.
        assert!(matches!(env.step_into(ActionRef::Continuous(&[0.0]), &mut obs), Err(EnvError::InvalidAction(_))));
        // The refused actions did not advance the episode: a valid one still works.
        env.step_into(ActionRef::Discrete(0), &mut obs).unwrap();
    }
}

#[test]
fn continuous_nan_inf_and_wrong_length_are_errors() {
    for id in ["Pendulum-v1", "MountainCarContinuous-v0"] {
        let mut env = make(id).unwrap();
        let mut obs = obs_buf(env.as_ref());
        env.reset_into(Some(1), &mut obs).unwrap();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let e = env.step_into(ActionRef::Continuous(&[bad]), &mut obs).unwrap_err();
            assert!(matches!(e, EnvError::InvalidAction(_)), "{id} {bad}: {e:?}");
        }
        for bad in [&[][..], &[0.0, 0.0][..]] {
            let e = env.step_into(ActionRef::Continuous(bad), &mut obs).unwrap_err();
            assert!(matches!(e, EnvError::InvalidAction(ref m) if m.contains("expected 1")), "{id}: {e:?}");
        }
        assert!(matches!(env.step_into(ActionRef::Discrete(0), &mut obs), Err(EnvError::InvalidAction(_))));
    }
}

#[test]
fn step_after_termination_and_after_truncation_are_errors() {
    let mut env = TimeLimit::new(CartPole::new(), 500);
    env.reset(Some(0)).unwrap();
    let mut steps = 0;
    loop {
        steps += 1;
        let s = env.step(&1).unwrap();
        if s.terminated {
            assert!(!s.truncated);
            break;
        }
    }
    assert!(steps < 100, "always pushing right topples the pole quickly");
    assert_eq!(env.step(&1), Err(EnvError::EpisodeEnded));
    env.reset(None).unwrap();
    env.step(&0).unwrap();

    let mut env = make("Pendulum-v1").unwrap();
    let mut obs = obs_buf(env.as_ref());
    env.reset_into(Some(0), &mut obs).unwrap();
    for t in 1..=200 {
        let tr = env.step_into(ActionRef::Continuous(&[0.0]), &mut obs).unwrap();
        assert_eq!(tr.truncated, t == 200, "Pendulum-v1 truncates at exactly 200 steps");
        assert!(!tr.terminated, "Pendulum never terminates");
    }
    assert_eq!(env.step_into(ActionRef::Continuous(&[0.0]), &mut obs), Err(EnvError::EpisodeEnded));
}

#[test]
fn out_of_bounds_continuous_actions_are_clipped_where_gymnasium_clips() {
    // Pendulum clips the torque, so reward and dynamics equal those of the bound.
    let mut a = Pendulum::new();
    a.reset(Some(3)).unwrap();
    let mut b = a.clone();
    let sa = a.step(&[5.0]).unwrap();
    let sb = b.step(&[2.0]).unwrap();
    assert_eq!(sa, sb);
    // MountainCarContinuous clips the force but charges the energy of the unclipped action.
    let mut a = MountainCarContinuous::new();
    a.reset(Some(3)).unwrap();
    let mut b = a.clone();
    let sa = a.step(&[3.0]).unwrap();
    let sb = b.step(&[1.0]).unwrap();
    assert_eq!(sa.obs, sb.obs);
    assert!((sa.reward - (-0.9)).abs() < 1e-12 && (sb.reward - (-0.1)).abs() < 1e-12, "{} {}", sa.reward, sb.reward);
}

fn rollout(id: &str, seed: u64, n: usize) -> Vec<(Vec<f32>, f64, bool, bool)> {
    let mut env = make(id).unwrap();
    let mut obs = obs_buf(env.as_ref());
    env.reset_into(Some(seed), &mut obs).unwrap();
    let mut out = vec![(obs.clone(), 0.0, false, false)];
    for _ in 0..n {
        let t = env.step_random_into(&mut obs).unwrap();
        out.push((obs.clone(), t.reward, t.terminated, t.truncated));
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
        }
    }
    out
}

#[test]
fn same_seed_same_trajectory_different_seed_different_start() {
    for spec in registry() {
        let a = rollout(spec.id, 7, 300);
        assert_eq!(a, rollout(spec.id, 7, 300), "{} is not deterministic", spec.id);
        // Fixed starts: the grid worlds and the water tank; the lava grid and the example table.
        let fixed = [
            "CliffWalking-v1",
            "FrozenLake-v1",
            "FrozenLake8x8-v1",
            "BombGrid-v0",
            "WaterTank-v0",
            "SlipperyLava-v0",
            "FiniteMdp-v0",
        ];
        if !fixed.contains(&spec.id) {
            assert_ne!(a[0], rollout(spec.id, 8, 0)[0], "{}: seed does not change the initial state", spec.id);
        }
    }
}

#[test]
fn physical_parameters_by_field_and_by_name() {
    let mut a = CartPole::new();
    a.reset(Some(0)).unwrap();
    let mut b = a.clone();
    b.params.gravity = 20.0;
    assert_ne!(a.step(&0).unwrap().obs, b.step(&0).unwrap().obs, "gravity changes the dynamics");

    let mut env = make("CartPole-v1").unwrap();
    assert_eq!(env.param("length").unwrap(), 0.5);
    env.set_param("length", 1.0).unwrap();
    assert_eq!(env.param("length").unwrap(), 1.0);
    assert!(matches!(env.set_param("length", -1.0), Err(EnvError::InvalidParam { .. })));
    assert!(matches!(env.set_param("length", f64::NAN), Err(EnvError::InvalidParam { .. })));
    let e = env.set_param("pole_lenght", 1.0).unwrap_err();
    assert!(e.to_string().contains("pole_lenght") && e.to_string().contains("length"), "{e}");

    let names: Vec<_> = make("Pendulum-v1").unwrap().param_specs().iter().map(|p| p.name).collect();
    assert!(names.contains(&"max_torque") && names.contains(&"g"), "{names:?}");
    for spec in registry() {
        let env = make(spec.id).unwrap();
        assert!(!env.param_specs().is_empty(), "{} exposes no physical parameters", spec.id);
        for p in env.param_specs() {
            assert_eq!(env.param(p.name).unwrap(), p.default, "{}.{}", spec.id, p.name);
            assert!(p.min <= p.default && p.default <= p.max);
        }
    }
}

#[test]
fn toy_text_parameters_rebuild_the_table() {
    let mut lake = FrozenLake::new_4x4(true);
    assert_eq!(lake.table().outcomes(0, 2).len(), 3);
    lake.set_param("success_rate", 1.0).unwrap();
    let probs: Vec<f64> = lake.table().outcomes(0, 2).iter().map(|o| o.prob).collect();
    assert_eq!(probs, vec![0.0, 1.0, 0.0]);
    lake.reset(Some(0)).unwrap();
    assert_eq!(lake.step(&2).unwrap().obs, 1, "with success rate 1, RIGHT from 0 reaches 1");
}

#[test]
fn state_export_and_restore() {
    for spec in registry() {
        let mut env = make(spec.id).unwrap();
        let mut obs = obs_buf(env.as_ref());
        env.reset_into(Some(5), &mut obs).unwrap();
        for _ in 0..3 {
            let t = env.step_random_into(&mut obs).unwrap();
            if t.terminated || t.truncated {
                env.reset_into(None, &mut obs).unwrap();
            }
        }
        let saved = env.state();
        let mut twin = env.clone_box();
        let mut o2 = obs.clone();
        let a = env.step_random_into(&mut obs).unwrap();
        let b = twin.step_random_into(&mut o2).unwrap();
        assert_eq!((obs.clone(), a), (o2.clone(), b), "{}: a clone continues identically", spec.id);
        env.set_state(&saved).unwrap();
        assert_eq!(env.state(), saved, "{}", spec.id);
        assert!(env.observe_into(&mut obs));
        assert!(matches!(env.set_state(&[1.0; 17]), Err(EnvError::InvalidState(_))), "{}", spec.id);
    }
    // Restoring a state replays deterministic dynamics exactly.
    let mut env = CartPole::new();
    env.reset(Some(1)).unwrap();
    env.set_state(&[0.1, -0.2, 0.03, 0.4]).unwrap();
    let a = env.step(&1).unwrap();
    env.set_state(&[0.1, -0.2, 0.03, 0.4]).unwrap();
    assert_eq!(env.step(&1).unwrap(), a);
    assert!(matches!(env.set_state(&[f64::NAN, 0.0, 0.0, 0.0]), Err(EnvError::InvalidState(_))));
}

#[test]
fn registry_ids_and_time_limits_match_gymnasium() {
    let expected = [
        ("CartPole-v1", Some(500)),
        ("Pendulum-v1", Some(200)),
        ("MountainCar-v0", Some(200)),
        ("MountainCarContinuous-v0", Some(999)),
        ("Acrobot-v1", Some(500)),
        ("CliffWalking-v1", None),
        ("FrozenLake-v1", Some(100)),
        ("FrozenLake8x8-v1", Some(200)),
        ("Taxi-v4", Some(200)),
        ("TwoLinkArm-v0", Some(100)),
    ];
    for (id, limit) in expected {
        assert_eq!(make(id).unwrap().max_episode_steps(), limit, "{id}");
    }
    let e = make("CartPole-v0").err().unwrap();
    assert!(matches!(e, EnvError::UnknownEnv { .. }) && e.to_string().contains("CartPole-v1"), "{e}");
}

#[test]
fn make_with_options_and_parameters() {
    let mut kw = Kwargs::new();
    kw.insert("is_slippery".into(), false.into());
    let mut env = make_with("FrozenLake-v1", &kw).unwrap();
    let mut obs = [0.0f32];
    env.reset_into(Some(0), &mut obs).unwrap();
    env.step_into(ActionRef::Discrete(2), &mut obs).unwrap();
    assert_eq!(obs[0], 1.0, "not slippery: RIGHT from 0 always reaches 1");

    let mut kw = Kwargs::new();
    kw.insert("g".into(), 9.81.into());
    assert_eq!(make_with("Pendulum-v1", &kw).unwrap().param("g").unwrap(), 9.81);

    let mut kw = Kwargs::new();
    kw.insert("is_slipery".into(), true.into());
    let e = make_with("FrozenLake-v1", &kw).err().unwrap();
    assert!(e.to_string().contains("is_slipery") && e.to_string().contains("is_slippery"), "{e}");
}

#[test]
fn taxi_reports_its_action_mask() {
    let mut env = make("Taxi-v4").unwrap();
    let mut obs = [0.0f32];
    let info = env.reset_into(Some(0), &mut obs).unwrap();
    let mask = info.action_mask.expect("Taxi sets an action mask");
    assert!(mask & 0b11_1111 != 0 && mask >> 6 == 0);
    assert_eq!(info.prob, Some(1.0));
}

#[test]
fn check_env_passes_on_every_registered_env() {
    for spec in registry() {
        let r = check_env(|| make(spec.id), 0, 2000).unwrap();
        assert!(r.is_ok(), "{}: {:?}", spec.id, r.problems);
        assert!(r.steps > 0);
    }
}

/// A user environment that breaks the contract in several ways.
#[derive(Clone)]
struct Broken {
    inner: CartPole,
}

impl trustrl_env::wrappers::Wrapper for Broken {
    type Inner = CartPole;
    fn inner(&self) -> &CartPole {
        &self.inner
    }
    fn inner_mut(&mut self) -> &mut CartPole {
        &mut self.inner
    }
    fn on_step(&mut self, action: &usize) -> trustrl_env::Result<trustrl_env::Step<[f32; 4]>> {
        // Accepts any action and steps after termination, returns a NaN reward.
        let mut s = match self.inner.step(&(action % 2)) {
            Ok(s) => s,
            Err(_) => {
                self.inner.set_state(&[0.0; 4])?;
                self.inner.step(&0)?
            }
        };
        s.reward = f64::NAN;
        Ok(s)
    }
}

#[test]
fn check_env_reports_contract_violations() {
    let r = check_env(|| Ok(Dyn(Broken { inner: CartPole::new() })), 0, 1000).unwrap();
    let all = r.problems.join("\n");
    assert!(all.contains("invalid action"), "{all}");
    assert!(all.contains("not finite"), "{all}");
    assert!(all.contains("after the episode ended"), "{all}");
}

/// Steps `env` `n` times with random actions from its own RNG (resetting after episodes), returning
/// every observation, reward and flag as bits.
fn trace(env: &mut dyn DynEnv, n: usize) -> Vec<u64> {
    let mut obs = obs_buf(env);
    let mut out = Vec::new();
    for _ in 0..n {
        let t = env.step_random_into(&mut obs).unwrap();
        out.extend(obs.iter().map(|o| o.to_bits() as u64));
        out.extend([t.reward.to_bits(), t.cost.to_bits(), t.terminated as u64, t.truncated as u64]);
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs).unwrap();
        }
    }
    out
}

#[test]
fn snapshots_resume_every_env_bit_for_bit_through_json() {
    for spec in registry() {
        let mut env = make(spec.id).unwrap();
        let mut obs = obs_buf(env.as_ref());
        env.reset_into(Some(7), &mut obs).unwrap();
        // Change a parameter so the snapshot must carry it (where the env has a free one).
        if let Some(p) = env.param_specs().iter().find(|p| p.max > p.default) {
            let v = p.default + (p.max - p.default) * 0.01;
            env.set_param(p.name, v).unwrap();
        }
        trace(env.as_mut(), 37);
        // Through text, as a checkpoint file holds it.
        let text = serde_json::to_string(&env.snapshot().unwrap()).unwrap();
        let mut resumed = make(spec.id).unwrap();
        resumed.restore(&serde_json::from_str(&text).unwrap()).unwrap();
        assert_eq!(trace(env.as_mut(), 600), trace(resumed.as_mut(), 600), "{}", spec.id);
    }
}

#[test]
fn a_snapshot_of_another_env_is_a_clear_error() {
    let cart = make("CartPole-v1").unwrap().snapshot().unwrap();
    let mut pendulum = make("Pendulum-v1").unwrap();
    assert!(matches!(pendulum.restore(&cart), Err(EnvError::Snapshot(_))));
}

/// Every step moves an `Info` several times (environment, wrappers, a vector's buffers): at 232
/// bytes CartPole's vector step ran at half its speed. The rare records are boxed to keep it small.
#[test]
fn info_stays_small_enough_to_move_every_step() {
    assert!(std::mem::size_of::<trustrl_env::Info>() <= 64, "{} bytes", std::mem::size_of::<trustrl_env::Info>());
}
