//! Action distributions with closed-form gradients: [`Categorical`] (discrete), [`DiagGaussian`]
//! (continuous PPO: mean from the network, state-independent log-std) and [`SquashedGaussian`]
//! (SAC: mean and log-std from the network, reparameterized sample squashed by tanh, with the
//! log-probability correction of Haarnoja et al. 2018, appendix C).

use rand::Rng;
use trustrl_nn::Float;

const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// A categorical distribution over `logits.len()` actions.
pub struct Categorical;

impl Categorical {
    /// `log p` into `out` (log-softmax, stable).
    pub fn log_probs(logits: &[f32], out: &mut [f32]) {
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = max + logits.iter().map(|&l| (l - max).exp()).sum::<f32>().ln();
        out.iter_mut().zip(logits).for_each(|(o, &l)| *o = l - lse);
    }
    /// Entropy `-Σ p log p` from log-probabilities.
    pub fn entropy(logp: &[f32]) -> f32 {
        -logp.iter().map(|&l| l.exp() * l).sum::<f32>()
    }
    /// Samples an index from log-probabilities with the passed RNG.
    pub fn sample<R: Rng + ?Sized>(logp: &[f32], rng: &mut R) -> usize {
        let u: f32 = rng.random();
        let mut cum = 0.0;
        for (i, &l) in logp.iter().enumerate() {
            cum += l.exp();
            if u < cum {
                return i;
            }
        }
        logp.len() - 1
    }
    /// The most probable action (ties: the first).
    pub fn mode(logits: &[f32]) -> usize {
        let mut best = 0;
        for (i, &l) in logits.iter().enumerate() {
            if l > logits[best] {
                best = i;
            }
        }
        best
    }
    /// Adds `coef_logp · ∂log p(a)/∂logits + coef_ent · ∂H/∂logits` into `grad`:
    /// `∂log p(a)/∂z_j = 1[j = a] − p_j` and `∂H/∂z_j = −p_j (log p_j + H)`.
    pub fn backward(logp: &[f32], action: usize, coef_logp: f32, coef_ent: f32, grad: &mut [f32]) {
        let h = Self::entropy(logp);
        for (j, (g, &l)) in grad.iter_mut().zip(logp).enumerate() {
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
