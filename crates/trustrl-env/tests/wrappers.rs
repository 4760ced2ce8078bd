//! Wrappers: time limit, episode statistics, action clipping/rescaling, normalization.

use trustrl_env::classic::{CartPole, Pendulum};
use trustrl_env::wrappers::Wrapper;
use trustrl_env::wrappers::{
    ClipAction, EpisodeStats, NormalizeObservation, NormalizeReward, RescaleAction, RunningMeanStd, TimeLimit,
};
use trustrl_env::{Env, EnvError, Space};

#[test]
fn time_limit_truncates_exactly_at_the_limit() {
    let mut env = TimeLimit::new(Pendulum::new(), 7);
    for _ in 0..2 {
        env.reset(Some(0)).unwrap();
        for t in 1..=7 {
            let s = env.step(&[0.0]).unwrap();
            assert_eq!(s.truncated, t == 7);
            assert!(!s.terminated);
            assert_eq!(env.elapsed_steps(), t);
        }
        assert_eq!(env.step(&[0.0]), Err(EnvError::EpisodeEnded));
    }
    assert_eq!(env.max_episode_steps(), Some(7));
}

#[test]
fn episode_stats_sum_return_cost_and_length() {
    let mut env = EpisodeStats::new(TimeLimit::new(CartPole::new(), 500));
    env.reset(Some(3)).unwrap();
    let (mut ret, mut len) = (0.0, 0);
    let summary = loop {
        let s = env.step(&0).unwrap();
        ret += s.reward;
        len += 1;
        if s.done() {
            break s.info.episode.expect("the last step carries the summary");
        }
        assert!(s.info.episode.is_none());
    };
    assert_eq!((summary.ret, summary.length, summary.cost), (ret, len, 0.0));
    assert_eq!(env.recent().back(), Some(&*summary));
    assert_eq!(env.episodes(), 1);
}

#[test]
fn clip_action_clips_and_advertises_an_unbounded_space() {
    let mut a = ClipAction::new(Pendulum::new()).unwrap();
    assert_eq!(a.action_space().as_box().unwrap().high, vec![f32::INFINITY]);
    a.reset(Some(1)).unwrap();
    let mut b = a.inner().clone();
    assert_eq!(a.step(&[100.0]).unwrap(), b.step(&[2.0]).unwrap());
    assert!(matches!(a.step(&[f32::NAN]), Err(EnvError::InvalidAction(_))));
}

#[test]
fn rescale_action_maps_the_unit_box_onto_the_bounds() {
    let mut a = RescaleAction::new(Pendulum::new(), -1.0, 1.0).unwrap();
    assert_eq!(a.action_space(), &Space::Box(trustrl_env::BoxSpace::uniform(1, -1.0, 1.0)));
    a.reset(Some(2)).unwrap();
    for (x, y) in [(-1.0f32, -2.0f32), (0.0, 0.0), (1.0, 2.0), (0.5, 1.0)] {
        let mut c = a.clone();
        let mut d = a.inner().clone();
        assert_eq!(c.step(&[x]).unwrap(), d.step(&[y]).unwrap(), "{x} ↦ {y}");
    }
    assert!(matches!(a.step(&[1.5]), Err(EnvError::InvalidAction(_))), "outside [min, max] is refused");
    for _ in 0..100 {
        let s = a.sample_action();
        assert!((-1.0..=1.0).contains(&s[0]), "samples come from the rescaled space: {s:?}");
    }
    assert!(RescaleAction::new(Pendulum::new(), 1.0, -1.0).is_err());
}

#[test]
fn normalize_observation_matches_running_statistics() {
    let mut env = NormalizeObservation::new(TimeLimit::new(CartPole::new(), 500), 1e-8, None).unwrap();
    let mut raw_env = TimeLimit::new(CartPole::new(), 500);
    let mut rms = RunningMeanStd::new(4, 1e-4);
    let mut z = env.reset(Some(4)).unwrap().obs;
    let mut raw = raw_env.reset(Some(4)).unwrap().obs;
    for t in 0..200 {
        rms.update_one(raw.iter().map(|&v| v as f64));
        for i in 0..4 {
            let expect = ((raw[i] as f64 - rms.mean[i]) / (rms.var[i] + 1e-8).sqrt()) as f32;
            assert_eq!(z[i], expect, "step {t} dim {i}");
        }
        let a = t % 2;
        let (s, r) = (env.step(&a).unwrap(), raw_env.step(&a).unwrap());
        (z, raw) = (s.obs, r.obs);
        if s.done() {
            // The terminal observation was normalized (and counted) too.
            rms.update_one(raw.iter().map(|&v| v as f64));
            assert_eq!(z[0], ((raw[0] as f64 - rms.mean[0]) / (rms.var[0] + 1e-8).sqrt()) as f32);
            z = env.reset(None).unwrap().obs;
            raw = raw_env.reset(None).unwrap().obs;
        }
    }
    // Exported statistics restore into a fresh wrapper; frozen statistics stop moving.
    let stats = env.stats().clone();
    let mut fresh = NormalizeObservation::new(TimeLimit::new(CartPole::new(), 500), 1e-8, None).unwrap();
    fresh.set_stats(stats.clone()).unwrap();
    fresh.set_update(false);
    fresh.reset(Some(9)).unwrap();
    fresh.step(&0).unwrap();
    assert_eq!(fresh.stats(), &stats);
    // The mean after 200 CartPole steps is near zero and the variance well below 1 for x.
    assert!(stats.rms.count > 200.0 && stats.rms.var[0] < 1.0);
    let json = serde_json::to_string(&stats).unwrap();
    assert!(json.contains("\"mean\"") && json.contains("\"var\""));
}

#[test]
fn normalize_observation_clips_when_asked() {
    let mut env = NormalizeObservation::new(Pendulum::new(), 1e-8, Some(0.5)).unwrap();
    env.reset(Some(0)).unwrap();
    for _ in 0..50 {
        let s = env.step(&[2.0]).unwrap();
        assert!(s.obs.iter().all(|v| v.abs() <= 0.5));
    }
}

#[test]
fn normalize_reward_scales_by_the_discounted_return_std() {
    let gamma = 0.99;
    let mut env = NormalizeReward::new(TimeLimit::new(CartPole::new(), 500), gamma, 1e-8).unwrap();
    env.reset(Some(0)).unwrap();
    let mut rms = RunningMeanStd::new(1, 1e-4);
    let mut g = 0.0;
    for _ in 0..30 {
        let s = env.step(&1).unwrap();
        g = g * gamma * if s.terminated { 0.0 } else { 1.0 } + 1.0;
        rms.update_one([g]);
        assert!((s.reward - 1.0 / (rms.var[0] + 1e-8).sqrt()).abs() < 1e-12);
        assert_eq!(s.cost, 0.0);
        if s.done() {
            env.reset(None).unwrap();
        }
    }
    assert!(NormalizeReward::new(CartPole::new(), 1.5, 1e-8).is_err());
}

#[test]
fn wrappers_forward_parameters_and_state() {
    let mut env = EpisodeStats::new(TimeLimit::new(CartPole::new(), 500));
    env.params_mut().length = 0.9;
    assert_eq!(env.inner().inner().params.length, 0.9);
    env.set_param("masspole", 0.2).unwrap();
    assert_eq!(env.params().masspole, 0.2);
    env.reset(Some(0)).unwrap();
    env.set_state(&[0.0, 0.0, 0.1, 0.0]).unwrap();
    assert_eq!(env.state(), vec![0.0, 0.0, 0.1, 0.0]);
}

#[test]
fn batch_updates_equal_merging_the_batch_statistics() {
    let mut a = RunningMeanStd::new(2, 1e-4);
    a.update_batch(&[1.0, 10.0, 3.0, 30.0, 5.0, 20.0]);
    assert!((a.mean[0] - 3.0).abs() < 1e-3 && (a.mean[1] - 20.0).abs() < 1e-2, "{:?}", a.mean);
    // population variance of [1, 3, 5] is 8/3
    assert!((a.var[0] - 8.0 / 3.0).abs() < 1e-2, "{:?}", a.var);
    assert!((a.count - 3.0001).abs() < 1e-12);
}
