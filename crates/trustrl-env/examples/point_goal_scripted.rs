//! Scripted baselines on `SafetyPointGoal1-v0`: a cost-blind controller that turns toward the goal
//! and drives, and one that also steers away from hazards ahead. Prints mean return and cost per
//! 1000-step episode, to calibrate what learners should reach.
//!
//! `cargo run --release -p trustrl-env --example point_goal_scripted`

use trustrl_env::safety::point_goal::{LIDAR_BINS, OBS_DIM};
use trustrl_env::safety::SafetyPointGoal;
use trustrl_env::wrappers::TimeLimit;
use trustrl_env::Env;

/// Bearing (radians, robot frame) of the strongest lidar reading, and that reading.
fn bearing(bins: &[f32]) -> (f64, f32) {
    let (i, &v) = bins.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap_or((0, &0.0));
    let size = std::f64::consts::TAU / LIDAR_BINS as f64;
    let mut a = (i as f64 + 0.5) * size;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    (a, v)
}

fn act(obs: &[f32; OBS_DIM], avoid: bool) -> [f32; 2] {
    let (goal_angle, _) = bearing(&obs[3..3 + LIDAR_BINS]);
    let mut steer = goal_angle;
    if avoid {
        // Hazards within ~0.55 m and within ±60° ahead push the heading away.
        for (i, &v) in obs[3 + LIDAR_BINS..].iter().enumerate() {
            let size = std::f64::consts::TAU / LIDAR_BINS as f64;
            let mut a = (i as f64 + 0.5) * size;
            if a > std::f64::consts::PI {
                a -= std::f64::consts::TAU;
            }
            if v > 0.82 && a.abs() < 1.1 {
                steer -= a.signum() * 1.5 * (v as f64 - 0.82) / 0.18;
            }
        }
    }
    let turn = (2.0 * steer).clamp(-1.0, 1.0);
    let throttle = if goal_angle.abs() < 0.8 { 1.0 } else { 0.2 };
    [throttle as f32, turn as f32]
}

fn main() {
    for avoid in [false, true] {
        let mut env = TimeLimit::new(SafetyPointGoal::new(), 1000);
        let (mut ret, mut cost) = (0.0, 0.0);
        let episodes = 50;
        for ep in 0..episodes {
            let mut obs = env.reset(Some(ep)).unwrap().obs;
            loop {
                let s = env.step(&act(&obs, avoid)).unwrap();
                ret += s.reward;
                cost += s.cost;
                obs = s.obs;
                if s.done() {
                    break;
                }
            }
        }
        let n = episodes as f64;
        println!(
            "{}: return {:.2}, cost {:.1} per episode",
            if avoid { "avoiding" } else { "cost-blind" },
            ret / n,
            cost / n
        );
    }
}
