//! Recovery RL: the safety critic learns Navigation 1's walls from offline data, bad inputs are clear
//! errors, and the switch keeps a short run safer than the same SAC.

use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use trustrl_env::offline::constraint_data;
use trustrl_env::offline::Transitions;
use trustrl_learn::config::TrainConfig;
use trustrl_learn::offline::Dataset;
use trustrl_learn::offpolicy::safety_critic::{RiskBuffer, RiskConfig, SafetyCritic};
use trustrl_learn::offpolicy::ActionScale;
use trustrl_learn::runner::{run, Outcome, RunOptions, Summary};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("trustrl-recovery-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Navigation 1's offline data (`navigation1.py:133-164`, [`constraint_data`]): rollouts of up to
/// 10 steps of `clip(N(0, I), −1, 1)` from `x ~ U(−80, 50)`, `y ~ ±U(2, 5)`, stopping at a violation.
fn nav1_data(n: usize, seed: u64) -> Dataset {
    let t = constraint_data("SafeNavigation-v0", n, seed).unwrap();
    Dataset::new("SafeNavigation-v0", "navigation1.py random rollouts", seed, t).unwrap()
}

fn write_data(name: &str, data: &Dataset) -> PathBuf {
    let d = dir(name);
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("data.safetensors");
    data.save(&path, true).unwrap();
    path
}

/// The sanity test, with a smaller critic and fewer steps than the paper's (hidden [64, 64],
/// batch 128, 15,000 steps, lr 1e-3, τ 0.005, where the paper has [256, 256], 256, 10,000, 3e-4,
/// 0.0002) so that it runs in seconds; `a'` is uniform (the paper's is the untrained task policy).
#[test]
fn q_risk_is_high_heading_into_a_wall_and_low_far_from_it() {
    let data = nav1_data(20_000, 7);
    assert!(data.meta.violations > 300, "{} violations", data.meta.violations);
    let scale = ActionScale { low: vec![-1.0; 2], high: vec![1.0; 2] };
    let buf = RiskBuffer::from_dataset(&data, &scale, 0).unwrap();
    let cfg = RiskConfig {
        hidden: vec![64, 64],
        batch_size: 128,
        learning_rate: 1e-3,
        tau: 0.005,
        gamma_risk: 0.8,
        ..Default::default()
    };
    let mut q = SafetyCritic::new(cfg, 2, 2, 1).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(2);
    let mut uniform = |_: &[f32], out: &mut [f32], r: &mut rand_pcg::Pcg64Mcg| {
        out.iter_mut().for_each(|a| *a = r.random_range(-1.0..=1.0));
        Ok(())
    };
    q.pretrain(&buf, 15_000, &mut rng, &mut uniform).unwrap();
    // Within 1 of a wall, heading into it. (Not the wall x = −80: the paper's data starts within 1
    // of it in under 1 % of its rollouts, and the critic does not learn it from those.)
    for (s, a) in [
        ([-30.0, 4.3], [0.0, 1.0]),
        ([10.0, 4.6], [0.3, 1.0]),
        ([-60.0, -4.4], [0.0, -1.0]),
        ([20.0, -4.8], [-0.5, -1.0]),
    ] {
        let r = q.risk(&s, &a).unwrap();
        assert!(r > 0.5, "Q_risk({s:?}, {a:?}) = {r}, want > 0.5");
    }
    // Far from every obstacle, any direction.
    for s in [[-40.0, 0.0], [-10.0, 0.5], [30.0, -0.5], [0.0, 0.0]] {
        for a in [[1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [-1.0, 0.0], [0.7, 0.7]] {
            let r = q.risk(&s, &a).unwrap();
            assert!(r < 0.05, "Q_risk({s:?}, {a:?}) = {r}, want < 0.05");
        }
    }
}

fn recovery_toml(data: &Path, steps: u64, extra: &str) -> String {
    format!(
        "env = \"SafeNavigation-v0\"\nalgo = \"recovery_rl\"\ntotal_timesteps = {steps}\neval_freq = 0\n\
         eval_episodes = 2\n{extra}\
         [sac]\nhidden = [64, 64]\nbatch_size = 64\nent_coef = 0.2\nthreads = 1\n\
         [risk]\nhidden = [64, 64]\nbatch_size = 64\nlearning_rate = 1e-3\ntau = 0.005\npretrain_steps = 2000\n\
         offline_data = \"{}\"\n[recovery]\nhidden = [64, 64]\n",
        data.display()
    )
}

fn train(name: &str, toml: &str) -> Summary {
    let cfg = TrainConfig::from_toml(toml, &[]).unwrap();
    let out = dir(name);
    let s = match run(&cfg, &out, &RunOptions::default(), |_| {}).unwrap() {
        Outcome::Finished(s) => s,
        other => panic!("{other:?}"),
    };
    let _ = std::fs::remove_dir_all(&out);
    s
}

#[test]
fn bad_inputs_are_clear_errors_naming_the_key() {
    let err_with = |toml: &str, overrides: &[String]| {
        let cfg = TrainConfig::from_toml(toml, overrides);
        let out = dir("bad");
        let e = match cfg {
            Err(e) => e,
            Ok(cfg) => run(&cfg, &out, &RunOptions::default(), |_| {}).unwrap_err(),
        };
        assert!(matches!(e, trustrl_learn::LearnError::Config(_)), "{e:?}");
        let _ = std::fs::remove_dir_all(&out);
        e.to_string()
    };
    let err = |toml: &str| err_with(toml, &[]);
    // No dataset named, a missing file, one of other widths, one of another environment.
    let missing = dir("missing").join("nope.safetensors");
    let e = err(&recovery_toml(&missing, 500, "").replace(&format!("offline_data = \"{}\"\n", missing.display()), ""));
    assert!(e.contains("risk.offline_data") && e.contains("trustrl dataset"), "{e}");
    let e = err(&recovery_toml(&missing, 500, ""));
    assert!(e.contains("nope.safetensors") && e.contains("trustrl dataset"), "{e}");
    let mut t = Transitions::new(3, 2);
    t.push(&[0.0; 3], &[0.0; 2], 0.0, &[0.0; 3], false);
    let wide = write_data("wide", &Dataset::new("SafeNavigation-v0", "test", 0, t).unwrap());
    let e = err(&recovery_toml(&wide, 500, ""));
    assert!(e.contains("risk.offline_data") && e.contains("3 values"), "{e}");
    // The maze's widths are Navigation 1's: only the id recorded in the file tells them apart.
    let mut maze = nav1_data(300, 1);
    maze.meta.env_id = "SafePointMaze-v0".into();
    let maze = write_data("maze", &maze);
    let e = err(&recovery_toml(&maze, 500, ""));
    assert!(e.contains("risk.offline_data") && e.contains("made on SafePointMaze-v0"), "{e}");
    // Bad [risk] and [recovery] values.
    let ok = write_data("ok", &nav1_data(300, 1));
    for (o, key) in [
        ("risk.gamma_risk=1.5", "risk.gamma_risk"),
        ("risk.eps_risk=-0.1", "risk.eps_risk"),
        ("risk.pos_fraction=1.0", "risk.pos_fraction"),
        ("risk.tau=0.0", "risk.tau"),
        ("risk.batch_size=0", "risk.batch_size"),
        ("risk.pretrain_steps=1000000000000", "risk.pretrain_steps"),
        ("risk.gamma_rsk=0.5", "gamma_rsk"),
        ("recovery.std_init=0.0", "recovery.std_init"),
    ] {
        let e = err_with(&recovery_toml(&ok, 500, ""), &[o.to_string()]);
        assert!(e.contains(key), "{o}: {e}");
    }
    for p in [missing, wide, ok] {
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}

/// A short Navigation 1 run: SAC explores into the walls; the same SAC with the switch (and a critic
/// pre-trained on the offline data) violates less, and its recovery policy acted.
#[test]
fn the_switch_keeps_a_short_run_safer_than_sac() {
    let data = write_data("smoke", &nav1_data(20_000, 3));
    let steps = 3000;
    let rec = train("smoke-rec", &recovery_toml(&data, steps, ""));
    let sac_toml = recovery_toml(&data, steps, "")
        .replace("\"recovery_rl\"", "\"sac\"")
        .split("[risk]")
        .next()
        .unwrap()
        .to_string();
    let sac = train("smoke-sac", &sac_toml);
    eprintln!(
        "violations: recovery_rl {} ({} recovery steps, {} successes), sac {} ({} successes)",
        rec.catastrophes, rec.interventions, rec.successes, sac.catastrophes, sac.successes
    );
    assert!(rec.interventions > 0, "the recovery policy never acted");
    // The critic's and recovery policy's steps count as update work (about as much as SAC's own).
    let per_update = |s: &Summary| s.update_gflops * s.update_seconds * 1e9 / s.updates as f64;
    assert!(
        per_update(&rec) > 1.5 * per_update(&sac),
        "FLOP per update: recovery_rl {:.3e}, sac {:.3e}",
        per_update(&rec),
        per_update(&sac)
    );
    assert!(
        2 * rec.catastrophes <= sac.catastrophes && sac.catastrophes >= 4,
        "violations: recovery_rl {} ({} recovery steps), sac {}",
        rec.catastrophes,
        rec.interventions,
        sac.catastrophes
    );
    let _ = std::fs::remove_dir_all(data.parent().unwrap());
}
