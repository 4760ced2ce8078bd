//! Action distributions with closed-form gradients: [`Categorical`] (discrete, optionally under an
//! action mask), [`DiagGaussian`]
//! (continuous PPO: mean from the network, state-independent log-std) and [`SquashedGaussian`]
//! (SAC: mean and log-std from the network, reparameterized sample squashed by tanh, with the
//! log-probability correction of Haarnoja et al. 2018, appendix C).

use rand::Rng;
use trustrl_nn::Float;

const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// A categorical distribution over `logits.len()` actions, optionally masked.
///
/// Masking follows SB3-contrib's `MaskableCategorical` (Huang & Ontañón 2022, "A Closer Look at
/// Invalid Action Masking in Policy Gradient Algorithms"): the logits of disallowed actions are
/// replaced by −∞, so their probability is exactly 0, they are never sampled, and the
/// log-probabilities, entropy and gradients are those of the softmax over the allowed actions alone
/// (a disallowed logit gets gradient 0). SB3-contrib uses −1e8 instead of −∞; −∞ makes the zero
/// exact, and [`Categorical::entropy`] and [`Categorical::backward`] skip those entries rather than
/// form `0 · −∞`. A mask is a bit set (bit `a`: action `a` allowed), [`ALL_ACTIONS`] where none is
/// given; see [`effective_mask`] for the bits it ignores.
pub struct Categorical;

/// The mask that allows every action.
pub const ALL_ACTIONS: u64 = u64::MAX;

/// `mask` over `n` actions as the masked functions read it: bits at or beyond `n` are dropped, and
/// a mask that allows none of the `n` actions is ignored ([`ALL_ACTIONS`]), as the shields' pruning
/// leaves such a state unpruned: there would be nothing to choose. Actions 64 and above cannot be
/// named by a `u64` and are always allowed.
pub fn effective_mask(mask: u64, n: usize) -> u64 {
    let own = if n >= 64 { ALL_ACTIONS } else { (1u64 << n) - 1 };
    match mask & own {
        0 => ALL_ACTIONS,
        m if m == own => ALL_ACTIONS,
        m => m,
    }
}

/// Whether action `a` is allowed by an [`effective_mask`].
#[inline]
pub fn allows(mask: u64, a: usize) -> bool {
    a >= 64 || mask >> a & 1 == 1
}

impl Categorical {
    /// `log p` into `out` (log-softmax, stable).
    pub fn log_probs(logits: &[f32], out: &mut [f32]) {
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = max + logits.iter().map(|&l| (l - max).exp()).sum::<f32>().ln();
        out.iter_mut().zip(logits).for_each(|(o, &l)| *o = l - lse);
    }
    /// `log p` into `out` under `mask`: the log-softmax over the allowed actions, −∞ for the others.
    /// Where the mask allows every action this is [`Categorical::log_probs`], bit for bit.
    pub fn masked_log_probs(logits: &[f32], mask: u64, out: &mut [f32]) {
        let mask = effective_mask(mask, logits.len());
        if mask == ALL_ACTIONS {
            return Self::log_probs(logits, out);
        }
        let allowed = || logits.iter().enumerate().filter(|&(j, _)| allows(mask, j)).map(|(_, &l)| l);
        let max = allowed().fold(f32::NEG_INFINITY, f32::max);
        let lse = max + allowed().map(|l| (l - max).exp()).sum::<f32>().ln();
        for (j, (o, &l)) in out.iter_mut().zip(logits).enumerate() {
            *o = if allows(mask, j) { l - lse } else { f32::NEG_INFINITY };
        }
    }
    /// Entropy `-Σ p log p` from log-probabilities (masked entries, `log p = −∞`, add nothing).
    pub fn entropy(logp: &[f32]) -> f32 {
        -logp.iter().filter(|&&l| l != f32::NEG_INFINITY).map(|&l| l.exp() * l).sum::<f32>()
    }
    /// Samples an index from log-probabilities with the passed RNG; an action of probability 0 (a
    /// masked one) is never drawn.
    pub fn sample<R: Rng + ?Sized>(logp: &[f32], rng: &mut R) -> usize {
        let u: f32 = rng.random();
        let mut cum = 0.0;
        for (i, &l) in logp.iter().enumerate() {
            cum += l.exp();
            if u < cum {
                return i;
            }
        }
        // Rounding left the sum below u: the last action that has any probability.
        logp.iter().rposition(|&l| l != f32::NEG_INFINITY).unwrap_or(logp.len().saturating_sub(1))
    }
    /// The most probable action (ties: the first).
    pub fn mode(logits: &[f32]) -> usize {
        Self::masked_mode(logits, ALL_ACTIONS)
    }
    /// The allowed action of the largest logit (ties: the first): the masked argmax of a greedy
    /// actor, of DQN's acting and of its targets.
    pub fn masked_mode(logits: &[f32], mask: u64) -> usize {
        let mask = effective_mask(mask, logits.len());
        let mut best = (0..logits.len()).find(|&j| allows(mask, j)).unwrap_or(0);
        for (i, &l) in logits.iter().enumerate().skip(best + 1) {
            if l > logits[best] && allows(mask, i) {
                best = i;
            }
        }
        best
    }
    /// The largest allowed value (`max_a Q(s', a)` over the allowed actions).
    pub fn masked_max(values: &[f32], mask: u64) -> f32 {
        let mask = effective_mask(mask, values.len());
        values.iter().enumerate().filter(|&(j, _)| allows(mask, j)).fold(f32::NEG_INFINITY, |m, (_, &v)| m.max(v))
    }
    /// The `k`-th allowed action (`k` below [`Categorical::allowed_count`]): a uniform draw of `k`
    /// is a uniform draw among the allowed actions (ε-greedy exploration under a mask).
    pub fn nth_allowed(n: usize, mask: u64, k: usize) -> usize {
        let mask = effective_mask(mask, n);
        if mask == ALL_ACTIONS {
            return k;
        }
        (0..n).filter(|&j| allows(mask, j)).nth(k).unwrap_or(k)
    }
    /// How many of `n` actions `mask` allows.
    pub fn allowed_count(n: usize, mask: u64) -> usize {
        let mask = effective_mask(mask, n);
        if mask == ALL_ACTIONS {
            return n;
        }
        (0..n).filter(|&j| allows(mask, j)).count()
    }
    /// Adds `coef_logp · ∂log p(a)/∂logits + coef_ent · ∂H/∂logits` into `grad`:
    /// `∂log p(a)/∂z_j = 1[j = a] − p_j` and `∂H/∂z_j = −p_j (log p_j + H)` for the allowed `j`; a
    /// masked logit (`log p_j = −∞`) enters neither and gets nothing.
    pub fn backward(logp: &[f32], action: usize, coef_logp: f32, coef_ent: f32, grad: &mut [f32]) {
        let h = Self::entropy(logp);
        for (j, (g, &l)) in grad.iter_mut().zip(logp).enumerate() {
            if l == f32::NEG_INFINITY {
                continue;
            }
            let p = l.exp();
            let dlogp = if j == action { 1.0 - p } else { -p };
            *g += coef_logp * dlogp + coef_ent * (-p * (l + h));
        }
    }
}

/// A diagonal Gaussian `N(mean, exp(log_std)²)`.
pub struct DiagGaussian;

impl DiagGaussian {
    /// `log p(a)`.
    pub fn log_prob<T: Float>(mean: &[T], log_std: &[T], a: &[T]) -> T {
        let mut lp = T::ZERO;
        for ((&m, &s), &x) in mean.iter().zip(log_std).zip(a) {
            let z = (x - m) / s.exp();
            lp -= T::from_f64(0.5) * z * z + s + T::from_f64(HALF_LN_2PI);
        }
        lp
    }
    /// Entropy `Σ (log σ + ½ ln 2πe)`.
    pub fn entropy<T: Float>(log_std: &[T]) -> T {
        log_std.iter().fold(T::ZERO, |h, &s| h + s + T::from_f64(HALF_LN_2PI + 0.5))
    }
    /// A sample `mean + σ·ε` into `out`.
    pub fn sample<R: Rng + ?Sized>(mean: &[f32], log_std: &[f32], rng: &mut R, out: &mut [f32]) {
        for ((o, &m), &s) in out.iter_mut().zip(mean).zip(log_std) {
            *o = m + s.exp() * trustrl_nn::normal(rng) as f32;
        }
    }
    /// Adds `coef_logp · ∂log p(a)` into `d_mean` and `d_log_std`, and `coef_ent · ∂H` into
    /// `d_log_std`: `∂log p/∂μ = (a − μ)/σ²`, `∂log p/∂log σ = ((a − μ)/σ)² − 1`, `∂H/∂log σ = 1`.
    pub fn backward<T: Float>(
        mean: &[T],
        log_std: &[T],
        a: &[T],
        coef_logp: T,
        coef_ent: T,
        d_mean: &mut [T],
        d_log_std: &mut [T],
    ) {
        for i in 0..mean.len() {
            let sigma = log_std[i].exp();
            let z = (a[i] - mean[i]) / sigma;
            d_mean[i] += coef_logp * z / sigma;
            d_log_std[i] += coef_logp * (z * z - T::ONE) + coef_ent;
        }
    }
}

/// The squashed Gaussian of SAC: `u = μ + σ·ε`, `a = tanh(u)`, with
/// `log π(a) = Σ log N(u; μ, σ) − log(1 − tanh(u)² + 1e-6)` (Stable-Baselines3's form). The log-std
/// is clamped to [[`SquashedGaussian::LOG_STD_MIN`], [`SquashedGaussian::LOG_STD_MAX`]] (no gradient
/// where clamped).
pub struct SquashedGaussian;

/// One reparameterized sample of a [`SquashedGaussian`], kept for the backward pass.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SquashedSample<T> {
    /// The action in (−1, 1).
    pub action: Vec<T>,
    pub log_prob: T,
    /// The noise ε and the clamped log-std of the draw.
    pub eps: Vec<T>,
    pub log_std: Vec<T>,
    /// Whether each raw log-std was inside the clamp.
    pub unclamped: Vec<bool>,
}

impl<T: Copy + Default> SquashedSample<T> {
    /// An empty sample for `dim` actions (scratch memory to draw into).
    pub fn zeros(dim: usize) -> Self {
        SquashedSample {
            action: vec![T::default(); dim],
            log_prob: T::default(),
            eps: vec![T::default(); dim],
            log_std: vec![T::default(); dim],
            unclamped: vec![true; dim],
        }
    }
}

impl SquashedGaussian {
    pub const LOG_STD_MIN: f64 = -20.0;
    pub const LOG_STD_MAX: f64 = 2.0;
    const EPS: f64 = 1e-6;

    /// The action and log-probability for mean `mean`, raw log-std `raw_log_std` and noise `eps`
    /// (draw `eps` from N(0, I); all zeros gives the deterministic action `tanh(μ)`), into `out`.
    pub fn forward<T: Float>(mean: &[T], raw_log_std: &[T], eps: &[T], out: &mut SquashedSample<T>) {
        let n = mean.len();
        out.action.resize(n, T::ZERO);
        out.eps.clear();
        out.eps.extend_from_slice(eps);
        out.log_std.resize(n, T::ZERO);
        out.unclamped.resize(n, true);
        let mut lp = T::ZERO;
        for i in 0..n {
            let (lo, hi) = (T::from_f64(Self::LOG_STD_MIN), T::from_f64(Self::LOG_STD_MAX));
            let s = raw_log_std[i];
            let sc = if s < lo {
                lo
            } else if s > hi {
                hi
            } else {
                s
            };
            out.unclamped[i] = s >= lo && s <= hi;
            out.log_std[i] = sc;
            let u = mean[i] + sc.exp() * eps[i];
            let a = u.tanh();
            out.action[i] = a;
            lp -= T::from_f64(0.5) * eps[i] * eps[i] + sc + T::from_f64(HALF_LN_2PI);
            lp -= (T::ONE - a * a + T::from_f64(Self::EPS)).ln();
        }
        out.log_prob = lp;
    }

    /// Gradients of `coef_logp · log π + Σ_i d_action_i · a_i` with respect to the mean and the raw
    /// log-std (reparameterized: ε fixed), added into `d_mean` and `d_log_std`. SAC's actor loss
    /// `α log π − Q(s, a)` is `coef_logp = α`, `d_action = −∂Q/∂a`.
    pub fn backward<T: Float>(
        sample: &SquashedSample<T>,
        coef_logp: T,
        d_action: &[T],
        d_mean: &mut [T],
        d_log_std: &mut [T],
    ) {
        for i in 0..sample.action.len() {
            let a = sample.action[i];
            let one_m = T::ONE - a * a;
            // ∂/∂u of −log(1 − tanh(u)² + ε) and of Σ d_a·tanh(u).
            let d_u = coef_logp * T::from_f64(2.0) * a * one_m / (one_m + T::from_f64(Self::EPS)) + d_action[i] * one_m;
            let sigma = sample.log_std[i].exp();
            d_mean[i] += d_u;
            if sample.unclamped[i] {
                // u = μ + e^s ε: ∂u/∂s = σ ε; the Gaussian term gives −1 per dimension.
                d_log_std[i] += d_u * sigma * sample.eps[i] - coef_logp;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn gradients_match_finite_differences() {
        let z = [0.3f32, -1.2, 0.8];
        let f = |z: &[f32], a: usize, ce: f32| {
            let mut lp = [0.0; 3];
            Categorical::log_probs(z, &mut lp);
            (lp[a] + ce * Categorical::entropy(&lp)) as f64
        };
        for a in 0..3 {
            let mut lp = [0.0; 3];
            Categorical::log_probs(&z, &mut lp);
            let mut g = [0.0; 3];
            Categorical::backward(&lp, a, 1.0, 0.5, &mut g);
            for j in 0..3 {
                let (mut zp, mut zm) = (z, z);
                zp[j] += 1e-3;
                zm[j] -= 1e-3;
                let fd = (f(&zp, a, 0.5) - f(&zm, a, 0.5)) / 2e-3;
                assert!((fd - g[j] as f64).abs() < 2e-3, "a {a} j {j}: {fd} vs {}", g[j]);
            }
        }
        let mut lp = [0.0; 3];
        Categorical::log_probs(&z, &mut lp);
        assert!((lp.iter().map(|l| l.exp()).sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(Categorical::mode(&z), 2);
    }

    #[test]
    fn masked_gradients_match_finite_differences_and_masked_logits_get_none() {
        let z = [0.3f32, -1.2, 0.8, 2.5, -0.4];
        // Actions 1 and 3 disallowed (3 has the largest logit: it would dominate unmasked).
        let mask = 0b10101;
        let f = |z: &[f32], a: usize, ce: f32| {
            let mut lp = [0.0; 5];
            Categorical::masked_log_probs(z, mask, &mut lp);
            (lp[a] + ce * Categorical::entropy(&lp)) as f64
        };
        let mut lp = [0.0; 5];
        Categorical::masked_log_probs(&z, mask, &mut lp);
        assert_eq!((lp[1], lp[3]), (f32::NEG_INFINITY, f32::NEG_INFINITY));
        let allowed: f32 = [0usize, 2, 4].iter().map(|&j| lp[j].exp()).sum();
        assert!((allowed - 1.0).abs() < 1e-6, "the allowed actions carry all the probability");
        // The entropy is that of the softmax over the three allowed logits alone.
        let mut sub = [0.0; 3];
        Categorical::log_probs(&[z[0], z[2], z[4]], &mut sub);
        assert!((Categorical::entropy(&lp) - Categorical::entropy(&sub)).abs() < 1e-6);
        for a in [0, 2, 4] {
            let mut g = [0.0; 5];
            Categorical::backward(&lp, a, 1.0, 0.5, &mut g);
            assert!(g.iter().all(|v| v.is_finite()), "{g:?}");
            for j in 0..5 {
                let (mut zp, mut zm) = (z, z);
                zp[j] += 1e-3;
                zm[j] -= 1e-3;
                let fd = (f(&zp, a, 0.5) - f(&zm, a, 0.5)) / 2e-3;
                assert!((fd - g[j] as f64).abs() < 2e-3, "a {a} j {j}: {fd} vs {}", g[j]);
            }
            assert_eq!((g[1], g[3]), (0.0, 0.0), "masked logits get no gradient");
        }
        assert_eq!(Categorical::masked_mode(&z, mask), 2);
        assert_eq!(Categorical::mode(&z), 3);
        assert_eq!(Categorical::masked_max(&z, mask), 0.8);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        for _ in 0..2000 {
            let a = Categorical::sample(&lp, &mut rng);
            assert!(a != 1 && a != 3, "sampled masked action {a}");
        }
        // A full mask, or one allowing nothing, is no mask: bit-identical log-probabilities.
        let mut full = [0.0; 5];
        Categorical::log_probs(&z, &mut full);
        for m in [ALL_ACTIONS, 0b11111, 0, 1 << 40] {
            Categorical::masked_log_probs(&z, m, &mut lp);
            assert_eq!(lp, full, "mask {m:b}");
        }
        assert_eq!((Categorical::allowed_count(5, mask), Categorical::nth_allowed(5, mask, 2)), (3, 4));
    }

    #[test]
    fn gaussian_gradients_match_finite_differences_in_f64() {
        let (mean, log_std, a) = ([0.3f64, -0.7], [-0.2f64, 0.4], [0.9f64, -1.5]);
        let f = |m: &[f64], s: &[f64]| 1.3 * DiagGaussian::log_prob(m, s, &a) + 0.2 * DiagGaussian::entropy(s);
        let (mut dm, mut ds) = ([0.0; 2], [0.0; 2]);
        DiagGaussian::backward(&mean, &log_std, &a, 1.3, 0.2, &mut dm, &mut ds);
        let h = 1e-6;
        for i in 0..2 {
            let (mut mp, mut mm) = (mean, mean);
            mp[i] += h;
            mm[i] -= h;
            let fd = (f(&mp, &log_std) - f(&mm, &log_std)) / (2.0 * h);
            assert!((fd - dm[i]).abs() < 1e-8, "mean {i}: {fd} vs {}", dm[i]);
            let (mut sp, mut sm) = (log_std, log_std);
            sp[i] += h;
            sm[i] -= h;
            let fd = (f(&mean, &sp) - f(&mean, &sm)) / (2.0 * h);
            assert!((fd - ds[i]).abs() < 1e-8, "log_std {i}: {fd} vs {}", ds[i]);
        }
        // Against the closed-form density at one point.
        let lp = DiagGaussian::log_prob(&[0.0f64], &[0.0], &[1.0]);
        assert!((lp - (-0.5 - HALF_LN_2PI)).abs() < 1e-15);
    }

    #[test]
    fn squashed_gaussian_gradients_match_finite_differences_in_f64() {
        let (mean, eps, d_action) = ([0.4f64, -1.1, 0.05], [0.7f64, -0.3, 1.9], [-0.8f64, 0.25, 1.5]);
        // The third raw log-std is below the clamp: no gradient flows to it.
        let raw = [-0.5f64, 0.3, -25.0];
        let loss = |m: &[f64], s: &[f64]| {
            let mut out = SquashedSample::default();
            SquashedGaussian::forward(m, s, &eps, &mut out);
            0.7 * out.log_prob + out.action.iter().zip(&d_action).map(|(a, d)| a * d).sum::<f64>()
        };
        let mut smp = SquashedSample::default();
        SquashedGaussian::forward(&mean, &raw, &eps, &mut smp);
        let (mut dm, mut ds) = ([0.0; 3], [0.0; 3]);
        SquashedGaussian::backward(&smp, 0.7, &d_action, &mut dm, &mut ds);
        let h = 1e-6;
        for i in 0..3 {
            let (mut p, mut m) = (mean, mean);
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&p, &raw) - loss(&m, &raw)) / (2.0 * h);
            assert!((fd - dm[i]).abs() < 1e-6 * (1.0 + fd.abs()), "mean {i}: {fd} vs {}", dm[i]);
            let (mut p, mut m) = (raw, raw);
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&mean, &p) - loss(&mean, &m)) / (2.0 * h);
            assert!((fd - ds[i]).abs() < 1e-6 * (1.0 + fd.abs()), "log_std {i}: {fd} vs {}", ds[i]);
        }
        assert_eq!(ds[2], 0.0);
        // ε = 0 gives the deterministic action tanh(μ).
        SquashedGaussian::forward(&mean, &raw, &[0.0; 3], &mut smp);
        assert_eq!(smp.action[0], 0.4f64.tanh());
    }
}
