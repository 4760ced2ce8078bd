//! Vector environments: autoreset rules, seeding, final observations, threads, errors.

use trustrl_env::vector::{Autoreset, VecActions, VecConfig, VecEnv};
use trustrl_env::{make, ActionRef, DynEnv, EnvError};

fn single(id: &str, seed: u64) -> (Box<dyn DynEnv>, Vec<f32>) {
    let mut env = make(id).unwrap();
    let mut obs = vec![0.0; env.observation_space().flat_dim()];
    env.reset_into(Some(seed), &mut obs).unwrap();
    (env, obs)
}

#[test]
fn copy_i_is_seeded_with_seed_plus_i() {
    let mut v = VecEnv::make("CartPole-v1", 4, VecConfig::default()).unwrap();
    v.reset(Some(10)).unwrap();
    for i in 0..4 {
        assert_eq!(&v.obs()[i * 4..(i + 1) * 4], &single("CartPole-v1", 10 + i as u64).1[..]);
    }
}

/// Always-right actions topple CartPoles; compare each copy against a single env stepped alike.
fn check_autoreset(mode: Autoreset) {
    let n = 3;
    let mut v = VecEnv::make("CartPole-v1", n, VecConfig { autoreset: mode, threads: 1 }).unwrap();
    v.reset(Some(0)).unwrap();
    let mut refs: Vec<_> = (0..n).map(|i| single("CartPole-v1", i as u64)).collect();
    let mut pending = vec![false; n];
    let mut saw_end = false;
    for _ in 0..200 {
        v.step(VecActions::Discrete(&[1; 3])).unwrap();
        for (i, (env, obs)) in refs.iter_mut().enumerate() {
            let row = &v.obs()[i * 4..(i + 1) * 4];
            if pending[i] {
                // NextStep: this call reset copy i instead of stepping it.
                env.reset_into(None, obs).unwrap();
                assert!(v.autoreset()[i]);
                assert_eq!((v.rewards()[i], v.terminated()[i], v.truncated()[i]), (0.0, false, false));
                assert_eq!(row, &obs[..]);
                pending[i] = false;
                continue;
            }
            assert!(!v.autoreset()[i]);
            let t = env.step_into(ActionRef::Discrete(1), obs).unwrap();
            assert_eq!((v.rewards()[i], v.terminated()[i], v.truncated()[i]), (t.reward, t.terminated, t.truncated));
            if t.terminated || t.truncated {
                saw_end = true;
                match mode {
                    Autoreset::NextStep => {
                        assert_eq!(row, &obs[..], "the ending step returns the true final observation");
                        assert!(v.final_obs(i).is_none());
                        pending[i] = true;
                    }
                    Autoreset::SameStep => {
                        assert_eq!(v.final_obs(i).unwrap(), &obs[..], "final observation kept aside");
                        env.reset_into(None, obs).unwrap();
                        assert_eq!(row, &obs[..], "obs() already holds the reset observation");
                    }
                }
            } else {
                assert_eq!(row, &obs[..]);
                assert!(v.final_obs(i).is_none());
            }
        }
    }
    assert!(saw_end);
}

#[test]
fn next_step_autoreset_follows_gymnasium() {
    check_autoreset(Autoreset::NextStep);
}

#[test]
fn same_step_autoreset_keeps_the_final_observation() {
    check_autoreset(Autoreset::SameStep);
}

#[test]
fn truncation_is_reported_apart_from_termination_with_its_final_obs() {
    let mut v = VecEnv::make("Pendulum-v1", 2, VecConfig { autoreset: Autoreset::SameStep, threads: 2 }).unwrap();
    v.reset(Some(0)).unwrap();
    for t in 1..=200 {
        v.step(VecActions::Continuous(&[0.5, -0.5])).unwrap();
        assert_eq!(v.truncated(), &[t == 200, t == 200]);
        assert_eq!(v.terminated(), &[false, false]);
        assert_eq!(v.final_obs(1).is_some(), t == 200);
    }
}

type Trace = Vec<(Vec<f32>, Vec<f64>, Vec<bool>, Vec<bool>)>;

fn trace(threads: usize, mode: Autoreset, id: &str) -> Trace {
    let mut v = VecEnv::make(id, 7, VecConfig { autoreset: mode, threads }).unwrap();
    assert_eq!(v.threads(), threads.min(7));
    v.reset(Some(42)).unwrap();
    (0..600)
        .map(|_| {
            v.step(VecActions::Random).unwrap();
            (v.obs().to_vec(), v.rewards().to_vec(), v.terminated().to_vec(), v.truncated().to_vec())
        })
        .collect()
}

#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    for mode in [Autoreset::NextStep, Autoreset::SameStep] {
        for id in ["CartPole-v1", "Pendulum-v1", "FrozenLake-v1"] {
            let one = trace(1, mode, id);
            assert!(one == trace(2, mode, id), "{id} {mode:?}: 2 threads differ");
            assert!(one == trace(3, mode, id), "{id} {mode:?}: 3 threads differ");
            assert!(one == trace(1, mode, id), "{id} {mode:?}: same seed, different result");
        }
    }
}

#[test]
fn misuse_is_an_error() {
    let mut v = VecEnv::make("CartPole-v1", 2, VecConfig { threads: 2, ..Default::default() }).unwrap();
    assert_eq!(v.step(VecActions::Discrete(&[0, 1])), Err(EnvError::StepBeforeReset));
    v.reset(Some(0)).unwrap();
    assert!(matches!(v.step(VecActions::Discrete(&[0])), Err(EnvError::InvalidAction(_))));
    assert!(matches!(v.step(VecActions::Continuous(&[0.0, 0.0])), Err(EnvError::InvalidAction(_))));
    let e = v.step(VecActions::Discrete(&[0, 5])).unwrap_err();
    assert!(matches!(e, EnvError::InVector { index: 1, .. }), "{e:?}");
    assert!(VecEnv::make("CartPole-v1", 0, VecConfig::default()).is_err());
    assert!(VecEnv::make("CartPole-v1", 2, VecConfig { threads: 0, ..Default::default() }).is_err());
    let mixed = vec![make("CartPole-v1").unwrap(), make("Acrobot-v1").unwrap()];
    assert!(VecEnv::new(mixed, VecConfig::default()).is_err());
}

#[test]
fn copies_are_reachable_for_parameter_changes() {
    let mut v = VecEnv::make("CartPole-v1", 4, VecConfig { threads: 2, ..Default::default() }).unwrap();
    for i in 0..4 {
        v.with_env_mut(i, |e| e.set_param("length", 0.5 + i as f64)).unwrap().unwrap();
    }
    for i in 0..4 {
        assert_eq!(v.with_env_mut(i, |e| e.param("length")).unwrap().unwrap(), 0.5 + i as f64);
    }
    assert!(v.with_env_mut(4, |_| ()).is_err());
}

fn collect(threads: usize, mode: Autoreset) -> (trustrl_env::vector::Rollout, Vec<f32>) {
    use trustrl_env::vector::{RandomPolicy, Rollout};
    let mut v = VecEnv::make("CartPole-v1", 5, VecConfig { autoreset: mode, threads }).unwrap();
    v.reset(Some(3)).unwrap();
    let policy = RandomPolicy(v.action_space().clone());
    let mut r = Rollout::default();
    v.rollout(64, &policy, &mut r).unwrap();
    v.rollout(64, &policy, &mut r).unwrap(); // a second segment continues the episodes
    (r, v.obs().to_vec())
}

#[test]
fn rollouts_do_not_depend_on_the_number_of_threads() {
    for mode in [Autoreset::NextStep, Autoreset::SameStep] {
        let one = collect(1, mode);
        assert!(one == collect(2, mode), "{mode:?}: 2 threads differ");
        assert!(one == collect(3, mode), "{mode:?}: 3 threads differ");
        assert!(one.0.terminated.iter().any(|&t| t), "random CartPole episodes end within 64 steps");
        assert_eq!(one.0.autoreset.iter().any(|&t| t), mode == Autoreset::NextStep);
        assert_eq!(one.0.final_obs.is_empty(), mode == Autoreset::NextStep);
    }
}

#[test]
fn a_rollout_equals_stepping_with_the_same_actions() {
    use trustrl_env::vector::{ActionOut, Rollout};
    let policy = |i: usize, obs: &[f32], _: &mut trustrl_env::EnvRng, a: ActionOut<'_>| {
        if let ActionOut::Discrete(a) = a {
            *a = usize::from(obs[2] + 0.1 * i as f32 > 0.0);
        }
    };
    let mut v = VecEnv::make("CartPole-v1", 4, VecConfig { threads: 2, ..Default::default() }).unwrap();
    v.reset(Some(0)).unwrap();
    let mut r = Rollout::default();
    v.rollout(300, &policy, &mut r).unwrap();
    let mut w = VecEnv::make("CartPole-v1", 4, VecConfig::default()).unwrap();
    w.reset(Some(0)).unwrap();
    for t in 0..300 {
        let rows: Vec<f32> = (0..4).flat_map(|i| r.obs[r.index(i, t) * 4..r.index(i, t) * 4 + 4].to_vec()).collect();
        assert_eq!(&rows[..], w.obs(), "step {t}");
        let actions: Vec<usize> = (0..4).map(|i| r.discrete_actions[r.index(i, t)]).collect();
        for i in 0..4 {
            if !r.autoreset[r.index(i, t)] {
                assert_eq!(actions[i], usize::from(rows[i * 4 + 2] + 0.1 * i as f32 > 0.0));
            }
        }
        w.step(VecActions::Discrete(&actions)).unwrap();
        let col = |v: &[f64]| (0..4).map(|i| v[r.index(i, t)]).collect::<Vec<_>>();
        let colb = |v: &[bool]| (0..4).map(|i| v[r.index(i, t)]).collect::<Vec<_>>();
        assert_eq!(col(&r.rewards), w.rewards());
        assert_eq!(colb(&r.terminated), w.terminated());
        assert_eq!(colb(&r.autoreset), w.autoreset());
    }
    assert_eq!(v.obs(), w.obs());
}

#[test]
fn a_panicking_policy_is_an_error_not_a_hang() {
    use trustrl_env::vector::{ActionOut, Rollout};
    let mut v = VecEnv::make("CartPole-v1", 4, VecConfig { threads: 2, ..Default::default() }).unwrap();
    v.reset(Some(0)).unwrap();
    let policy = |i: usize, _: &[f32], _: &mut trustrl_env::EnvRng, _: ActionOut<'_>| {
        if i == 3 {
            panic!("policy bug");
        }
    };
    let mut r = Rollout::default();
    assert!(v.rollout(10, &policy, &mut r).is_err());
}

#[test]
fn a_vector_snapshot_resumes_bit_for_bit_under_any_thread_count() {
    for mode in [Autoreset::NextStep, Autoreset::SameStep] {
        let run = |v: &mut VecEnv, steps: usize| {
            let mut out = Vec::new();
            for t in 0..steps {
                let a: Vec<usize> = (0..5).map(|i| (t * 7 + i * 3) % 2).collect();
                v.step(VecActions::Discrete(&a)).unwrap();
                out.extend(v.obs().iter().map(|o| o.to_bits()));
                out.extend(v.terminated().iter().chain(v.truncated()).map(|&b| b as u32));
            }
            out
        };
        let mut v = VecEnv::make("CartPole-v1", 5, VecConfig { autoreset: mode, threads: 2 }).unwrap();
        v.reset(Some(3)).unwrap();
        run(&mut v, 41);
        let text = serde_json::to_string(&v.snapshot().unwrap()).unwrap();
        let mut resumed = VecEnv::make("CartPole-v1", 5, VecConfig { autoreset: mode, threads: 1 }).unwrap();
        resumed.restore(&serde_json::from_str(&text).unwrap()).unwrap();
        assert_eq!(run(&mut v, 300), run(&mut resumed, 300), "{mode:?}");
    }
}

/// The CartPole kernel is the general vector of CartPole-v1 copies, bit for bit: resets, seeds,
/// terminations, truncations at the limit and next-step autoresets, with changed physics too.
#[test]
fn the_cartpole_kernel_steps_exactly_as_the_general_vector() {
    use rand::{Rng, SeedableRng};
    use trustrl_env::classic::{CartPole, CartPoleParams, CartPoleVec};
    use trustrl_env::vector::{VecActions, VecConfig, VecEnv};
    use trustrl_env::{boxed, wrappers::TimeLimit, Env};
    for (limit, masspole) in [(500, 0.1), (30, 0.3)] {
        let n = 16;
        let params = CartPoleParams { masspole, ..CartPoleParams::default() };
        let mut kernel = CartPoleVec::new(n, params, limit).unwrap();
        let mut general = VecEnv::from_fn(n, VecConfig::default(), |_| {
            let mut env = CartPole::new();
            env.params_mut().masspole = masspole;
            Ok(boxed(TimeLimit::new(env, limit)))
        })
        .unwrap();
        assert!(kernel.step(&vec![0; n]).is_err(), "step before reset");
        kernel.reset(Some(7)).unwrap();
        general.reset(Some(7)).unwrap();
        assert_eq!(kernel.obs(), general.obs());
        let mut rng = trustrl_env::EnvRng::seed_from_u64(1);
        let (mut truncations, mut terminations, mut autoresets) = (0, 0, 0);
        for t in 0..3000 {
            // Mostly alternating pushes (episodes long enough to reach a 30-step limit), some random.
            let a: Vec<usize> =
                (0..n).map(|i| if rng.random::<f64>() < 0.2 { rng.random_range(0..2) } else { (t + i) % 2 }).collect();
            kernel.step(&a).unwrap();
            general.step(VecActions::Discrete(&a)).unwrap();
            assert_eq!(kernel.obs(), general.obs(), "step {t}");
            assert_eq!(kernel.rewards(), general.rewards(), "step {t}");
            assert_eq!(kernel.terminated(), general.terminated(), "step {t}");
            assert_eq!(kernel.truncated(), general.truncated(), "step {t}");
            assert_eq!(kernel.autoreset(), general.autoreset(), "step {t}");
            truncations += kernel.truncated().iter().filter(|&&x| x).count();
            terminations += kernel.terminated().iter().filter(|&&x| x).count();
            autoresets += kernel.autoreset().iter().filter(|&&x| x).count();
        }
        assert!(terminations > 0 && autoresets > 0, "{limit}: {terminations} terminations");
        assert!(limit == 500 || truncations > 0, "the 30-step limit is reached");
        let bad = kernel.step(&[1, 2].repeat(n / 2));
        assert!(matches!(bad, Err(trustrl_env::EnvError::InVector { index: 1, .. })), "{bad:?}");
    }
}
