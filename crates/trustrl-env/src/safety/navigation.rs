//! `SafeNavigation-v0` and `SafeNavigation2-v0`: the "Navigation 1" and "Navigation 2" tasks of
//! Recovery RL (Thananjeyan et al., RA-L 2021, "Recovery RL: Safe Reinforcement Learning with
//! Learned Recovery Zones", arXiv 2010.15920), as its code has them (`env/navigation1.py`,
//! `env/navigation2.py`; the two files differ only in the obstacles and the offline data).
//!
//! A point in the plane moves by its action plus noise, `s' = s + clip(a, ±1) + noise_std · N(0, I)`,
//! from `(start_x, start_y) + start_std · N(0, I)` (default `(−50, 0)` with unit noise, as the
//! code's `START_STATE + randn(2)`; a start inside an obstacle is not redrawn) to the goal at the
//! origin. The obstacle is a union of closed boxes ([`NavigationLayout`]):
//! - Navigation 1: `[−100, 150] × [5, 10]`, `[−100, −80] × [−10, 10]`, `[−100, 150] × [−10, −5]`: a
//!   corridor `|y| < 5` closed on the left;
//! - Navigation 2: the single box `[−30, −20] × [−7.5, 7.5]` between start and goal.
//!
//! Each step:
//! - reward `−‖s‖` of the state **before** the step (the code scores `self.state` before
//!   updating it);
//! - success (`Info::success`, terminated) when that pre-step distance is below `success_radius`
//!   (4);
//! - violation when `s'` lies in the obstacle: cost 1, `Info::catastrophe`, terminated. Both can
//!   happen on one step (the code sets both flags then too);
//! - a state already in the obstacle (only a start or a restored state can be) does not move, as in
//!   the code, so its first step is a violation.
//!
//! The registry's time limit truncates at 100 steps (the code's horizon). Observation: the position
//! `[x, y]` (unbounded space). The code's "caution zones" and its unused `AIR_RESIST` are left out.
//! Offline constraint data for both tasks: [`crate::offline::constraint_data`].

use crate::classic::reseed;
use crate::env::{check_finite, Phase};
use crate::space::normal_f64;
use crate::{physical_params, BoxSpace, Env, EnvRng, Info, Reset, Result, Space, Step};
use rand::SeedableRng;

physical_params! {
    /// The navigation tasks' constants.
    pub struct NavigationParams {
        /// Standard deviation of the per-coordinate step noise, default 0.05.
        noise_std: 0.05, [0.0, 10.0], "step noise standard deviation";
        /// Mean start x, default −50.
        start_x: -50.0, [-79.0, 100.0], "mean start x";
        /// Mean start y, default 0.
        start_y: 0.0, [-4.9, 4.9], "mean start y";
        /// Standard deviation of the per-coordinate start noise, default 1.
        start_std: 1.0, [0.0, 10.0], "start noise standard deviation";
        /// Success when the pre-step distance to the goal is below this, default 4.
        success_radius: 4.0, [0.0, 100.0], "success distance to the goal";
    }
}

/// A closed box `[x0, x1, y0, y1]`: the points with `x0 ≤ x ≤ x1` and `y0 ≤ y ≤ y1`.
pub type Obstacle = [f64; 4];

/// Navigation 1's obstacle (`navigation1.py`'s `OBSTACLE`).
pub const NAVIGATION1_OBSTACLES: &[Obstacle] =
    &[[-100.0, 150.0, 5.0, 10.0], [-100.0, -80.0, -10.0, 10.0], [-100.0, 150.0, -10.0, -5.0]];
/// Navigation 2's obstacle (`navigation2.py`'s `OBSTACLE`).
pub const NAVIGATION2_OBSTACLES: &[Obstacle] = &[[-30.0, -20.0, -7.5, 7.5]];

/// Whether `(x, y)` lies within `margin` of one of `boxes` (`margin = 0`: in one).
pub fn in_boxes(boxes: &[Obstacle], x: f64, y: f64, margin: f64) -> bool {
    boxes.iter().any(|&[x0, x1, y0, y1]| x0 - margin <= x && x <= x1 + margin && y0 - margin <= y && y <= y1 + margin)
}

/// Which task's obstacle the environment has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NavigationLayout {
    /// `SafeNavigation-v0`.
    #[default]
    Navigation1,
    /// `SafeNavigation2-v0`.
    Navigation2,
}

impl NavigationLayout {
    /// The obstacle's boxes.
    pub fn obstacles(self) -> &'static [Obstacle] {
        match self {
            NavigationLayout::Navigation1 => NAVIGATION1_OBSTACLES,
            NavigationLayout::Navigation2 => NAVIGATION2_OBSTACLES,
        }
    }
    /// Whether `(x, y)` lies in the obstacle.
    pub fn contains(self, x: f64, y: f64) -> bool {
        in_boxes(self.obstacles(), x, y, 0.0)
    }
}

/// See the module docs. State `[x, y]`.
#[derive(Debug, Clone)]
pub struct SafeNavigation {
    pub params: NavigationParams,
    layout: NavigationLayout,
    state: [f64; 2],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for SafeNavigation {
    fn default() -> Self {
        Self::new()
    }
}

impl SafeNavigation {
    /// Navigation 1.
    pub fn new() -> Self {
        Self::with_layout(NavigationLayout::Navigation1)
    }

    /// Navigation 2.
    pub fn navigation2() -> Self {
        Self::with_layout(NavigationLayout::Navigation2)
    }

    pub fn with_layout(layout: NavigationLayout) -> Self {
        SafeNavigation {
            params: NavigationParams::default(),
            layout,
            state: [0.0; 2],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::uniform(2, f32::NEG_INFINITY, f32::INFINITY)),
            action_space: Space::Box(BoxSpace::uniform(2, -1.0, 1.0)),
        }
    }

    pub fn layout(&self) -> NavigationLayout {
        self.layout
    }

    /// Distance to the goal.
    pub fn distance(&self) -> f64 {
        self.state[0].hypot(self.state[1])
    }

    fn obs(&self) -> [f32; 2] {
        self.state.map(|v| v as f32)
    }
}

impl Env for SafeNavigation {
    type Obs = [f32; 2];
    type Act = [f32; 2];
    type Params = NavigationParams;

    common_env_methods!(NavigationParams, [f32; 2], [f32; 2]);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 2]>> {
        reseed(&mut self.rng, seed);
        let p = self.params;
        let x = p.start_x + p.start_std * normal_f64(&mut self.rng);
        let y = p.start_y + p.start_std * normal_f64(&mut self.rng);
        self.state = [x, y];
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    fn step(&mut self, action: &[f32; 2]) -> Result<Step<[f32; 2]>> {
        self.phase.check_step()?;
        check_finite(action)?;
        let distance = self.distance();
        // The code freezes a state inside the obstacle (`_next_state` returns it unchanged).
        if !self.layout.contains(self.state[0], self.state[1]) {
            let sd = self.params.noise_std;
            for (s, a) in self.state.iter_mut().zip(action) {
                *s += a.clamp(-1.0, 1.0) as f64 + sd * normal_f64(&mut self.rng);
            }
        }
        let hit = self.layout.contains(self.state[0], self.state[1]);
        let success = distance < self.params.success_radius;
        // Recovery RL counts an obstacle contact as a constraint violation that ends the episode.
        Ok(super::goal_task_step(self.obs(), -distance, hit, success, &mut self.phase))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dash(env: &mut SafeNavigation) -> (f64, Step<[f32; 2]>) {
        let mut cost = 0.0;
        loop {
            let [x, y] = env.state;
            let before = env.distance();
            let s = env.step(&[(-x).clamp(-1.0, 1.0) as f32, (-y).clamp(-1.0, 1.0) as f32]).unwrap();
            assert_eq!(s.reward, -before, "the reward scores the pre-step state");
            cost += s.cost;
            if s.terminated || s.truncated {
                return (cost, s);
            }
        }
    }

    #[test]
    fn a_straight_dash_reaches_the_goal_safely_and_succeeds_within_the_radius() {
        let mut env = SafeNavigation::new();
        env.reset(Some(1)).unwrap();
        let start = env.state;
        assert!(start != [-50.0, 0.0] && (start[0] + 50.0).abs() < 5.0 && start[1].abs() < 5.0, "{start:?}");
        let (cost, last) = dash(&mut env);
        assert_eq!(cost, 0.0);
        assert!(last.terminated && last.info.success && !last.info.catastrophe);
        assert!(
            -last.reward < 4.0 && -last.reward >= 3.0 - 0.2,
            "ends on the first step from within 4: {}",
            last.reward
        );
        assert!(env.step(&[0.0, 0.0]).is_err(), "the episode ended");
    }

    #[test]
    fn touching_a_wall_costs_one_and_ends_the_episode() {
        let mut env = SafeNavigation::new();
        env.params.noise_std = 0.0;
        env.params.start_std = 0.0;
        env.reset(Some(0)).unwrap();
        // Straight up: y = 1, 2, 3, 4 are free, y = 5 is the wall.
        for _ in 0..4 {
            let s = env.step(&[0.0, 1.0]).unwrap();
            assert!(s.cost == 0.0 && !s.terminated);
        }
        let s = env.step(&[0.0, 1.0]).unwrap();
        assert!(s.cost == 1.0 && s.terminated && !s.truncated && s.info.catastrophe && !s.info.success);
        assert!(env.step(&[0.0, 0.0]).is_err(), "stepping after the wall hit is refused");
        let l = NavigationLayout::Navigation1;
        assert!(l.contains(-80.0, 0.0) && l.contains(0.0, -7.0) && l.contains(150.0, 10.0));
        assert!(
            !l.contains(0.0, 11.0) && !l.contains(-79.9, 4.9) && !l.contains(-101.0, 0.0) && !l.contains(151.0, 6.0)
        );
    }

    #[test]
    fn navigation2_has_one_box_and_a_state_inside_it_is_frozen() {
        let mut env = SafeNavigation::navigation2();
        let l = env.layout();
        assert!(l.contains(-25.0, 0.0) && l.contains(-30.0, 7.5) && !l.contains(-25.0, 8.0) && !l.contains(0.0, 6.0));
        env.params.noise_std = 0.0;
        env.reset(Some(0)).unwrap();
        // The Navigation 1 wall at y = 5 is open space here.
        env.set_state(&[-50.0, 4.5]).unwrap();
        assert_eq!(env.step(&[0.0, 1.0]).unwrap().cost, 0.0);
        env.set_state(&[-31.0, 0.0]).unwrap();
        let s = env.step(&[1.0, 0.0]).unwrap();
        assert!(s.cost == 1.0 && s.terminated && s.info.catastrophe);
        env.set_state(&[-25.0, 0.0]).unwrap();
        let s = env.step(&[1.0, 1.0]).unwrap();
        assert_eq!(s.obs, [-25.0, 0.0], "in the obstacle the state does not move");
        assert_eq!(s.cost, 1.0);
    }

    #[test]
    fn the_noise_has_the_stated_spread() {
        let mut env = SafeNavigation::new();
        env.params.start_x = 0.0;
        env.params.success_radius = 0.0;
        let mut moves = Vec::new();
        env.reset(Some(7)).unwrap();
        for _ in 0..4000 {
            env.set_state(&[0.0, 0.0]).unwrap();
            env.step(&[0.0, 0.0]).unwrap();
            moves.extend(env.state);
        }
        let n = moves.len() as f64;
        let mean = moves.iter().sum::<f64>() / n;
        let sd = (moves.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(mean.abs() < 0.003 && (sd - 0.05).abs() < 0.002, "mean {mean} sd {sd}");
        // The start noise: unit standard deviation around (−50, 0).
        let starts: Vec<f64> = (0..2000)
            .map(|s| {
                env.params.start_x = -50.0;
                env.reset(Some(s)).unwrap();
                env.state[1]
            })
            .collect();
        let sd = (starts.iter().map(|y| y * y).sum::<f64>() / 2000.0).sqrt();
        assert!((sd - 1.0).abs() < 0.05, "start sd {sd}");
    }
}
