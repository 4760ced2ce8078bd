//! Action distributions with closed-form gradients.

use rand::Rng;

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
}
