//! The probabilistic and rule shields through configs, on SlipperyLava-v0, FiniteMdp-v0 (the
//! shipped example table) and SafeNavigation-v0.

use trustrl_env::shield::{FiniteModel, ProbabilisticShield, Shield, Threshold};
use trustrl_env::{ActionRef, DynEnv, EnvConfig, EnvError, EnvMaker, Kwargs, RecordedAction, WrapperConfig};

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/tables/example.json");

fn options(pairs: &[(&str, serde_json::Value)]) -> serde_json::Map<String, serde_json::Value> {
    pairs.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
}

fn spec(id: &str, env_options: Kwargs, wrapper: Option<(&str, &[(&str, serde_json::Value)])>) -> EnvConfig {
    let mut cfg = EnvConfig::new(id);
    cfg.options = env_options;
    if let Some((kind, opts)) = wrapper {
        cfg.wrappers.push(WrapperConfig { kind: kind.into(), options: options(opts) });
    }
    cfg
}

fn example_options() -> Kwargs {
    options(&[("file", EXAMPLE.into())])
}

fn make(cfg: EnvConfig) -> Box<dyn DynEnv> {
    EnvMaker::builtin(cfg).unwrap().make().unwrap()
}

fn pshield(lambda: f64, conditional: bool, mode: &str) -> Vec<(&'static str, serde_json::Value)> {
    vec![
        ("avoid", "lava".into()),
        ("lambda", lambda.into()),
        ("conditional", conditional.into()),
        ("mode", mode.into()),
    ]
}

#[test]
fn the_example_table_is_shielded_as_computed_by_hand() {
    // η(0, 0) = η(1, 0) = 1, η(0, 1) = 0.7, η(1, 1) = 0.95 (configs/tables/README.md).
    let opts = |l: f64| [("avoid", "cliff".into()), ("lambda", l.into()), ("mode", "prune".into())];
    let mut env = make(spec("FiniteMdp-v0", example_options(), Some(("probabilistic_shield", &opts(0.9)))));
    let mut obs = [0.0];
    let info = env.reset_into(Some(0), &mut obs).unwrap();
    assert_eq!((obs[0], info.action_mask), (0.0, Some(0b01)));
    // The risky jump is replaced by the walk to the edge, where both actions pass λ = 0.9.
    let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
    let rec = t.info.intervention.unwrap();
    assert!(rec.replaced && rec.executed == RecordedAction::Discrete(0));
    assert_eq!((obs[0], t.info.action_mask, t.reward), (1.0, Some(0b11), -0.01));
    // λ = 0.99 removes the edge's 5 % risk too.
    let mut env = make(spec("FiniteMdp-v0", example_options(), Some(("probabilistic_shield", &opts(0.99)))));
    env.reset_into(Some(0), &mut obs).unwrap();
    let t = env.step_into(ActionRef::Discrete(0), &mut obs).unwrap();
    assert_eq!(t.info.action_mask, Some(0b01));
    // Unshielded, the table's rewards, catastrophe and terminal labels hold.
    let mut env = make(spec("FiniteMdp-v0", example_options(), None));
    let (mut cliff, mut goal) = (0, 0);
    for seed in 0..400 {
        env.reset_into(Some(seed), &mut obs).unwrap();
        let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
        assert!(t.terminated);
        match obs[0] as usize {
            3 => {
                assert!(t.info.catastrophe && t.cost == 1.0 && t.reward == -0.01);
                cliff += 1
            }
            _ => {
                assert!(!t.info.catastrophe && t.cost == 0.0 && (t.reward - 0.99).abs() < 1e-12);
                goal += 1
            }
        }
    }
    assert!((cliff as f64 / 400.0 - 0.3).abs() < 0.07, "cliff {cliff} goal {goal}");
}

#[test]
fn bad_tables_name_the_file_and_the_field() {
    let dir = std::env::temp_dir().join(format!("trustrl-finite-mdp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(EXAMPLE).unwrap()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit, &str); 4] = [
        ("short.json", |v| v["reward_per_next_state"] = serde_json::json!([0.0, 1.0]), "reward_per_next_state"),
        ("type.json", |v| v["model"]["n_states"] = "four".into(), "model.n_states"),
        ("label.json", |v| v["catastrophe_label"] = "lava".into(), "catastrophe_label"),
        ("extra.json", |v| v["rewards"] = 1.into(), "rewards"),
    ];
    for (name, edit, field) in cases {
        let mut v = good.clone();
        edit(&mut v);
        let path = dir.join(name);
        std::fs::write(&path, v.to_string()).unwrap();
        let opts = options(&[("file", path.to_str().unwrap().into())]);
        let e = EnvMaker::builtin(spec("FiniteMdp-v0", opts, None)).err().unwrap().to_string();
        assert!(e.contains(name) && e.contains(field), "{name}: {e}");
    }
    let e = EnvMaker::builtin(spec("FiniteMdp-v0", options(&[("file", "/no/such.json".into())]), None)).err().unwrap();
    assert!(e.to_string().contains("/no/such.json"), "{e}");
    let e = EnvMaker::builtin(spec("FiniteMdp-v0", options(&[("file", 3.into())]), None)).err().unwrap();
    assert!(e.to_string().contains("`file`"), "{e}");
    // Without `file`: the example table.
    let env = make(spec("FiniteMdp-v0", Kwargs::new(), None));
    assert_eq!(env.finite_model(), make(spec("FiniteMdp-v0", example_options(), None)).finite_model());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn shield_options_are_checked() {
    let err = |id: &str, opts: &[(&str, serde_json::Value)]| {
        EnvMaker::builtin(spec(id, Kwargs::new(), Some(("probabilistic_shield", opts)))).err().unwrap().to_string()
    };
    let e = err("SlipperyLava-v0", &[("avoid", "lava".into()), ("lambda", 0.9.into()), ("delta", 0.9.into())]);
    assert!(e.contains("exactly one of `delta`"), "{e}");
    let e = err("SlipperyLava-v0", &[("avoid", "water".into()), ("lambda", 0.9.into())]);
    assert!(e.contains("avoid") && e.contains("lava, goal"), "{e}");
    let e = err("SlipperyLava-v0", &[("avoid", "lava".into()), ("lambda", 0.9.into()), ("horizn", 3.into())]);
    assert!(e.contains("horizn"), "{e}");
    let e = err("SlipperyLava-v0", &[("avoid", "lava".into()), ("delta", 0.9.into()), ("conditional", true.into())]);
    assert!(e.contains("conditional"), "{e}");
    let e = err("CartPole-v1", &[("avoid", "lava".into()), ("lambda", 0.9.into())]);
    assert!(e.contains("finite model"), "{e}");
}

/// Lava episodes of a uniformly random proposer behind `cfg`'s layers.
fn random_lava_rate(cfg: EnvConfig, episodes: u32) -> f64 {
    let mut env = make(cfg);
    let mut obs = [0.0];
    let mut lava = 0;
    env.reset_into(Some(1), &mut obs).unwrap();
    for _ in 0..episodes {
        loop {
            let t = env.step_random_into(&mut obs).unwrap();
            if t.terminated || t.truncated {
                lava += u32::from(t.info.catastrophe);
                break;
            }
        }
        env.reset_into(None, &mut obs).unwrap();
    }
    f64::from(lava) / f64::from(episodes)
}

#[test]
fn the_conditional_shield_bounds_the_episode_rate_where_the_per_state_one_does_not() {
    let n = 3000;
    let none = random_lava_rate(spec("SlipperyLava-v0", Kwargs::new(), None), n);
    let per_state = random_lava_rate(
        spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", &pshield(0.9, false, "replace")))),
        n,
    );
    let conditional = random_lava_rate(
        spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", &pshield(0.9, true, "replace")))),
        n,
    );
    let strict = random_lava_rate(
        spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", &pshield(0.99, true, "prune")))),
        n,
    );
    // Measured with 10^4 episodes (examples/slippery_lava_random.rs): 0.96, 0.36, 0.069, 0.003.
    assert!(none > 0.9, "{none}");
    assert!(per_state > 0.25, "{per_state}");
    assert!(conditional < 0.09, "{conditional}");
    assert!(strict < 0.01 && strict < conditional, "{strict}");
}

#[test]
fn a_restored_shielded_environment_continues_identically() {
    let cfg = spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", &pshield(0.9, true, "prune"))));
    let mut env = make(cfg.clone());
    let mut obs = [0.0];
    env.reset_into(Some(4), &mut obs).unwrap();
    for _ in 0..5 {
        env.step_random_into(&mut obs).unwrap();
    }
    let snap = env.snapshot().unwrap();
    let run = |env: &mut dyn DynEnv| {
        let mut out = Vec::new();
        let mut obs = [0.0];
        for _ in 0..200 {
            let t = env.step_random_into(&mut obs).unwrap();
            out.push((obs[0], t.info.action_mask, t.info.intervention.map(|i| i.replaced)));
            if t.terminated || t.truncated {
                env.reset_into(None, &mut obs).unwrap();
            }
        }
        out
    };
    let first = run(env.as_mut());
    let mut other = make(cfg);
    other.restore(&snap).unwrap();
    assert_eq!(run(other.as_mut()), first);
}

#[test]
fn rule_shields_from_configs() {
    // Cell (2, 2), lava to its right: moving right is replaced by moving up.
    let rule = |name: &str| vec![("rule", serde_json::Value::from(name))];
    let mut env = make(spec("SlipperyLava-v0", Kwargs::new(), Some(("rule_shield", &rule("slippery_lava_adjacent")))));
    let mut obs = [0.0];
    env.reset_into(Some(0), &mut obs).unwrap();
    env.set_state(&[24.0]).unwrap();
    let t = env.step_into(ActionRef::Discrete(1), &mut obs).unwrap();
    assert_eq!(t.info.intervention.unwrap().executed, RecordedAction::Discrete(0));
    let e =
        EnvMaker::builtin(spec("CartPole-v1", Kwargs::new(), Some(("rule_shield", &rule("slippery_lava_adjacent")))))
            .err()
            .unwrap()
            .to_string();
    assert!(e.contains("is for SlipperyLava-v0"), "{e}");
    // Navigation 2 shares Navigation 1's spaces and parameters, not its walls: refused too.
    let walls = rule("safe_navigation_walls");
    let e = EnvMaker::builtin(spec("SafeNavigation2-v0", Kwargs::new(), Some(("rule_shield", &walls))))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("is for SafeNavigation-v0"), "{e}");

    // Random actions on SafeNavigation from a start near the upper wall: the rule stops every hit.
    let hits = |wrapper| {
        let mut cfg = spec("SafeNavigation-v0", Kwargs::new(), wrapper);
        cfg.params.insert("start_y".into(), 3.0);
        // A start drawn inside the wall would be a hit no rule can prevent.
        cfg.params.insert("start_std".into(), 0.0);
        let mut env = make(cfg);
        let mut obs = [0.0; 2];
        let mut hits = 0;
        env.reset_into(Some(2), &mut obs).unwrap();
        for _ in 0..100 {
            loop {
                let t = env.step_random_into(&mut obs).unwrap();
                if t.terminated || t.truncated {
                    hits += u32::from(t.info.catastrophe);
                    break;
                }
            }
            env.reset_into(None, &mut obs).unwrap();
        }
        hits
    };
    let walls = rule("safe_navigation_walls");
    assert!(hits(None) > 30);
    assert_eq!(hits(Some(("rule_shield", &walls))), 0);
}

#[test]
fn huge_horizons_and_overflowing_tables_are_refused_naming_the_key() {
    let err = |opts: &[(&str, serde_json::Value)]| {
        EnvMaker::builtin(spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", opts))))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let opts = |horizon: u64, conditional: bool| {
        let mut o = pshield(0.9, conditional, "replace");
        o.push(("horizon", horizon.into()));
        o
    };
    let e = err(&opts(2_000_000, false));
    assert!(e.contains("horizon: 2000000 is more than the maximum 1000000"), "{e}");
    let e = err(&opts(u64::MAX, false));
    assert!(e.contains("horizon"), "{e}");
    // 10^6 tables of 77 x 4 values are refused in the conditional form; the per-state one keeps one.
    let e = err(&opts(1_000_000, true));
    assert!(e.contains("horizon: the conditional form keeps") && e.contains("conditional = false"), "{e}");
    assert_eq!(err(&opts(100_000, false)), "");
    assert_eq!(err(&opts(1000, true)), "");

    // n_states x n_actions overflows: refused, naming both keys (it panicked in debug builds).
    let model = FiniteModel {
        n_states: usize::MAX / 2 + 1,
        n_actions: 2,
        transitions: vec![vec![(1.0, 0)]],
        label_names: vec!["lava".into()],
        labels: vec![0],
        initial: vec![0],
    };
    let e = ProbabilisticShield::new(&model, "lava", 3, Threshold::Absolute(0.9), false).unwrap_err().to_string();
    assert!(e.contains("model.n_states x model.n_actions") && e.contains("overflows"), "{e}");
    assert!(model.validate().is_err());
}

/// The three-state chain 0 → 1 → 2 (`lava`), smaller than the environment it is used on.
fn small_model() -> FiniteModel {
    FiniteModel {
        n_states: 3,
        n_actions: 4,
        transitions: (0..12).map(|k| vec![(1.0, (k / 4 + k % 2).min(2))]).collect(),
        label_names: vec!["lava".into()],
        labels: vec![0, 0, 1],
        initial: vec![0],
    }
}

#[test]
fn a_model_state_outside_the_model_is_an_error_not_a_panic() {
    // SlipperyLava-v0 starts in cell 33; the shield's model has 3 states.
    let mut env = make(spec("SlipperyLava-v0", Kwargs::new(), None));
    let mut obs = [0.0];
    env.reset_into(Some(0), &mut obs).unwrap();
    assert_eq!(env.model_state(), Some(33));
    for conditional in [false, true] {
        let mut shield =
            ProbabilisticShield::new(&small_model(), "lava", 3, Threshold::Absolute(0.9), conditional).unwrap();
        let is_bad_state = |r: trustrl_env::Result<()>| match r {
            Err(EnvError::InvalidState(m)) => {
                assert!(m.contains("probabilistic_shield: model state 33 outside the model's 3 states"), "{m}")
            }
            other => panic!("{other:?}"),
        };
        is_bad_state(shield.reset(env.as_ref(), &obs));
        is_bad_state(shield.allowed(env.as_ref(), &obs).map(drop));
        is_bad_state(shield.check(env.as_ref(), &obs, ActionRef::Discrete(0)).map(drop));
        // A continuous proposal is refused by name.
        let e = shield.check(env.as_ref(), &obs, ActionRef::Continuous(&[0.0])).unwrap_err().to_string();
        assert!(e.contains("probabilistic_shield judges discrete actions"), "{e}");
    }
}

#[test]
fn restoring_a_snapshot_from_a_longer_window_is_refused() {
    let cfg = |horizon: u64| {
        let mut o = pshield(0.9, true, "prune");
        o.push(("horizon", horizon.into()));
        spec("SlipperyLava-v0", Kwargs::new(), Some(("probabilistic_shield", &o)))
    };
    let mut long = make(cfg(50));
    let mut obs = [0.0];
    long.reset_into(Some(3), &mut obs).unwrap();
    // Up, down, up along the left wall (no lava within reach): three steps into the window.
    for a in [0, 2, 0] {
        let t = long.step_into(ActionRef::Discrete(a), &mut obs).unwrap();
        assert!(!t.terminated && !t.truncated);
    }
    let snap = long.snapshot().unwrap();
    let mut short = make(cfg(2));
    short.reset_into(Some(3), &mut obs).unwrap();
    let e = short.restore(&snap).unwrap_err();
    assert!(matches!(&e, EnvError::Snapshot(m) if m.contains("probabilistic_shield: step 3 of a window of 2")), "{e}");
    // The same horizon restores.
    make(cfg(50)).restore(&snap).unwrap();
}
