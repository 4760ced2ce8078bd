//! A small packed GEMM (the BLIS design, one level of blocking) whose packing buffers are owned by
//! the caller, so that repeated products allocate nothing after the first.
//!
//! `C ← A·B (+ C)` for matrices given by slices and row/column strides, so transposes are free. A
//! register-tiled micro-kernel (fused multiply-add, compiled for AVX-512 or AVX2+FMA and chosen at
//! run time) computes each `MR × NR` tile of C, broadcasting single values of A (read in place, any
//! stride) against rows of B (read in place when contiguous, else packed). Only partial edge blocks
//! and transposed B are packed, zero-padded, into the caller's scratch.

use crate::Float;

/// A read-only matrix view: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a, T> {
    pub data: &'a [T],
    pub rs: usize,
    pub cs: usize,
}

#[cfg(test)]
impl<T: Float> MatRef<'_, T> {
    fn at(&self, r: usize, c: usize) -> T {
        self.data[r * self.rs + c * self.cs]
    }
}

/// Reusable packing buffers.
#[derive(Debug, Clone, Default)]
pub struct GemmScratch<T> {
    apack: Vec<T>,
    bpack: Vec<T>,
}

impl<T: Float> GemmScratch<T> {
    /// Pre-sizes the buffers for products whose dimensions are at most `rows` (batch) and `width`, so
    /// that no product allocates later.
    pub fn reserve(&mut self, rows: usize, width: usize) {
        let big = rows.max(width);
        // Largest packed B: k ≤ big rows of n ≤ width padded to a multiple of 32; A: k × 8 at most.
        self.bpack.resize(big * (width.div_ceil(32) * 32).max(32), T::ZERO);
        self.apack.resize(big * 8, T::ZERO);
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Isa {
    Avx512,
    Avx2,
    Generic,
}

pub(crate) fn isa() -> Isa {
    use std::sync::atomic::{AtomicU8, Ordering};
    static ISA: AtomicU8 = AtomicU8::new(0);
    match ISA.load(Ordering::Relaxed) {
        1 => return Isa::Avx512,
        2 => return Isa::Avx2,
        3 => return Isa::Generic,
        _ => {}
    }
    #[cfg(target_arch = "x86_64")]
    let found = if is_x86_feature_detected!("avx512f") {
        Isa::Avx512
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        Isa::Avx2
    } else {
        Isa::Generic
    };
    #[cfg(not(target_arch = "x86_64"))]
    let found = Isa::Generic;
    ISA.store(
        match found {
            Isa::Avx512 => 1,
            Isa::Avx2 => 2,
            Isa::Generic => 3,
        },
        Ordering::Relaxed,
    );
    found
}

/// `c[m×n] ← a[m×k]·b[k×n]`, or `+=` when `accumulate`. `c` is row-major with row stride `ldc`.
///
/// Panics if a view is too short for its shape (a programming error inside the engine).
#[allow(clippy::too_many_arguments)]
pub fn gemm<T: Float>(
    scratch: &mut GemmScratch<T>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    ldc: usize,
    accumulate: bool,
) {
    gemm_isa(isa(), scratch, m, k, n, a, b, c, ldc, accumulate)
}

/// [`gemm`] with a chosen kernel family (tests exercise each one the CPU has).
#[allow(clippy::too_many_arguments)]
fn gemm_isa<T: Float>(
    isa: Isa,
    scratch: &mut GemmScratch<T>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    ldc: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    let fits = |v: &MatRef<'_, T>, rows: usize, cols: usize| {
        rows == 0 || cols == 0 || (rows - 1) * v.rs + (cols - 1) * v.cs < v.data.len()
    };
    assert!(fits(&a, m, k) && fits(&b, k, n) && (m - 1) * ldc + n <= c.len(), "gemm: view too short");
    // A product with very few columns (an output layer of width 1 or 2, a critic's input gradient)
    // whose A rows are contiguous is a handful of dot products per row: no tile padding, and B's
    // few columns are the only thing packed.
    if n <= THIN && k >= 16 && a.cs == 1 {
        #[cfg(target_arch = "x86_64")]
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && isa != Isa::Generic {
            // SAFETY: T is f32, so these casts are identities; AVX2 and FMA were detected.
            unsafe {
                let s32 = &mut *(scratch as *mut GemmScratch<T> as *mut GemmScratch<f32>);
                let a32 = MatRef { data: &*(a.data as *const [T] as *const [f32]), rs: a.rs, cs: a.cs };
                let b32 = MatRef { data: &*(b.data as *const [T] as *const [f32]), rs: b.rs, cs: b.cs };
                let c32 = &mut *(c as *mut [T] as *mut [f32]);
                return thin_avx2(s32, m, k, n, a32, b32, c32, ldc, accumulate);
            }
        }
        return thin(scratch, m, k, n, a, b, c, ldc, accumulate);
    }
    // Tiles pad m to a multiple of MR and n to one of NR; for thin products (an output layer of
    // width 1 or 2) computing Cᵀ = Bᵀ·Aᵀ wastes far less.
    let (mr, nr) = tile_shape::<T>(isa);
    let padded = |m: usize, n: usize| m.div_ceil(mr) * mr * n.div_ceil(nr) * nr;
    let (m, n, a, b, rsc, csc) = if padded(n, m) < padded(m, n) {
        let at = MatRef { data: a.data, rs: a.cs, cs: a.rs };
        let bt = MatRef { data: b.data, rs: b.cs, cs: b.rs };
        (n, m, bt, at, 1, ldc)
    } else {
        (m, n, a, b, ldc, 1)
    };
    let ldc = rsc;
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
        // SAFETY: T is f32 (checked above), so these casts are identities.
        let (s32, a32, b32, c32) = unsafe {
            (
                &mut *(scratch as *mut GemmScratch<T> as *mut GemmScratch<f32>),
                MatRef { data: &*(a.data as *const [T] as *const [f32]), rs: a.rs, cs: a.cs },
                MatRef { data: &*(b.data as *const [T] as *const [f32]), rs: b.rs, cs: b.cs },
                &mut *(c as *mut [T] as *mut [f32]),
            )
        };
        match isa {
            // SAFETY: the features were detected at run time (`isa` comes from `isa()` or a test
            // that checked it).
            Isa::Avx512 => unsafe { return driver_avx512(s32, m, k, n, a32, b32, c32, ldc, accumulate, csc) },
            Isa::Avx2 => unsafe { return driver_avx2(s32, m, k, n, a32, b32, c32, ldc, accumulate, csc) },
            Isa::Generic => {}
        }
    }
    driver::<T, 4, 8>(scratch, m, k, n, a, b, c, ldc, accumulate, kernel_generic::<T, 4, 8>, csc)
}

/// Widest product [`gemm`] computes as dot products (see `thin`).
const THIN: usize = 4;

/// Copies B's `n` columns (each `k` long) contiguously into the scratch, for the thin products.
#[inline(always)]
fn gather_columns<T: Float>(s: &mut GemmScratch<T>, k: usize, n: usize, b: &MatRef<'_, T>) {
    if s.bpack.len() < n * k {
        s.bpack.resize(n * k, T::ZERO);
    }
    for j in 0..n {
        for (p, x) in s.bpack[j * k..(j + 1) * k].iter_mut().enumerate() {
            *x = b.data[p * b.rs + j * b.cs];
        }
    }
}

/// `C = A·B` for `n ≤ THIN` columns and contiguous A rows: each B column is gathered once, then
/// every entry is a dot product of an A row with it (two 16-lane accumulators).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn thin<T: Float>(
    s: &mut GemmScratch<T>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    ldc: usize,
    accumulate: bool,
) {
    gather_columns(s, k, n, &b);
    let split = k / 32 * 32;
    for r in 0..m {
        let row = &a.data[r * a.rs..r * a.rs + k];
        for j in 0..n {
            let col = &s.bpack[j * k..(j + 1) * k];
            let (mut lo, mut hi) = ([T::ZERO; 16], [T::ZERO; 16]);
            for (ra, cb) in row[..split].chunks_exact(32).zip(col[..split].chunks_exact(32)) {
                for i in 0..16 {
                    lo[i] = ra[i].mul_add(cb[i], lo[i]);
                    hi[i] = ra[16 + i].mul_add(cb[16 + i], hi[i]);
                }
            }
            let mut dot = T::ZERO;
            for i in 0..16 {
                dot += lo[i] + hi[i];
            }
            for (&x, &y) in row[split..].iter().zip(&col[split..]) {
                dot = x.mul_add(y, dot);
            }
            let dst = &mut c[r * ldc + j];
            *dst = if accumulate { *dst + dot } else { dot };
        }
    }
}

/// [`thin`] for f32 with AVX2 + FMA intrinsics: four A rows at a time against one gathered B
/// column, eight lanes each (every CPU with the AVX-512 kernel has AVX2 too).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn thin_avx2(
    s: &mut GemmScratch<f32>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    use std::arch::x86_64::*;
    gather_columns(s, k, n, &b);
    let split = k / 8 * 8;
    // Horizontal sum of the 8 lanes.
    let hsum = |v: __m256| -> f32 {
        let q = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let q = _mm_add_ps(q, _mm_movehl_ps(q, q));
        _mm_cvtss_f32(_mm_add_ss(q, _mm_shuffle_ps(q, q, 1)))
    };
    let mut r = 0;
    while r < m {
        let rows = (m - r).min(4);
        let base: [usize; 4] = std::array::from_fn(|i| (r + i.min(rows - 1)) * a.rs);
        // Every row read stays inside `a.data` (checked by the caller's view check).
        let ptr = a.data.as_ptr();
        for j in 0..n {
            let col = &s.bpack[j * k..(j + 1) * k];
            let cp = col.as_ptr();
            let mut acc = [_mm256_setzero_ps(); 4];
            let mut p = 0;
            while p < split {
                let bv = _mm256_loadu_ps(cp.add(p));
                for i in 0..4 {
                    acc[i] = _mm256_fmadd_ps(_mm256_loadu_ps(ptr.add(base[i] + p)), bv, acc[i]);
                }
                p += 8;
            }
            for (i, acc_i) in acc.iter().enumerate().take(rows) {
                let mut dot = hsum(*acc_i);
                for (&x, &y) in a.data[base[i] + split..base[i] + k].iter().zip(&col[split..]) {
                    dot = x.mul_add(y, dot);
                }
                let dst = &mut c[(r + i) * ldc + j];
                *dst = if accumulate { *dst + dot } else { dot };
            }
        }
        r += rows;
    }
}

/// The `(MR, NR)` tile of the kernel that `gemm` will use for `T`.
fn tile_shape<T: 'static>(isa: Isa) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
        match isa {
            Isa::Avx512 => return (8, 32),
            Isa::Avx2 => return (6, 16),
            Isa::Generic => {}
        }
    }
    (4, 8)
}

/// A `driver` monomorphized for one micro-kernel, compiled with that kernel's target features.
macro_rules! simd_driver {
    ($name:ident, $feature:literal, $mr:literal, $nr:literal, $kernel:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $name(
            s: &mut GemmScratch<f32>,
            m: usize,
            k: usize,
            n: usize,
            a: MatRef<'_, f32>,
            b: MatRef<'_, f32>,
            c: &mut [f32],
            ldc: usize,
            acc: bool,
            csc: usize,
        ) {
            // SAFETY: this function only runs where its features were detected.
            driver::<f32, $mr, $nr>(s, m, k, n, a, b, c, ldc, acc, |t| unsafe { $kernel(t) }, csc)
        }
    };
}

simd_driver!(driver_avx512, "avx512f,avx2,fma", 8, 32, kernel_avx512);
simd_driver!(driver_avx2, "avx2,fma", 6, 16, kernel_avx2);

/// Packs `rows × cols` of `v` starting at `(r0, c0)` into `dst` as `cols` groups of `R` values
/// (`dst[j * R + i] = v(r0 + i, c0 + j)`), zero-padding missing rows.
#[inline(always)]
fn pack<T: Float, const R: usize>(dst: &mut [T], v: &MatRef<'_, T>, r0: usize, rows: usize, c0: usize, cols: usize) {
    let d = v.data;
    for (j, group) in dst.chunks_exact_mut(R).take(cols).enumerate() {
        let base = (c0 + j) * v.cs + r0 * v.rs;
        for (i, x) in group.iter_mut().enumerate() {
            *x = if i < rows { d[base + i * v.rs] } else { T::ZERO };
        }
    }
}

/// A's block and B's panel as the micro-kernel reads them: `A(r, p) = a[r * a_rs + p * a_cs]`,
/// row `p` of B's panel is `b[p * ldb..p * ldb + NR]`.
pub(crate) struct Tile<'a, T> {
    pub k: usize,
    pub a: &'a [T],
    pub a_rs: usize,
    pub a_cs: usize,
    pub b: &'a [T],
    pub ldb: usize,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn driver<T: Float, const MR: usize, const NR: usize>(
    s: &mut GemmScratch<T>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    ldc: usize,
    accumulate: bool,
    kernel: impl Fn(&Tile<'_, T>) -> [[T; NR]; MR],
    csc: usize,
) {
    if k == 0 {
        // An empty sum: C = 0 (or unchanged when accumulating).
        if !accumulate {
            for r in 0..m {
                for j in 0..n {
                    c[r * ldc + j * csc] = T::ZERO;
                }
            }
        }
        return;
    }
    let (mp, np) = (m.div_ceil(MR), n.div_ceil(NR));
    // B's panels are read in place when its rows are contiguous and the panel is full; the others
    // (a transposed B, the last partial panel) are packed as k rows of NR values, zero-padded.
    let b_direct = |q: usize| b.cs == 1 && (q + 1) * NR <= n;
    let need_b = np * k * NR;
    if s.bpack.len() < need_b {
        s.bpack.resize(need_b, T::ZERO);
    }
    let bt = MatRef { data: b.data, rs: b.cs, cs: b.rs };
    for q in (0..np).filter(|&q| !b_direct(q)) {
        pack::<T, NR>(&mut s.bpack[q * k * NR..(q + 1) * k * NR], &bt, q * NR, NR.min(n - q * NR), 0, k);
    }
    let need_a = k * MR;
    if s.apack.len() < need_a {
        s.apack.resize(need_a, T::ZERO);
    }
    for ib in 0..mp {
        let rows = MR.min(m - ib * MR);
        // A's full blocks are read in place (the kernel broadcasts single values, any stride works);
        // a partial last block is packed with zero rows.
        let (a_blk, a_rs, a_cs): (&[T], usize, usize) = if rows == MR {
            (&a.data[ib * MR * a.rs..], a.rs, a.cs)
        } else {
            pack::<T, MR>(&mut s.apack[..k * MR], &a, ib * MR, rows, 0, k);
            (&s.apack[..k * MR], 1, MR)
        };
        for q in 0..np {
            let cols = NR.min(n - q * NR);
            let (b_pan, ldb): (&[T], usize) =
                if b_direct(q) { (&b.data[q * NR..], b.rs) } else { (&s.bpack[q * k * NR..(q + 1) * k * NR], NR) };
            let tile = kernel(&Tile { k, a: a_blk, a_rs, a_cs, b: b_pan, ldb });
            for (r, tile_row) in tile.iter().enumerate().take(rows) {
                if csc == 1 {
                    let crow = &mut c[(ib * MR + r) * ldc + q * NR..][..cols];
                    if accumulate {
                        crow.iter_mut().zip(tile_row).for_each(|(c, &t)| *c += t);
                    } else {
                        crow.copy_from_slice(&tile_row[..cols]);
                    }
                } else {
                    let base = (ib * MR + r) * ldc + q * NR * csc;
                    for (j, &t) in tile_row.iter().enumerate().take(cols) {
                        let x = &mut c[base + j * csc];
                        *x = if accumulate { *x + t } else { t };
                    }
                }
            }
        }
    }
}

/// One `MR × NR` tile (portable; used for f64 and CPUs without AVX2).
fn kernel_generic<T: Float, const MR: usize, const NR: usize>(t: &Tile<'_, T>) -> [[T; NR]; MR] {
    let mut acc = [[T::ZERO; NR]; MR];
    for p in 0..t.k {
        let bp = &t.b[p * t.ldb..p * t.ldb + NR];
        for (r, row) in acc.iter_mut().enumerate() {
            let x = t.a[r * t.a_rs + p * t.a_cs];
            for (c, &y) in row.iter_mut().zip(bp) {
                *c = x.mul_add(y, *c);
            }
        }
    }
    acc
}

/// An f32 micro-kernel of `MR` rows × two vectors: `2·MR` accumulators, two B loads and `MR`
/// broadcasts per step of k.
macro_rules! simd_kernel {
    ($name:ident, $feature:literal, $mr:literal, $lanes:literal, $zero:ident, $load:ident, $set1:ident, $fmadd:ident, $store:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(t: &Tile<'_, f32>) -> [[f32; 2 * $lanes]; $mr] {
            use std::arch::x86_64::*;
            let (k, rs, cs, ldb) = (t.k, t.a_rs, t.a_cs, t.ldb);
            assert!(k > 0 && t.a.len() > ($mr - 1) * rs + (k - 1) * cs && t.b.len() >= (k - 1) * ldb + 2 * $lanes);
            let mut c = [$zero(); 2 * $mr];
            let (pa, pb) = (t.a.as_ptr(), t.b.as_ptr());
            for p in 0..k {
                // SAFETY: bounds asserted above.
                unsafe {
                    let b0 = $load(pb.add(p * ldb));
                    let b1 = $load(pb.add(p * ldb + $lanes));
                    let ap = pa.add(p * cs);
                    for r in 0..$mr {
                        let x = $set1(*ap.add(r * rs));
                        c[2 * r] = $fmadd(x, b0, c[2 * r]);
                        c[2 * r + 1] = $fmadd(x, b1, c[2 * r + 1]);
                    }
                }
            }
            let mut out = [[0.0f32; 2 * $lanes]; $mr];
            for (r, row) in out.iter_mut().enumerate() {
                // SAFETY: each row holds two vectors.
                unsafe {
                    $store(row.as_mut_ptr(), c[2 * r]);
                    $store(row.as_mut_ptr().add($lanes), c[2 * r + 1]);
                }
            }
            out
        }
    };
}

// 8 × 32 with 16 ZMM accumulators; 6 × 16 with 12 YMM accumulators.
simd_kernel!(
    kernel_avx512,
    "avx512f",
    8,
    16,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_set1_ps,
    _mm512_fmadd_ps,
    _mm512_storeu_ps
);
simd_kernel!(
    kernel_avx2,
    "avx2,fma",
    6,
    8,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_set1_ps,
    _mm256_fmadd_ps,
    _mm256_storeu_ps
);

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a.at(i, p) * b.at(p, j)).sum();
            }
        }
        c
    }

    fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Generic];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                v.push(Isa::Avx2);
            }
            if is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }

    #[test]
    fn f32_kernels_match_the_naive_product() {
        for isa in available() {
            f32_kernel_matches(isa);
        }
    }

    fn f32_kernel_matches(isa: Isa) {
        let mut s = GemmScratch::<f32>::default();
        for &(m, k, n) in &[(1, 1, 1), (7, 9, 33), (8, 64, 32), (13, 5, 70), (64, 4, 64), (256, 256, 1)] {
            let av: Vec<f32> = (0..m * k).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
            let bv: Vec<f32> = (0..k * n).map(|i| ((i * 53) % 7) as f32 - 3.0).collect();
            let (a, b) = (MatRef { data: &av[..], rs: k, cs: 1 }, MatRef { data: &bv[..], rs: 1, cs: k });
            let mut c = vec![0.0f32; m * n];
            gemm_isa(isa, &mut s, m, k, n, a, b, &mut c, n, false);
            for i in 0..m {
                for j in 0..n {
                    let want: f32 = (0..k).map(|p| av[i * k + p] * bv[j * k + p]).sum();
                    assert_eq!(c[i * n + j], want, "{isa:?} {m}x{k}x{n} ({i},{j})");
                    // small integers: exact
                }
            }
        }
    }

    #[test]
    fn matches_the_naive_product_for_all_shapes_and_strides() {
        let mut s = GemmScratch::default();
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        for &(m, k, n) in &[
            (1, 1, 1),
            (3, 5, 2),
            (8, 4, 16),
            (9, 17, 33),
            (64, 64, 2),
            (5, 0, 3),
            (70, 3, 129),
            (7, 40, 3),
            (6, 16, 4),
        ] {
            let av: Vec<f64> = (0..m * k).map(|_| rnd()).collect();
            let bv: Vec<f64> = (0..k * n).map(|_| rnd()).collect();
            for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
                let a = if ta { MatRef { data: &av, rs: 1, cs: m } } else { MatRef { data: &av, rs: k, cs: 1 } };
                let b = if tb { MatRef { data: &bv, rs: 1, cs: k } } else { MatRef { data: &bv, rs: n, cs: 1 } };
                let want = naive(m, k, n, a, b);
                let mut c = vec![7.0; m * n];
                gemm(&mut s, m, k, n, a, b, &mut c, n, false);
                for (x, y) in c.iter().zip(&want) {
                    assert!((x - y).abs() < 1e-12, "{m}x{k}x{n} {ta}{tb}: {x} vs {y}");
                }
                gemm(&mut s, m, k, n, a, b, &mut c, n, true);
                for (x, y) in c.iter().zip(&want) {
                    assert!((x - 2.0 * y).abs() < 1e-12, "accumulate {m}x{k}x{n}");
                }
            }
        }
    }
}
