//! The scalar types the engine runs on: `f32` for training, `f64` for gradient checks.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A floating-point scalar the engine computes in.
pub trait Float:
    Copy
    + Debug
    + Default
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn tanh(self) -> Self;
    /// tanh as the activation computes it: `f32` uses a branch-free rational approximation that
    /// vectorizes (Eigen's, within 1e-6 of libm); `f64` is libm's.
    fn tanh_act(self) -> Self;
    fn sqrt(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn max(self, other: Self) -> Self;

    /// `self * a + b` with one rounding (a fused multiply-add where the CPU has one).
    fn mul_add(self, a: Self, b: Self) -> Self;
}

macro_rules! impl_float {
    ($t:ty, $tanh_act:expr) => {
        impl Float for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn tanh(self) -> Self {
                <$t>::tanh(self)
            }
            #[inline(always)]
            fn tanh_act(self) -> Self {
                ($tanh_act)(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline(always)]
            fn mul_add(self, a: Self, b: Self) -> Self {
                <$t>::mul_add(self, a, b)
            }
        }
    };
}

impl_float!(f32, tanh_f32);
impl_float!(f64, f64::tanh);

/// Eigen's `generic_fast_tanh_float`: a [13/6] rational approximation on [-7.9, 7.9], odd numerator
/// over even denominator; outside that range tanh is ±1 in single precision.
#[inline(always)]
#[allow(clippy::excessive_precision)] // Eigen's published coefficients, kept as written
pub(crate) fn tanh_f32(x: f32) -> f32 {
    // Fused multiply-adds: inside `wide` they are one instruction each, which halves the
    // polynomials' dependency chains (two 64 × 64 tanh layers at batch 64: about 5 → 2.5 µs on a
    // Zen 3); elsewhere `mul_add` is libm's exact fmaf, so the value is the same on every path.
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = x2.mul_add(-2.760_768_5e-16, 2.000_187_9e-13);
    p = x2.mul_add(p, -8.604_671_5e-11);
    p = x2.mul_add(p, 5.122_297e-8);
    p = x2.mul_add(p, 1.485_722_4e-5);
    p = x2.mul_add(p, 6.372_619_3e-4);
    p = x2.mul_add(p, 4.893_524_6e-3);
    p *= x;
    let mut q = x2.mul_add(1.198_258_4e-6, 1.185_347_1e-4);
    q = x2.mul_add(q, 2.268_434_6e-3);
    q = x2.mul_add(q, 4.893_525e-3);
    p / q
}

/// Runs `f` compiled for AVX-512 or AVX2 where the CPU has them (chosen at run time), so that the
/// element-wise loops inside vectorize 16 or 8 wide instead of the baseline build's 4. The
/// arithmetic is unchanged: Rust never contracts `a * b + c` into a fused multiply-add, FMA is
/// enabled only so that an explicit `mul_add` (exact everywhere) is one instruction, and nothing is
/// reordered, so results are bitwise the same.
#[inline(always)]
pub(crate) fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::gemm::{isa, Isa};
        match isa() {
            // SAFETY: the features were detected at run time.
            Isa::Avx512 => return unsafe { wide_avx512(f) },
            Isa::Avx2 => return unsafe { wide_avx2(f) },
            Isa::Generic => {}
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn wide_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn wide_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_tanh_is_close_to_libm_and_saturates() {
        let mut worst = 0.0f32;
        for i in -20000..=20000 {
            let x = i as f32 * 1e-3;
            let (a, b) = (super::tanh_f32(x), x.tanh());
            worst = worst.max((a - b).abs());
        }
        assert!(worst < 1e-6, "max |fast - libm| = {worst}");
        assert!((super::tanh_f32(50.0) - 1.0).abs() < 3e-7);
        assert!((super::tanh_f32(-50.0) + 1.0).abs() < 3e-7);
        assert_eq!(super::tanh_f32(0.0), 0.0);
    }
}
