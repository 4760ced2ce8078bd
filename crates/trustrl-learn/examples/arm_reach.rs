//! How close an exported TwoLinkArm-v0 policy brings the fingertip to the target:
//! `cargo run --release -p trustrl-learn --example arm_reach -- RUN_DIR [EPISODES]`.
//!
//! Prints the mean return, the mean final distance and the share of episodes that end within 5 cm
//! of the target (the arm reaches 1 m), the numbers behind the "learns the arm" threshold.

use trustrl_env::robotics::TwoLinkArm;
use trustrl_env::wrappers::Wrapper;
use trustrl_env::{ActionRef, Env};
use trustrl_learn::export::load_policy;
use trustrl_learn::policy::Actor;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(args.get(1).ok_or("usage: arm_reach RUN_DIR [EPISODES]")?);
    let episodes: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let (_, mut policy) = load_policy(&dir)?;
    let (mut ret_sum, mut dist_sum, mut within) = (0.0, 0.0, 0);
    for e in 0..episodes {
        let mut env = trustrl_env::wrappers::TimeLimit::new(TwoLinkArm::new(), 100);
        let mut obs = env.reset(Some(2_000_000 + e))?.obs;
        loop {
            let a = match policy.act(&obs)? {
                ActionRef::Continuous(a) => [a[0], a[1]],
                _ => return Err("not a continuous action".into()),
            };
            let s = env.step(&a)?;
            ret_sum += s.reward;
            obs = s.obs;
            if s.truncated || s.terminated {
                break;
            }
        }
        let d = env.inner().distance();
        dist_sum += d;
        within += usize::from(d < 0.05);
    }
    let n = episodes as f64;
    println!(
        "{}: mean return {:.2}, mean final distance {:.3} m, {}/{} episodes end within 5 cm",
        dir.display(),
        ret_sum / n,
        dist_sum / n,
        within,
        episodes
    );
    Ok(())
}
