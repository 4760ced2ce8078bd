//! Weight initialization with an explicitly passed RNG.

use crate::{Float, Mlp};
use rand::Rng;

/// A standard normal draw (Box–Muller).
pub fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Fills a `rows × cols` row-major matrix with a (semi-)orthogonal matrix times `gain`, as
/// `torch.nn.init.orthogonal_` (QR of a Gaussian matrix, signs fixed by R's diagonal).
pub fn orthogonal<T: Float, R: Rng + ?Sized>(out: &mut [T], rows: usize, cols: usize, gain: f64, rng: &mut R) {
    // Orthonormalize the rows of the taller of (rows × cols) and its transpose by modified
    // Gram–Schmidt, which equals QR up to the sign convention below.
    let (n, m) = if rows >= cols { (cols, rows) } else { (rows, cols) };
    // `q` holds n vectors of length m (the columns of the tall matrix).
    let mut q: Vec<f64> = (0..n * m).map(|_| normal(rng)).collect();
    for j in 0..n {
        for p in 0..j {
            let dot: f64 = (0..m).map(|r| q[j * m + r] * q[p * m + r]).sum();
            for r in 0..m {
                q[j * m + r] -= dot * q[p * m + r];
            }
        }
        let norm = (0..m).map(|r| q[j * m + r].powi(2)).sum::<f64>().sqrt().max(1e-12);
        for r in 0..m {
            q[j * m + r] /= norm;
        }
    }
    for r in 0..rows {
        for c in 0..cols {
            let v = if rows >= cols { q[c * m + r] } else { q[r * m + c] };
            out[r * cols + c] = T::from_f64(gain * v);
        }
    }
}

impl<T: Float> Mlp<T> {
    /// CleanRL's PPO initialization: orthogonal weights with one gain per layer, zero biases.
    pub fn init_orthogonal<R: Rng + ?Sized>(&mut self, gains: &[f64], rng: &mut R) {
        let layers = self.layers().to_vec();
        for (l, layer) in layers.iter().enumerate() {
            let gain = gains.get(l).copied().unwrap_or(std::f64::consts::SQRT_2);
            let (i, o) = (layer.inputs, layer.outputs);
            orthogonal(&mut self.params[layer.weight..layer.weight + i * o], o, i, gain, rng);
            self.params[layer.bias..layer.bias + o].fill(T::ZERO);
        }
    }

    /// PyTorch's default `nn.Linear` initialization: weights and biases uniform in ±1/√inputs.
    pub fn init_default<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        let layers = self.layers().to_vec();
        for layer in &layers {
            let bound = 1.0 / (layer.inputs as f64).sqrt();
            let n = layer.inputs * layer.outputs + layer.outputs;
            for p in &mut self.params[layer.weight..layer.weight + n] {
                *p = T::from_f64(rng.random_range(-bound..bound));
            }
        }
    }
}
