use super::env_arg_error;
use crate::usage;
use std::process::ExitCode;
use std::time::Instant;
use trustrl_env::vector::{Autoreset, RandomPolicy, Rollout, VecActions, VecConfig, VecEnv};
use trustrl_env::{make, DynEnv};

#[derive(clap::Subcommand)]
pub enum Bench {
    /// Environment stepping throughput with random actions (autoreset included).
    Env(EnvArgs),
    /// Every learner's update shape (forward, loss gradient, backward, clip, Adam) on 1 and 2 threads,
    /// next to the one- and two-core GEMM rooflines.
    Nn(NnArgs),
    /// Full SAC, TD3 and DDPG gradient steps (Pendulum-v1 shapes) on 1 and 2 threads, next to the
    /// one- and two-core rooflines.
    Offpolicy(OffArgs),
}

#[derive(clap::Args)]
pub struct OffArgs {
    /// Seconds to time all configurations (split into alternating slices).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Hidden width of SAC's actor and critics (two layers).
    #[arg(long, default_value_t = 256)]
    width: usize,
    /// Minibatch size.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct NnArgs {
    /// Seconds to time each configuration.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct EnvArgs {
    /// Environment ID, e.g. CartPole-v1 (see `trustrl envs`).
    id: String,
    /// Number of copies; more than 1 steps a vector environment.
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Total environment steps to time.
    #[arg(long, default_value_t = 5_000_000)]
    steps: u64,
    /// Threads stepping a vector environment (the calling thread included).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// With several copies: steps per copy collected per call of `VecEnv::rollout` (random policy
    /// evaluated on the stepping threads); 1 calls `VecEnv::step` once per batch instead.
    #[arg(long, default_value_t = 128)]
    segment: usize,
    /// Autoreset mode of a vector environment.
    #[arg(long, value_enum, default_value_t = AutoresetArg::NextStep)]
    autoreset: AutoresetArg,
    /// Seed of the environments (and so of their random actions).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object (`steps_per_s` is total environment steps per second).
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum AutoresetArg {
    NextStep,
    SameStep,
}

pub fn run(b: Bench) -> anyhow::Result<ExitCode> {
    match b {
        Bench::Env(a) => bench_env(a),
        Bench::Nn(a) => bench_nn(a),
        Bench::Offpolicy(a) => bench_offpolicy(a),
    }
}

fn bench_offpolicy(a: OffArgs) -> anyhow::Result<ExitCode> {
    use trustrl_learn::offpolicy::sac::{Sac, SacConfig, SacRun};
    use trustrl_learn::offpolicy::td3::{DdpgConfig, Td3, Td3Config, Td3Run};
    use trustrl_nn::bench::{alternate, gemm_job};
    if !(a.seconds.is_finite() && a.seconds > 0.0) || a.width == 0 || a.batch == 0 {
        return usage("--seconds (finite), --width and --batch must be positive");
    }
    let pendulum = trustrl_env::EnvMaker::builtin("Pendulum-v1".into())?;
    let (mut roof1, gemm_flops) = gemm_job(None, 256);
    let (mut roof2, _) = gemm_job(Some(trustrl_nn::Team::new(2)?), 256);
    // (name, threads, one gradient step, its FLOPs)
    type Step = Box<dyn FnMut() -> Result<f64, trustrl_learn::LearnError>>;
    let mut runs: Vec<(String, usize, Step, f64)> = Vec::new();
    for threads in [1, 2] {
        let cfg = SacConfig { hidden: vec![a.width; 2], batch_size: a.batch, threads, ..SacConfig::default() };
        let mut run = SacRun::new(Sac::new(cfg, 3, 1, 0)?, &pendulum, 1_000_000, 0)?;
        run.fill_random(2_000)?;
        let flops = run.train_steps(1)?;
        runs.push((
            format!("sac {0}x{0} batch {1}", a.width, a.batch),
            threads,
            Box::new(move || run.train_steps(1)),
            flops,
        ));
        for (name, cfg) in [
            ("td3", Td3Config { batch_size: a.batch, threads, ..Td3Config::default() }),
            ("ddpg", DdpgConfig { batch_size: a.batch, threads, ..DdpgConfig::default() }.to_td3()),
        ] {
            let mut run = Td3Run::new(Td3::new(cfg, 3, 1, 0)?, &pendulum, 1_000_000, 0)?;
            run.fill_random(2_000)?;
            let flops = run.train_steps(1)?;
            runs.push((
                format!("{name} 400x300 batch {}", a.batch),
                threads,
                Box::new(move || run.train_steps(1)),
                flops,
            ));
        }
    }
    let failed = std::cell::RefCell::new(None);
    let rates = {
        let mut jobs: Vec<Box<dyn FnMut() + '_>> = vec![Box::new(&mut roof1), Box::new(&mut roof2)];
        for (_, _, step, _) in runs.iter_mut() {
            let failed = &failed;
            jobs.push(Box::new(move || {
                if let Err(e) = step() {
                    *failed.borrow_mut() = Some(e);
                }
            }));
        }
        let slice = a.seconds / 5.0 / jobs.len() as f64;
        let mut refs: Vec<&mut dyn FnMut()> = jobs.iter_mut().map(|j| j as &mut dyn FnMut()).collect();
        alternate(&mut refs, 5, slice)
    };
    if let Some(e) = failed.into_inner() {
        return Err(e.into());
    }
    let (g1, g2) = (rates[0] * gemm_flops / 1e9, rates[1] * gemm_flops / 1e9);
    let rows: Vec<_> =
        runs.iter().zip(&rates[2..]).map(|((n, th, _, f), &ups)| (n.clone(), *th, ups, *f, ups * f / 1e9)).collect();
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(n, th, ups, f, g)| serde_json::json!({"name": n, "threads": th, "updates_per_s": ups, "flops_per_update": f, "gflops": g}))
            .collect();
        outln!("{}", serde_json::json!({"gemm_gflops_one_core": g1, "gemm_gflops_two_cores": g2, "runs": v}))?;
    } else {
        outln!("GEMM roofline (256³ f32): one core {g1:.1} GFLOP/s, two cores {g2:.1} GFLOP/s (medians of 5 alternating slices)")?;
        for (n, th, ups, f, g) in &rows {
            let (roof, cores) = if *th == 1 { (g1, "one core") } else { (g2, "two cores") };
            let one = rows.iter().find(|r| r.0 == *n && r.1 == 1).map_or(f64::NAN, |r| r.2);
            outln!(
                "{n:<26} threads {th}: {ups:>7.1} updates/s  {:>6.1} MFLOP/update  {g:>6.1} GFLOP/s ({:.0}% of {cores})  x{:.2}",
                f / 1e6,
                100.0 * g / roof,
                ups / one
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn bench_nn(a: NnArgs) -> anyhow::Result<ExitCode> {
    use trustrl_nn::bench::{alternate, gemm_job, update_job, Shape};
    use trustrl_nn::Activation::{Identity, Relu, Tanh};
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return usage("--seconds must be positive and finite");
    }
    // Each learner's update shape (SAC's, TD3's and DDPG's are in `bench offpolicy`).
    // (name, shape, sizes, activations, the second network's sizes, batch)
    type Row<'a> = (&'a str, Shape, &'a [usize], &'a [trustrl_nn::Activation], Option<&'a [usize]>, usize);
    let shapes: [Row; 5] = [
        ("mlp 4-64-64-2 tanh, batch 64", Shape::Single, &[4, 64, 64, 2], &[Tanh, Tanh, Identity], None, 64),
        ("mlp 4-256-256-1 relu, batch 256", Shape::Single, &[4, 256, 256, 1], &[Relu, Relu, Identity], None, 256),
        (
            "ppo/a2c 4-64-64-{2,1} tanh, batch 256",
            Shape::Pair,
            &[4, 64, 64, 2],
            &[Tanh, Tanh, Identity],
            Some(&[4, 64, 64, 1]),
            256,
        ),
        ("dqn 4-256-256-2 relu, batch 256", Shape::WithTarget, &[4, 256, 256, 2], &[Relu, Relu, Identity], None, 256),
        ("dqn 4-256-256-2 relu, batch 64", Shape::WithTarget, &[4, 256, 256, 2], &[Relu, Relu, Identity], None, 64),
    ];
    let team = trustrl_nn::Team::new(2)?;
    let (mut roof1, gemm_flops) = gemm_job(None, 256);
    let (mut roof2, _) = gemm_job(Some(team), 256);
    let mut jobs: Vec<(Box<dyn FnMut()>, f64)> =
        vec![(Box::new(&mut roof1), gemm_flops), (Box::new(&mut roof2), gemm_flops)];
    for &(_, shape, sizes, acts, second, batch) in &shapes {
        for threads in [1, 2] {
            let (job, flops) = update_job(shape, sizes, acts, second, batch, threads);
            jobs.push((Box::new(job), flops));
        }
    }
    let mut refs: Vec<&mut dyn FnMut()> = jobs.iter_mut().map(|(j, _)| j as &mut dyn FnMut()).collect();
    let rates = alternate(&mut refs, 5, a.seconds / 5.0);
    let gflops: Vec<f64> = rates.iter().zip(&jobs).map(|(r, (_, f))| r * f / 1e9).collect();
    let (g1, g2) = (gflops[0], gflops[1]);
    let rows: Vec<_> = shapes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            (s.0, s.5, rates[2 + 2 * i], rates[3 + 2 * i], gflops[2 + 2 * i], gflops[3 + 2 * i], jobs[2 + 2 * i].1)
        })
        .collect();
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|&(name, batch, u1, u2, f1, f2, flops)| {
                serde_json::json!({"name": name, "batch": batch, "flops_per_update": flops,
                    "updates_per_s_1_thread": u1, "updates_per_s_2_threads": u2, "speedup_2_threads": u2 / u1,
                    "gflops_1_thread": f1, "gflops_2_threads": f2,
                    "fraction_of_one_core_roofline": f1 / g1, "fraction_of_two_core_roofline": f2 / g2})
            })
            .collect();
        outln!(
            "{}",
            serde_json::json!({"gemm_256_gflops_one_core": g1, "gemm_256_gflops_two_cores": g2, "updates": v})
        )?;
    } else {
        outln!("GEMM roofline (256^3 sgemm): one core {g1:.1} GFLOP/s, two cores {g2:.1} GFLOP/s")?;
        outln!("(medians of 5 alternating slices; every update shape on 1 and 2 threads)")?;
        for (name, _, u1, u2, f1, f2, flops) in rows {
            outln!(
                "{name:<38} {:>6.2} MFLOP  1 thread {u1:>8.0}/s {f1:>6.1} GFLOP/s ({:>3.0}% of 1 core)  2 threads {u2:>8.0}/s {f2:>6.1} GFLOP/s ({:>3.0}% of 2 cores)  x{:.2}",
                flops / 1e6,
                100.0 * f1 / g1,
                100.0 * f2 / g2,
                u2 / u1
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Steps one environment with actions from its own seeded RNG, resetting when an episode ends.
fn single(env: &mut dyn DynEnv, steps: u64, seed: u64) -> anyhow::Result<u64> {
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    env.reset_into(Some(seed), &mut obs)?;
    let mut episodes = 0;
    for _ in 0..steps {
        let t = env.step_random_into(&mut obs)?;
        if t.terminated || t.truncated {
            env.reset_into(None, &mut obs)?;
            episodes += 1;
        }
    }
    std::hint::black_box(&obs);
    Ok(episodes)
}

fn bench_env(a: EnvArgs) -> anyhow::Result<ExitCode> {
    if a.envs == 0 || a.threads == 0 || a.steps == 0 || a.segment == 0 {
        return usage("--envs, --threads, --steps and --segment must be at least 1");
    }
    let autoreset = match a.autoreset {
        AutoresetArg::NextStep => Autoreset::NextStep,
        AutoresetArg::SameStep => Autoreset::SameStep,
    };
    let mut env = make(&a.id).map_err(env_arg_error)?;
    let (seconds, steps, threads) = if a.envs == 1 && a.threads == 1 {
        let t0 = Instant::now();
        single(env.as_mut(), a.steps, a.seed)?;
        (t0.elapsed().as_secs_f64(), a.steps, 1)
    } else {
        let config = VecConfig { autoreset, threads: a.threads };
        let mut venv = VecEnv::from_fn(a.envs, config, |_| make(&a.id)).map_err(env_arg_error)?;
        venv.reset(Some(a.seed))?;
        let batches = a.steps.div_ceil(a.envs as u64);
        let t0 = Instant::now();
        if a.segment == 1 {
            for _ in 0..batches {
                venv.step(VecActions::Random)?;
            }
        } else {
            let policy = RandomPolicy(venv.action_space().clone());
            let mut rollout = Rollout::default();
            let segments = batches.div_ceil(a.segment as u64);
            for _ in 0..segments {
                venv.rollout(a.segment, &policy, &mut rollout)?;
            }
        }
        std::hint::black_box(venv.obs());
        let batches = if a.segment == 1 { batches } else { batches.div_ceil(a.segment as u64) * a.segment as u64 };
        (t0.elapsed().as_secs_f64(), batches * a.envs as u64, venv.threads())
    };
    let steps_per_s = steps as f64 / seconds;
    if a.json {
        outln!(
            "{}",
            serde_json::json!({
                "env": a.id, "envs": a.envs, "threads": threads, "steps": steps,
                "segment": if a.envs == 1 && a.threads == 1 { 1 } else { a.segment },
                "seconds": seconds, "steps_per_s": steps_per_s,
                "autoreset": match autoreset { Autoreset::NextStep => "next-step", Autoreset::SameStep => "same-step" },
            })
        )?;
    } else {
        outln!(
            "{}: {} env(s), {} thread(s): {} steps in {:.3} s = {:.2} M steps/s",
            a.id,
            a.envs,
            threads,
            steps,
            seconds,
            steps_per_s / 1e6
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
