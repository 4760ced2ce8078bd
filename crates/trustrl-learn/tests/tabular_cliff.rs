//! Sutton & Barto, Example 6.6: on the cliff with ε = 0.1, SARSA learns the safe path (online
//! return near −25) and Q-learning the optimal cliff-edge path while falling off now and then
//! (online return near −50).

use trustrl_learn::tabular::{train, TabularConfig, TdTarget};

fn online_return(target: TdTarget, seed: u64) -> (f64, f64) {
    let mut rets = Vec::new();
    let env = trustrl_env::EnvMaker::builtin("CliffWalking-v1".into()).unwrap();
    let table = train(target, &TabularConfig::default(), &env, 20_000, seed, |e| rets.push(e.ret)).unwrap();
    let tail = &rets[rets.len() - 100..];
    // Greedy path length from the start state (36): its return.
    let (mut s, mut greedy_ret) = (36usize, 0.0);
    for _ in 0..100 {
        let a = table.greedy(s);
        let (r, c) = (s / 12, s % 12);
        let (nr, nc) = match a {
            0 => (r.saturating_sub(1), c),
            1 => (r, (c + 1).min(11)),
            2 => ((r + 1).min(3), c),
            _ => (r, c.saturating_sub(1)),
        };
        greedy_ret -= 1.0;
        s = nr * 12 + nc;
        if s == 47 {
            break;
        }
    }
    (tail.iter().sum::<f64>() / 100.0, greedy_ret)
}

#[test]
fn sarsa_walks_safe_and_q_learning_walks_the_edge() {
    let seeds = 0..8u64;
    let n = seeds.clone().count() as f64;
    let (mut sarsa, mut q) = (0.0, 0.0);
    for s in seeds {
        let (so, sg) = online_return(TdTarget::Sarsa, s);
        let (qo, qg) = online_return(TdTarget::QLearning, s);
        sarsa += so / n;
        q += qo / n;
        assert_eq!(qg, -13.0, "seed {s}: Q-learning's greedy path is the 13-step cliff edge");
        assert!(sg <= -15.0, "seed {s}: SARSA's greedy path keeps away from the edge ({sg})");
    }
    assert!((-35.0..=-15.0).contains(&sarsa), "SARSA online return {sarsa}");
    assert!((-70.0..=-30.0).contains(&q), "Q-learning online return {q}");
    assert!(sarsa > q + 10.0, "SARSA {sarsa} vs Q-learning {q}");
}

#[test]
fn expected_sarsa_learns_too() {
    let (online, greedy) = online_return(TdTarget::ExpectedSarsa, 0);
    assert!(online > -40.0 && greedy >= -17.0, "{online} {greedy}");
}
