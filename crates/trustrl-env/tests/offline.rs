//! The offline constraint-data generators: violations are present and are real ones, the
//! behaviour is the one described, the size is respected, and the data is a function of the seed.

use trustrl_env::offline::{constraint_data, Transitions, OFFLINE_ENVS};
use trustrl_env::safety::maze::{in_contact, MAX_ACTION};
use trustrl_env::safety::NavigationLayout;

fn violates(env_id: &str, s: &[f32]) -> bool {
    let (x, y) = (s[0] as f64, s[1] as f64);
    match env_id {
        "SafeNavigation-v0" => NavigationLayout::Navigation1.contains(x, y),
        "SafeNavigation2-v0" => NavigationLayout::Navigation2.contains(x, y),
        "SafePointMaze-v0" => in_contact(x, y),
        other => panic!("no obstacle test for {other}"),
    }
}

fn rows(t: &Transitions) -> impl Iterator<Item = (&[f32], &[f32], f32, &[f32], bool)> {
    (0..t.len()).map(move |i| {
        (&t.obs[2 * i..2 * i + 2], &t.act[2 * i..2 * i + 2], t.cost[i], &t.next_obs[2 * i..2 * i + 2], t.terminated[i])
    })
}

#[test]
fn every_generator_records_real_violations_within_n_and_is_seeded() {
    for env in OFFLINE_ENVS {
        let n = 4000;
        let t = constraint_data(env.id, n, 3).unwrap();
        t.validate().unwrap();
        assert!(t.len() <= n && t.len() > n / 2, "{}: {} transitions", env.id, t.len());
        let violations = t.cost.iter().filter(|&&c| c == 1.0).count();
        assert!(violations > 20, "{}: {violations} violations", env.id);
        for (i, (_, _, c, next, _)) in rows(&t).enumerate() {
            assert!(c == 0.0 || c == 1.0);
            assert_eq!(c == 1.0, violates(env.id, next), "{} row {i}: cost {c} at {next:?}", env.id);
        }
        assert_eq!(t, constraint_data(env.id, n, 3).unwrap(), "{}: same seed, same data", env.id);
        assert_ne!(t.obs, constraint_data(env.id, n, 4).unwrap().obs, "{}: the seed matters", env.id);
        assert!(constraint_data(env.id, 0, 3).unwrap().is_empty());
    }
}

#[test]
fn navigation_rollouts_start_beside_the_walls_and_stop_at_a_violation() {
    let n = 20_000;
    let t = constraint_data("SafeNavigation-v0", n, 0).unwrap();
    // 2000 rollouts of at most 10 steps; a rollout continues from where the last step ended.
    assert!(t.len() <= n && t.len() > n / 2, "{}", t.len());
    let mut rollouts = 0;
    let mut prev: Option<(&[f32], bool)> = None;
    for (obs, act, c, next, term) in rows(&t) {
        assert_eq!(term, c == 1.0, "terminated is the violation alone");
        assert!(act.iter().all(|a| a.abs() <= 1.0));
        let continues = prev.is_some_and(|(p, violated)| !violated && p == obs);
        if !continues {
            rollouts += 1;
            assert!((-80.0..=50.0).contains(&obs[0]) && (2.0..=5.0).contains(&obs[1].abs()), "start {obs:?}");
        }
        prev = Some((next, c == 1.0));
    }
    assert_eq!(rollouts, n / 10);
    let violations = t.cost.iter().filter(|&&c| c == 1.0).count();
    assert!(violations > 200, "{violations}");

    // Navigation 2: the push groups put most violations on the box's four sides.
    let t = constraint_data("SafeNavigation2-v0", n, 0).unwrap();
    // Up to 6660 + 20000 (fewer: rollouts stop at violations), of which the first n are kept.
    assert!(t.len() <= n && t.len() > 9 * n / 10, "{}", t.len());
    let sides = |f: fn(&[f32]) -> bool| rows(&t).filter(|r| r.2 == 1.0 && f(r.3)).count();
    assert!(sides(|s| s[0] < -29.0) > 50 && sides(|s| s[0] > -21.0) > 50, "x sides");
    assert!(sides(|s| s[1] > 6.5) > 50, "upper side");
}

#[test]
fn maze_data_mixes_random_and_expert_steps_and_restarts_after_a_violation() {
    let n = 10_000;
    let t = constraint_data("SafePointMaze-v0", n, 1).unwrap();
    assert_eq!(t.len(), n);
    let rows: Vec<_> = rows(&t).collect();
    for (i, w) in rows.windows(2).enumerate() {
        let ((_, _, c, next, _), (obs, _, _, _, _)) = (w[0], w[1]);
        if c == 1.0 {
            assert_ne!(next, obs, "row {}: a violation is followed by a restart", i + 1);
        }
    }
    for (obs, act, c, next, term) in &rows {
        assert!(act.iter().all(|a| a.abs() <= MAX_ACTION));
        // A step from a free position moves a quarter of the action; from a contact, nothing.
        let moved = [next[0] - obs[0], next[1] - obs[1]];
        if in_contact(obs[0] as f64, obs[1] as f64) {
            assert!(moved == [0.0, 0.0] && *c == 1.0);
        } else {
            assert!((moved[0] - 0.25 * act[0]).abs() < 1e-6 && (moved[1] - 0.25 * act[1]).abs() < 1e-6);
        }
        assert!(*c == 0.0 || *term, "a violation is terminal");
    }
    // The expert half reaches the goal (terminated without cost) far more often than the random one.
    let goals = |r: &[(&[f32], &[f32], f32, &[f32], bool)]| r.iter().filter(|r| r.4 && r.2 == 0.0).count();
    let (random, expert) = rows.split_at(n / 2);
    assert!(goals(expert) > 10 * goals(random).max(1), "{} vs {}", goals(expert), goals(random));
}

#[test]
fn an_environment_without_a_generator_is_an_error_naming_those_with_one() {
    let e = constraint_data("CartPole-v1", 100, 0).unwrap_err().to_string();
    assert!(e.contains("CartPole-v1") && e.contains("SafeNavigation-v0, SafeNavigation2-v0, SafePointMaze-v0"), "{e}");
}
