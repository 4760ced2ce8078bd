//! The trajectories `python/tests/test_env.py` replays from Python (issue 16: "the same seed
//! gives the same trajectories from Python and from Rust"): this test steps the environments of
//! `python/tests/data/trajectories.json` from Rust with the file's seed and actions and checks
//! every observation, reward, cost and flag bit for bit; the Python test replays the same file
//! through `trustrl.make`. `TRUSTRL_BLESS=1 cargo test -p trustrl-learn --test python_fixture`
//! rewrites the file (after a deliberate change of dynamics).

use serde_json::{json, Value};
use std::sync::Arc;
use trustrl_env::{ActionRef, EnvConfig, EnvMaker, Space};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../python/tests/data/trajectories.json");

/// The action of step `t`: fixed formulas (no RNG), so the Python side needs nothing but the file.
fn action(space: &Space, t: usize) -> Value {
    match space {
        Space::Discrete(d) => json!((t * 7 + 3) % d.n),
        Space::Box(b) => json!((0..b.dim())
            .map(|i| {
                let (lo, hi) = (b.low[i].max(-1.0), b.high[i].min(1.0));
                let u = (((t * 13 + i * 5) % 17) as f32) / 16.0;
                lo + u * (hi - lo)
            })
            .collect::<Vec<f32>>()),
        Space::MultiDiscrete(m) => json!(m.nvec.iter().enumerate().map(|(i, n)| (t + i) % n).collect::<Vec<_>>()),
    }
}

fn record(spec: &Value, seed: u64, steps: usize) -> Value {
    let config: EnvConfig = serde_json::from_value(spec.clone()).unwrap();
    let maker = EnvMaker::new(config, Arc::new(trustrl_learn::registry())).unwrap();
    let mut env = maker.make().unwrap();
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    env.reset_into(Some(seed), &mut obs).unwrap();
    let first = obs.clone();
    let (mut actions, mut rows) = (Vec::new(), Vec::new());
    for t in 0..steps {
        let a = action(env.action_space(), t);
        let tr = match env.action_space() {
            Space::Discrete(_) => env.step_into(ActionRef::Discrete(a.as_u64().unwrap() as usize), &mut obs),
            Space::Box(_) => {
                let v: Vec<f32> = serde_json::from_value(a.clone()).unwrap();
                env.step_into(ActionRef::Continuous(&v), &mut obs)
            }
            Space::MultiDiscrete(_) => {
                let v: Vec<usize> = serde_json::from_value(a.clone()).unwrap();
                env.step_into(ActionRef::MultiDiscrete(&v), &mut obs)
            }
        }
        .unwrap();
        actions.push(a);
        rows.push(json!({"obs": obs, "reward": tr.reward, "cost": tr.cost,
                         "terminated": tr.terminated, "truncated": tr.truncated}));
        if tr.terminated || tr.truncated {
            break;
        }
    }
    json!({"spec": spec, "seed": seed, "reset_obs": first, "actions": actions, "steps": rows})
}

fn cases() -> Vec<(Value, u64)> {
    vec![
        (json!("CartPole-v1"), 7),
        (json!({"id": "CartPole-v1", "params": {"masspole": 0.3}}), 8),
        (json!("Pendulum-v1"), 3),
        (json!({"id": "Pendulum-v1", "wrappers": [{"kind": "action_delay", "steps": 2, "augment": true}]}), 4),
        (json!("SafetyPointGoal1-v0"), 5),
        (json!("CarFollowing-v0"), 6),
        (json!("FrozenLake-v1"), 9),
        (json!("BombGrid-v0"), 10),
        (json!("SafeCartPole-v0"), 11),
        (json!("WaterTank-v0"), 12),
        (json!("SafeNavigation2-v0"), 13),
    ]
}

#[test]
fn the_python_fixture_matches_the_rust_environments() {
    let now = Value::Array(cases().into_iter().map(|(spec, seed)| record(&spec, seed, 60)).collect());
    if std::env::var_os("TRUSTRL_BLESS").is_some() {
        std::fs::write(FIXTURE, serde_json::to_string(&now).unwrap() + "\n").unwrap();
        return;
    }
    let text =
        std::fs::read_to_string(FIXTURE).unwrap_or_else(|e| panic!("{FIXTURE}: {e} (write it with TRUSTRL_BLESS=1)"));
    let stored: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(stored, now, "the Rust environments no longer produce {FIXTURE}");
}
