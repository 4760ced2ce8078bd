//! Spaces: the sets that observations and actions live in (Gymnasium's `spaces`).
//!
//! Three kinds, as [`Space`]: [`Discrete`] (`{0, …, n-1}`), [`BoxSpace`] (a box of `f32`, possibly
//! unbounded per dimension) and [`MultiDiscrete`]. Each can sample with an explicitly passed RNG,
//! check membership and describe itself in Gymnasium's notation.

use crate::EnvRng;
use rand::Rng;
use std::fmt;

/// `{0, 1, …, n-1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Discrete {
    /// Number of elements.
    pub n: usize,
}

impl Discrete {
    pub fn new(n: usize) -> Self {
        Discrete { n }
    }
    /// A uniformly random element.
    pub fn sample(&self, rng: &mut EnvRng) -> usize {
        rng.random_range(0..self.n)
    }
    pub fn contains(&self, x: usize) -> bool {
        x < self.n
    }
}

/// A box of `f32` values: `low[i] <= x[i] <= high[i]`, bounds may be infinite.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Shape of one element; `low`/`high` hold the flattened (row-major) bounds.
    pub shape: Vec<usize>,
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// A 1-D box from per-dimension bounds.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "low and high must have the same length");
        BoxSpace { shape: vec![low.len()], low, high }
    }
    /// A 1-D box of `dim` dimensions with the same bounds in each.
    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        Self::new(vec![low; dim], vec![high; dim])
    }
    /// Number of scalars in one element.
    pub fn dim(&self) -> usize {
        self.low.len()
    }
    /// Whether every dimension has finite bounds.
    pub fn is_bounded(&self) -> bool {
        self.low.iter().chain(&self.high).all(|v| v.is_finite())
    }
    /// Samples as Gymnasium does: uniform where bounded on both sides, shifted exponential where bounded
    /// on one side, standard normal where unbounded.
    pub fn sample_into(&self, rng: &mut EnvRng, out: &mut [f32]) {
        for ((o, &lo), &hi) in out.iter_mut().zip(&self.low).zip(&self.high) {
            *o = match (lo.is_finite(), hi.is_finite()) {
                (true, true) => {
                    let u: f32 = rng.random();
                    (lo + u * (hi - lo)).min(hi)
                }
                (true, false) => lo + exponential(rng),
                (false, true) => hi - exponential(rng),
                (false, false) => normal(rng),
            };
        }
    }
    /// A freshly allocated sample.
    pub fn sample(&self, rng: &mut EnvRng) -> Vec<f32> {
        let mut v = vec![0.0; self.dim()];
        self.sample_into(rng, &mut v);
        v
    }
    /// Membership: right length, no NaN, within bounds.
    pub fn contains<T: Copy + Into<f64>>(&self, x: &[T]) -> bool {
        x.len() == self.dim()
            && x.iter().zip(&self.low).zip(&self.high).all(|((&v, &lo), &hi)| {
                let v: f64 = v.into();
                !v.is_nan() && v >= lo as f64 && v <= hi as f64
            })
    }
    /// Clips `x` into the box in place.
    pub fn clip(&self, x: &mut [f32]) {
        for ((v, &lo), &hi) in x.iter_mut().zip(&self.low).zip(&self.high) {
            *v = v.clamp(lo, hi);
        }
    }
}

fn exponential(rng: &mut EnvRng) -> f32 {
    let u: f64 = rng.random();
    (-(1.0 - u).ln()) as f32
}

fn normal(rng: &mut EnvRng) -> f32 {
    normal_f64(rng) as f32
}

/// A standard normal draw (Box–Muller; one of the pair is enough here), shared by box sampling and
/// environments with Gaussian noise.
pub(crate) fn normal_f64(rng: &mut EnvRng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Several independent discrete sets: element `i` lies in `{0, …, nvec[i]-1}`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MultiDiscrete {
    pub nvec: Vec<usize>,
}

impl MultiDiscrete {
    pub fn new(nvec: Vec<usize>) -> Self {
        MultiDiscrete { nvec }
    }
    pub fn sample_into(&self, rng: &mut EnvRng, out: &mut [usize]) {
        for (o, &n) in out.iter_mut().zip(&self.nvec) {
            *o = rng.random_range(0..n);
        }
    }
    pub fn contains(&self, x: &[usize]) -> bool {
        x.len() == self.nvec.len() && x.iter().zip(&self.nvec).all(|(v, n)| v < n)
    }
}

/// Any of the spaces, as environments describe theirs.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    Discrete(Discrete),
    Box(BoxSpace),
    MultiDiscrete(MultiDiscrete),
}

impl Space {
    /// Number of `f32` slots an element takes in a flat buffer (a discrete element takes one).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete(_) => 1,
            Space::Box(b) => b.dim(),
            Space::MultiDiscrete(m) => m.nvec.len(),
        }
    }
    pub fn as_discrete(&self) -> Option<&Discrete> {
        match self {
            Space::Discrete(d) => Some(d),
            _ => None,
        }
    }
    pub fn as_box(&self) -> Option<&BoxSpace> {
        match self {
            Space::Box(b) => Some(b),
            _ => None,
        }
    }
    /// Whether a flat `f32` encoding (as vector environments store observations) lies in the space.
    pub fn contains_flat(&self, x: &[f32]) -> bool {
        let is_index = |v: f32, n: usize| v >= 0.0 && v.fract() == 0.0 && (v as usize) < n;
        match self {
            Space::Discrete(d) => x.len() == 1 && is_index(x[0], d.n),
            Space::Box(b) => b.contains(x),
            Space::MultiDiscrete(m) => x.len() == m.nvec.len() && x.iter().zip(&m.nvec).all(|(&v, &n)| is_index(v, n)),
        }
    }
}

fn fmt_bound(v: f32) -> String {
    if v == f32::INFINITY {
        "inf".into()
    } else if v == f32::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{v}")
    }
}

impl fmt::Display for Space {
    /// Gymnasium's notation, e.g. `Discrete(2)` or `Box([-2], [2], (1,), float32)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Space::Discrete(d) => write!(f, "Discrete({})", d.n),
            Space::MultiDiscrete(m) => write!(f, "MultiDiscrete({:?})", m.nvec),
            Space::Box(b) => {
                let list = |v: &[f32]| v.iter().map(|&x| fmt_bound(x)).collect::<Vec<_>>().join(", ");
                let shape = b.shape.iter().map(|s| format!("{s},")).collect::<String>();
                write!(f, "Box([{}], [{}], ({}), float32)", list(&b.low), list(&b.high), shape)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn samples_lie_in_their_spaces() {
        let mut rng = EnvRng::seed_from_u64(3);
        let d = Discrete::new(3);
        let b = BoxSpace::new(
            vec![-1.0, 0.0, f32::NEG_INFINITY, f32::NEG_INFINITY],
            vec![1.0, f32::INFINITY, 5.0, f32::INFINITY],
        );
        let m = MultiDiscrete::new(vec![2, 5]);
        let mut seen = [false; 3];
        let mut x = vec![0.0; 4];
        let mut y = [0usize; 2];
        for _ in 0..1000 {
            let a = d.sample(&mut rng);
            assert!(d.contains(a));
            seen[a] = true;
            b.sample_into(&mut rng, &mut x);
            assert!(b.contains(&x), "{x:?}");
            m.sample_into(&mut rng, &mut y);
            assert!(m.contains(&y));
        }
        assert!(seen.iter().all(|&s| s), "every discrete value is sampled");
        assert!(!b.contains(&[0.0f64, 0.0, 0.0]), "wrong length");
        assert!(!b.contains(&[2.0f64, 0.0, 0.0, 0.0]), "out of bounds");
        assert!(!b.contains(&[f64::NAN, 0.0, 0.0, 0.0]), "NaN");
        assert!(!d.contains(3));
        assert!(!m.contains(&[2, 0]));
    }

    #[test]
    fn describes_itself_like_gymnasium() {
        assert_eq!(Space::Discrete(Discrete::new(2)).to_string(), "Discrete(2)");
        let b = Space::Box(BoxSpace::uniform(1, -2.0, 2.0));
        assert_eq!(b.to_string(), "Box([-2], [2], (1,), float32)");
        let u = Space::Box(BoxSpace::new(vec![f32::NEG_INFINITY], vec![f32::INFINITY]));
        assert_eq!(u.to_string(), "Box([-inf], [inf], (1,), float32)");
    }

    #[test]
    fn flat_membership_of_discrete_encodings() {
        let d = Space::Discrete(Discrete::new(4));
        assert!(d.contains_flat(&[3.0]));
        assert!(!d.contains_flat(&[4.0]));
        assert!(!d.contains_flat(&[1.5]));
        assert!(!d.contains_flat(&[-1.0]));
    }
}
