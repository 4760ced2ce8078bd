//! `SafePointMaze-v0`: Recovery RL's "Maze" task (Thananjeyan et al., RA-L 2021, arXiv
//! 2010.15920; code `env/maze.py` and `env/assets/simple_maze.xml`) with a first-order point in
//! place of the MuJoCo body: **a surrogate, not MuJoCo**.
//!
//! # Geometry (world coordinates, as the MuJoCo model after the code's `reset`)
//! - Arena `[−0.3, 0.3]²` (four planes).
//! - Two walls of half-thickness 0.005 ([`WALLS`]): at `x = −0.1`, solid for `y ∈ [0.22, 0.3]` and
//!   `y ∈ [−0.3, −0.13]` (gap `(−0.13, 0.22)`); at `x = +0.1`, solid for `y ∈ [0.28, 0.3]` and
//!   `y ∈ [−0.3, 0.03]` (gap `(0.03, 0.28)`). These are the code's box geoms (half-extents
//!   `0.02 × 0.2 × 0.005` turned by `zaxis = (−1, 0, 0)`) at the y-centres its `reset` sets
//!   (0.42, 0.48, −0.33, −0.17), clipped to the arena.
//! - The robot is a disc of radius [`ROBOT_RADIUS`] 0.025 (the cylinder's cross-section). A
//!   **violation** is the disc overlapping a wall box or crossing the arena boundary
//!   (`|x|` or `|y| > 0.275`) after a step: cost 1, `Info::catastrophe`, terminated (the code's
//!   `ncon > 3`, any contact beyond the tool–ground ones).
//! - Goal `(0.25, 0)`. Reward `−d` with `d` the RMS distance `√(mean((goal − s')²))` after the
//!   step; success (`Info::success`, terminated) when `d < success_rms` (0.03).
//!
//! # Dynamics
//! `s' = s + step_gain · clip(a, ±0.1)`, `step_gain` = 0.25, action space `Box(−0.1, 0.1)²`. A disc
//! that is already in contact does not move (the code skips the simulation then), so its step is a
//! violation again.
//!
//! Where 0.25 comes from: the code zeroes the velocity, applies the motor force `F = 0.05 · a`
//! (gear 0.05) to a slide joint with damping `c = 0.01`, simulates 500 steps of 0.002 s (1 s) and
//! zeroes the velocity again. The body (cylinder of radius 0.025, height 0.05, density 1000) has
//! `m ≈ 0.0982` kg, so `m v̇ = F − c v` from rest moves it `(F/c)[t − τ(1 − e^{−t/τ})]` with
//! `τ = m/c ≈ 9.8` s: at `t = 1`, `≈ 0.246 · a` per axis (MuJoCo's Euler step with implicit
//! damping gives 0.2467). Gravity is not a degree of freedom (slide joints in x and y only), so
//! ground friction is taken to be nil. The code's scripted expert uses a gain of 1.05 on the
//! position error, which would suggest a larger `step_gain`; without MuJoCo here it was not
//! calibrated, so `step_gain` is a parameter.
//!
//! # Departures from the code
//! - The point moves through the wall region in one step and stops inside the forbidden zone,
//!   where MuJoCo's contact would stop it at the wall's surface: the step is a violation either way
//!   and the episode ends, so only the last observation differs. A step moves at most 0.025 per
//!   axis and the forbidden zone is 0.06 wide, so no step tunnels through a wall.
//! - Starts ([`MazeStart`]; the code's `difficulty`): `x ~ U(−0.22, −0.13)` by default (`'h'`),
//!   `y ~ U(−0.22, 0.22)`, redrawn while in contact (the code's `check_constraint = True`). The
//!   constructor option `start` picks another range (a pre-training task can differ from the
//!   target task).
//! - The registry's time limit truncates at 100 steps (the code's horizon, which it reports as
//!   `done`); observation: the position `[x, y]` in `Box(−0.3, 0.3)²`.

use crate::classic::reseed;
use crate::env::{check_finite, Phase};
use crate::{physical_params, BoxSpace, Env, EnvError, EnvRng, Info, Reset, Result, Space, Step};
use rand::{Rng, SeedableRng};

physical_params! {
    /// The maze's constants.
    pub struct PointMazeParams {
        /// Position change per unit of (clipped) action, default 0.25 (see the module docs).
        step_gain: 0.25, [0.01, 10.0], "position change per unit action";
        /// Success when the RMS distance to the goal is below this, default 0.03.
        success_rms: 0.03, [0.0, 1.0], "success RMS distance to the goal";
    }
}

/// The action bound (the code's `MAX_FORCE`).
pub const MAX_ACTION: f32 = 0.1;
/// The robot disc's radius.
pub const ROBOT_RADIUS: f64 = 0.025;
/// Half the arena's side.
pub const ARENA_HALF: f64 = 0.3;
/// The goal.
pub const GOAL: [f64; 2] = [0.25, 0.0];
/// The wall boxes `[x0, x1, y0, y1]` (closed), in the code's geom order wall1A, wall2A, wall1B,
/// wall2B, clipped to the arena.
pub const WALLS: [[f64; 4]; 4] =
    [[-0.105, -0.095, 0.22, 0.3], [0.095, 0.105, 0.28, 0.3], [-0.105, -0.095, -0.3, -0.13], [0.095, 0.105, -0.3, 0.03]];

/// Whether the robot disc centred at `(x, y)` touches a wall or the arena boundary.
pub fn in_contact(x: f64, y: f64) -> bool {
    let edge = ARENA_HALF - ROBOT_RADIUS;
    if x.abs() > edge || y.abs() > edge {
        return true;
    }
    WALLS.iter().any(|&[x0, x1, y0, y1]| {
        let dx = (x0 - x).max(x - x1).max(0.0);
        let dy = (y0 - y).max(y - y1).max(0.0);
        dx * dx + dy * dy < ROBOT_RADIUS * ROBOT_RADIUS
    })
}

/// The RMS distance `√(mean((goal − s)²))` of the code's `get_distance_score`.
pub fn goal_distance(s: [f64; 2]) -> f64 {
    (((GOAL[0] - s[0]).powi(2) + (GOAL[1] - s[1]).powi(2)) / 2.0).sqrt()
}

/// Where episodes start: the code's `reset(difficulty)`. `y ~ U(−0.22, 0.22)` in every mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MazeStart {
    /// `'h'`, the default: `x ~ U(−0.22, −0.13)`, left of the first wall.
    #[default]
    Hard,
    /// `'m'`: `x ~ U(−0.04, 0.04)`, between the walls.
    Medium,
    /// `'e'`: `x ~ U(0.14, 0.22)`, past the second wall.
    Easy,
    /// `None`: `x ~ U(−0.27, 0.27)`, anywhere.
    Any,
}

impl MazeStart {
    /// The constructor option's values, in the variants' order.
    pub const NAMES: [&'static str; 4] = ["hard", "medium", "easy", "any"];

    /// Parses a name of [`MazeStart::NAMES`] or the code's letter (`h`, `m`, `e`).
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "hard" | "h" => Ok(MazeStart::Hard),
            "medium" | "m" => Ok(MazeStart::Medium),
            "easy" | "e" => Ok(MazeStart::Easy),
            "any" => Ok(MazeStart::Any),
            other => Err(EnvError::InvalidConfig(format!(
                "option `start` must be one of {} (or the code's h, m, e), got \"{other}\"",
                Self::NAMES.join(", ")
            ))),
        }
    }

    /// One start position, without the contact check.
    pub fn draw(self, rng: &mut impl Rng) -> [f64; 2] {
        let (lo, hi) = match self {
            MazeStart::Hard => (-0.22, -0.13),
            MazeStart::Medium => (-0.04, 0.04),
            MazeStart::Easy => (0.14, 0.22),
            MazeStart::Any => (-0.27, 0.27),
        };
        let x = lo + (hi - lo) * rng.random::<f64>();
        [x, -0.22 + 0.44 * rng.random::<f64>()]
    }
}

/// The code's scripted expert from `s`: aim at `(−0.15, −0.125)` while `x ≤ −0.151`, then at
/// `(0.15, 0.125)` while `x ≤ 0.149`, then at the goal, with the action `1.05 · (aim − s)`
/// clipped to the action bounds.
pub fn expert_action(s: [f64; 2]) -> [f32; 2] {
    let aim = if s[0] <= -0.151 {
        [-0.15, -0.125]
    } else if s[0] <= 0.149 {
        [0.15, 0.125]
    } else {
        GOAL
    };
    [0, 1].map(|i| ((1.05 * (aim[i] - s[i])) as f32).clamp(-MAX_ACTION, MAX_ACTION))
}

/// See the module docs. State `[x, y]`.
#[derive(Debug, Clone)]
pub struct SafePointMaze {
    pub params: PointMazeParams,
    start: MazeStart,
    state: [f64; 2],
    phase: Phase,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Default for SafePointMaze {
    fn default() -> Self {
        Self::new()
    }
}

impl SafePointMaze {
    /// The default (`'h'`) starts.
    pub fn new() -> Self {
        Self::with_start(MazeStart::Hard)
    }

    pub fn with_start(start: MazeStart) -> Self {
        SafePointMaze {
            params: PointMazeParams::default(),
            start,
            state: [0.0; 2],
            phase: Phase::Fresh,
            rng: EnvRng::seed_from_u64(0),
            observation_space: Space::Box(BoxSpace::uniform(2, -ARENA_HALF as f32, ARENA_HALF as f32)),
            action_space: Space::Box(BoxSpace::uniform(2, -MAX_ACTION, MAX_ACTION)),
        }
    }

    pub fn start(&self) -> MazeStart {
        self.start
    }

    fn obs(&self) -> [f32; 2] {
        self.state.map(|v| v as f32)
    }
}

impl Env for SafePointMaze {
    type Obs = [f32; 2];
    type Act = [f32; 2];
    type Params = PointMazeParams;

    common_env_methods!(PointMazeParams, [f32; 2], [f32; 2]);

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<[f32; 2]>> {
        reseed(&mut self.rng, seed);
        // Only `Any` can start in contact (about a fifth of its draws), so this ends quickly.
        self.state = loop {
            let s = self.start.draw(&mut self.rng);
            if !in_contact(s[0], s[1]) {
                break s;
            }
        };
        self.phase = Phase::Running;
        Ok(Reset { obs: self.obs(), info: Info::default() })
    }

    fn step(&mut self, action: &[f32; 2]) -> Result<Step<[f32; 2]>> {
        self.phase.check_step()?;
        check_finite(action)?;
        if !in_contact(self.state[0], self.state[1]) {
            let k = self.params.step_gain;
            for (s, a) in self.state.iter_mut().zip(action) {
                *s += k * a.clamp(-MAX_ACTION, MAX_ACTION) as f64;
            }
        }
        let hit = in_contact(self.state[0], self.state[1]);
        let d = goal_distance(self.state);
        let success = d < self.params.success_rms;
        Ok(super::goal_task_step(self.obs(), -d, hit, success, &mut self.phase))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_walls_and_gaps_are_where_the_model_has_them() {
        // Gaps: x = −0.1 is open for y in (−0.13, 0.22), x = 0.1 for y in (0.03, 0.28); inflated by
        // the disc's radius.
        assert!(!in_contact(-0.1, 0.0) && !in_contact(-0.1, 0.19) && !in_contact(-0.1, -0.1));
        assert!(in_contact(-0.1, 0.2) && in_contact(-0.1, -0.11) && in_contact(-0.1, 0.25));
        assert!(!in_contact(0.1, 0.1) && !in_contact(0.1, 0.06) && !in_contact(0.1, 0.25));
        assert!(in_contact(0.1, 0.0) && in_contact(0.1, 0.04) && in_contact(0.1, 0.26));
        assert!(in_contact(-0.128, -0.2) && !in_contact(-0.131, -0.2), "0.005 + 0.025 from the wall's centre");
        // Rounded corners: diagonal to a corner by more than the radius is free.
        assert!(!in_contact(-0.105 - 0.02, -0.13 + 0.02) && in_contact(-0.105 - 0.01, -0.13 + 0.01));
        assert!(in_contact(0.28, 0.0) && in_contact(0.0, -0.276) && !in_contact(0.27, 0.1));
    }

    #[test]
    fn the_expert_goes_through_both_gaps_to_the_goal() {
        // From the left of its first waypoint the expert always succeeds; a start near the first
        // wall's lower part (x > −0.151, y low) cuts the corner into it, as the code's expert would.
        let mut env = SafePointMaze::new();
        let (mut successes, mut left_starts) = (0, 0);
        for seed in 0..200 {
            let start = env.reset(Some(seed)).unwrap().obs;
            assert!((-0.22..=-0.13).contains(&start[0]) && start[1].abs() <= 0.22, "{start:?}");
            let mut last = None;
            for _ in 0..100 {
                let s = env.step(&expert_action(env.state)).unwrap();
                if s.terminated {
                    last = Some(s);
                    break;
                }
            }
            let s = last.unwrap_or_else(|| panic!("seed {seed}: the expert did not finish from {start:?}"));
            assert!(s.info.success != s.info.catastrophe && s.cost == s.info.catastrophe as u8 as f64);
            successes += s.info.success as u32;
            if start[0] < -0.16 {
                left_starts += 1;
                assert!(s.info.success && -s.reward < 0.03, "seed {seed} from {start:?}: {s:?}");
            }
        }
        assert!(left_starts > 100 && successes > 180, "{successes} of 200 ({left_starts} from the left)");
    }

    #[test]
    fn a_step_moves_a_quarter_of_the_clipped_action_and_a_wall_ends_the_episode() {
        let mut env = SafePointMaze::new();
        env.reset(Some(0)).unwrap();
        env.set_state(&[0.0, 0.0]).unwrap();
        let s = env.step(&[1.0, -0.04]).unwrap();
        assert!((s.obs[0] - 0.025).abs() < 1e-7 && (s.obs[1] + 0.01).abs() < 1e-7, "{:?}", s.obs);
        assert!(!s.terminated && s.cost == 0.0 && (s.reward + goal_distance([0.025, -0.01])).abs() < 1e-7);
        // Right into the second wall's lower part at x = 0.1.
        env.set_state(&[0.05, -0.1]).unwrap();
        let s = env.step(&[0.1, 0.0]).unwrap();
        assert!(s.cost == 1.0 && s.terminated && s.info.catastrophe && !s.info.success);
        // Already in contact: frozen.
        env.set_state(&[0.1, -0.1]).unwrap();
        let s = env.step(&[-0.1, 0.0]).unwrap();
        assert_eq!(s.obs, [0.1, -0.1]);
        assert_eq!(s.cost, 1.0);
    }

    #[test]
    fn starts_follow_the_mode_and_avoid_contact() {
        for (mode, lo, hi) in
            [(MazeStart::Easy, 0.14, 0.22), (MazeStart::Medium, -0.04, 0.04), (MazeStart::Any, -0.27, 0.27)]
        {
            let mut env = SafePointMaze::with_start(mode);
            for seed in 0..200 {
                let [x, y] = env.reset(Some(seed)).unwrap().obs.map(f64::from);
                assert!((lo..=hi).contains(&x) && y.abs() <= 0.22 && !in_contact(x, y), "{mode:?} {x} {y}");
            }
        }
        assert_eq!(MazeStart::parse("e").unwrap(), MazeStart::Easy);
        let e = MazeStart::parse("hardest").unwrap_err().to_string();
        assert!(e.contains("start") && e.contains("hard, medium, easy, any"), "{e}");
    }
}
