//! Per-episode returns and refusals of an exported policy behind the shield of its spec:
//! `cargo run --release -p trustrl-learn --example shield_episodes -- RUN_DIR [EPISODES]`.
//!
//! Prints, per deterministic episode (seeds 3,000,000 + i, as `trustrl study --eval-episodes`),
//! the return, the goals reached (steps rewarded above 0.5: SafetyPointGoal1-v0's goal bonus),
//! the refused proposals and the longest run of refusals in a row: a long run is a policy held
//! still at an obstacle (what the lookahead shield's `detour` is for).

use trustrl_env::{ActionRef, EnvConfig};
use trustrl_learn::export::load_policy;
use trustrl_learn::policy::Actor;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(args.get(1).ok_or("usage: shield_episodes RUN_DIR [EPISODES]")?);
    let episodes: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let (doc, mut policy) = load_policy(&dir)?;
    let spec: EnvConfig = serde_json::from_value(doc["env_spec"].clone())?;
    let mut env = trustrl_learn::registry().make(&spec)?;
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    let mut total = 0.0;
    for e in 0..episodes {
        env.reset_into(Some(3_000_000 + e), &mut obs)?;
        let (mut ret, mut goals, mut refused, mut run, mut longest) = (0.0, 0, 0, 0, 0);
        loop {
            let a = match policy.act(&obs)? {
                ActionRef::Continuous(a) => a.to_vec(),
                _ => return Err("this example is for continuous actions".into()),
            };
            let t = env.step_into(ActionRef::Continuous(&a), &mut obs)?;
            ret += t.reward;
            goals += (t.reward > 0.5) as u32;
            let blocked = t.info.intervention.is_some_and(|iv| iv.blocked);
            refused += blocked as u32;
            run = if blocked { run + 1 } else { 0 };
            longest = longest.max(run);
            if t.terminated || t.truncated {
                break;
            }
        }
        total += ret;
        println!("episode {e}: return {ret:.2}, goals {goals}, refused {refused}, longest run of refusals {longest}");
    }
    println!("mean return {:.2} over {episodes} episodes", total / episodes as f64);
    Ok(())
}
