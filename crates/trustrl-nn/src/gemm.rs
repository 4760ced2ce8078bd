//! A small packed GEMM (the BLIS design, one level of blocking) whose packing buffers are owned by
//! the caller, so that repeated products allocate nothing after the first.
//!
//! `C ← A·B (+ C)` for matrices given by slices and row/column strides, so transposes are free. A
//! register-tiled micro-kernel (fused multiply-add, compiled for AVX-512 or AVX2+FMA and chosen at
//! run time) computes each `MR × NR` tile of C, broadcasting single values of A (read in place, any
//! stride) against rows of B (read in place when contiguous, else packed). Only partial edge blocks
//! and transposed B are packed, zero-padded, into the caller's scratch; a transposed B (the
//! forward pass's Wᵀ) is packed by 8 × 8 register transposes. Each product is computed as C or as
//! Cᵀ = Bᵀ·Aᵀ, whichever the cost of padded tiles, packed panels and tiles scattered into C is
//! lower for; every entry is the same sum either way.
//!
//! Products with at most four rows or columns skip the tiles, which would pad them to 8 × 32:
//! - few columns, contiguous A rows (an output layer): dot products (`thin`);
//! - few rows, contiguous B columns (acting on one observation, 82 → 4.5 µs at 256 × 256): the
//!   same, transposed;
//! - few rows, contiguous B rows, or few columns, contiguous A columns (an output or first
//!   layer's weight gradient): row updates with the tiled kernel's operation order
//!   (`rows_axpy`), so their values equal the tiles';
//! - products of at most four steps of k (a 4-input first layer's forward pass, a 2-output
//!   layer's input gradient): the same row updates, B's rows gathered first when strided (64 ×
//!   2 × 64: 0.84 → 0.66 µs on a Zen 3, `examples/gemm_shapes.rs`).
//!
//! [`gemm_on`] splits a product over a [`Team`]; see there.

use crate::team::{Shared, Team};
use crate::Float;

/// A read-only matrix view: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a, T> {
    pub data: &'a [T],
    pub rs: usize,
    pub cs: usize,
}

impl<T> MatRef<'_, T> {
    /// The transposed view (no copy).
    fn t(self) -> Self {
        MatRef { data: self.data, rs: self.cs, cs: self.rs }
    }
}

/// How a product with few rows or columns is computed (see [`gemm`]'s dispatch).
#[derive(Clone, Copy)]
enum Few {
    Dots,
    Rows,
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
    gemm_isa(isa(), None, scratch, m, k, n, a, b, c, ldc, accumulate)
}

/// [`gemm`], with products of at least [`SPLIT_FLOPS`] split over `team`'s threads by panels of
/// B's columns. Every element of C is computed by the same kernel in the same order as without a
/// team, so the result is bitwise the same for any thread count.
#[allow(clippy::too_many_arguments)]
pub fn gemm_on<T: Float>(
    team: Option<&Team>,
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
    gemm_isa(isa(), team, scratch, m, k, n, a, b, c, ldc, accumulate)
}

/// [`gemm`] with a chosen kernel family (tests exercise each one the CPU has).
#[allow(clippy::too_many_arguments)]
fn gemm_isa<T: Float>(
    isa: Isa,
    team: Option<&Team>,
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
    // Products with at most THIN rows or columns skip the tiles (see the module docs):
    // - few columns, contiguous A rows (an output layer, a critic's input gradient): dot products;
    // - few rows, contiguous B columns (acting on one observation): the same, transposed (packing
    //   B for the tiles would cost more than the product);
    // - few rows, contiguous B rows (an output layer's weight gradient), or few columns,
    //   contiguous A columns (a 4-input first layer's): accumulated row updates.
    let few = if n <= THIN && k >= 16 && a.cs == 1 {
        Some((Few::Dots, false))
    } else if m <= THIN && k >= 16 && b.rs == 1 {
        Some((Few::Dots, true))
    } else if m <= THIN && b.cs == 1 {
        Some((Few::Rows, false))
    } else if n <= THIN && a.rs == 1 {
        Some((Few::Rows, true))
    } else if (1..=THIN).contains(&k) {
        // Few steps of k (a 4-input first layer's forward pass, a 2-output layer's input
        // gradient): tiles would spend more on their set-up and stores than on the product.
        Some((Few::Rows, false))
    } else {
        None
    };
    if let Some((kind, transposed)) = few {
        // Cᵀ = Bᵀ·Aᵀ, written back transposed.
        let (m, n, a, b, rc) = if transposed { (n, m, b.t(), a.t(), (1, ldc)) } else { (m, n, a, b, (ldc, 1)) };
        #[cfg(target_arch = "x86_64")]
        let simd = std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && isa != Isa::Generic;
        #[cfg(not(target_arch = "x86_64"))]
        let simd = false;
        if let Few::Dots = kind {
            #[cfg(target_arch = "x86_64")]
            if simd {
                // SAFETY: T is f32, so these casts are identities; AVX2 and FMA were detected.
                unsafe {
                    let s32 = &mut *(scratch as *mut GemmScratch<T> as *mut GemmScratch<f32>);
                    let a32 = MatRef { data: &*(a.data as *const [T] as *const [f32]), rs: a.rs, cs: a.cs };
                    let b32 = MatRef { data: &*(b.data as *const [T] as *const [f32]), rs: b.rs, cs: b.cs };
                    let c32 = &mut *(c as *mut [T] as *mut [f32]);
                    return thin_avx2(s32, m, k, n, a32, b32, c32, rc, accumulate);
                }
            }
            return thin(scratch, m, k, n, a, b, c, rc, accumulate);
        }
        // Row updates read B's rows whole: strided ones (a transposed weight) are gathered first.
        let b = if b.cs == 1 {
            b
        } else {
            gather_rows(&mut scratch.bpack, k, n, &b);
            MatRef { data: &scratch.bpack[..k * n], rs: n, cs: 1 }
        };
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: as above.
            unsafe {
                let a32 = MatRef { data: &*(a.data as *const [T] as *const [f32]), rs: a.rs, cs: a.cs };
                let b32 = MatRef { data: &*(b.data as *const [T] as *const [f32]), rs: b.rs, cs: b.cs };
                let c32 = &mut *(c as *mut [T] as *mut [f32]);
                return rows_axpy_fma(m, k, n, a32, b32, c32, rc, accumulate);
            }
        }
        return rows_axpy(m, k, n, a, b, c, rc, accumulate);
    }
    // C = A·B or Cᵀ = Bᵀ·Aᵀ, whichever costs less (each entry is the same sum either way), in
    // steps of k of one MR × NR tile:
    // - every tile takes k steps, and tiles pad m to a multiple of MR and n to one of NR, so a thin
    //   product (an output layer of width 1 or 2) wastes far less transposed;
    // - only full tiles of C's own orientation are stored straight into it: the others go
    //   through a temporary and MR·NR scalar writes, about 3·NR/2 steps (measured: ~21 of AVX2's
    //   6 × 16), and transposed that is every tile;
    // - B's panels are packed unless its rows are contiguous, about k steps each.
    // Counting only the padding had a 4-input first layer and a 2-output layer's input gradient
    // computed transposed, 3–5× slower, and TD3's 400 × 300 products up to 13 % slower (AVX2, both
    // orientations timed alternately).
    let (mr, nr) = tile_shape::<T>(isa);
    let cost = |m: usize, n: usize, b: &MatRef<'_, T>, straight: bool| {
        let tiles = m.div_ceil(mr) * n.div_ceil(nr);
        let scattered = if straight { tiles - (m / mr) * (n / nr) } else { tiles };
        let packed = if b.cs == 1 { usize::from(!n.is_multiple_of(nr)) } else { n.div_ceil(nr) };
        (tiles + packed) * k + scattered * (3 * nr / 2)
    };
    let (m, n, a, b, rsc, csc) = if cost(n, m, &a.t(), false) < cost(m, n, &b, true) {
        (n, m, b.t(), a.t(), 1, ldc)
    } else {
        (m, n, a, b, ldc, 1)
    };
    let ldc = rsc;
    let cp = c.as_mut_ptr();
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && isa != Isa::Generic {
        // SAFETY: T is f32 (checked above), so these casts are identities.
        let (s32, a32, b32, c32) = unsafe {
            (
                &mut *(scratch as *mut GemmScratch<T> as *mut GemmScratch<f32>),
                MatRef { data: &*(a.data as *const [T] as *const [f32]), rs: a.rs, cs: a.cs },
                MatRef { data: &*(b.data as *const [T] as *const [f32]), rs: b.rs, cs: b.cs },
                Shared(cp as *mut f32),
            )
        };
        // One product of columns [j0, j0 + n) of B and C, on scratch `s`.
        // The block of rows [i0, i0 + m) × columns [j0, j0 + n) of C, on scratch `s`.
        let part = |s: &mut GemmScratch<f32>, i0: usize, m: usize, j0: usize, n: usize| {
            let a = MatRef { data: &a32.data[i0 * a32.rs..], rs: a32.rs, cs: a32.cs };
            let b = MatRef { data: &b32.data[j0 * b32.cs..], rs: b32.rs, cs: b32.cs };
            // SAFETY: the features were detected at run time (`isa` comes from `isa()` or a test
            // that checked it); C's extent was checked above.
            unsafe {
                let c = c32.get().add(i0 * ldc + j0 * csc);
                match isa {
                    Isa::Avx512 => driver_avx512(s, m, k, n, a, b, c, ldc, accumulate, csc),
                    _ => driver_avx2(s, m, k, n, a, b, c, ldc, accumulate, csc),
                }
            }
        };
        // Threads take whole tiles (computed as without a team) in blocks that are contiguous in
        // memory: rows of C when its rows are contiguous, else columns (rows of the caller's C).
        // Interleaved blocks would share a cache line per row, written by both threads.
        let (mp, np) = (m.div_ceil(mr), n.div_ceil(nr));
        let blocks = if csc == 1 { mp } else { np };
        if let Some(team) = team.filter(|t| t.threads() > 1 && blocks > 1 && 2 * m * k * n >= SPLIT_FLOPS) {
            let parts = team.threads().min(blocks);
            team.run(&|p| {
                if p < parts {
                    let (q0, q1) = (blocks * p / parts, blocks * (p + 1) / parts);
                    let mut s = team.scratch(p);
                    if csc == 1 {
                        let (i0, i1) = (q0 * mr, (q1 * mr).min(m));
                        part(&mut s, i0, i1 - i0, 0, n);
                    } else {
                        let (j0, j1) = (q0 * nr, (q1 * nr).min(n));
                        part(&mut s, 0, m, j0, j1 - j0);
                    }
                }
            });
        } else {
            part(s32, 0, m, 0, n);
        }
        return;
    }
    driver::<T, 4, 8>(scratch, m, k, n, a, b, cp, ldc, accumulate, kernel_generic::<T, 4, 8>, None, csc)
}

/// Products of at least this many FLOPs (4.2M: a 64 × 256 × 256 product, about 40 µs on one
/// core) are split over a [`Team`]. Handing a part over costs under a microsecond, but the threads
/// then read what the other wrote, and moving those cache lines between cores costs more than
/// splitting saves on smaller products (a 64-wide network's update runs slower on two threads).
pub const SPLIT_FLOPS: usize = 1 << 22;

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

/// Copies B's `k` rows (each `n` long) contiguously into `dst`, for the row updates.
fn gather_rows<T: Float>(dst: &mut Vec<T>, k: usize, n: usize, b: &MatRef<'_, T>) {
    if dst.len() < k * n {
        dst.resize(k * n, T::ZERO);
    }
    for (p, row) in dst[..k * n].chunks_exact_mut(n).enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = b.data[p * b.rs + j * b.cs];
        }
    }
}

/// `C = A·B` for `n ≤ THIN` columns and contiguous A rows: each B column is gathered once, then
/// every entry is a dot product of an A row with it (two 16-lane accumulators). Entry `(r, j)` goes
/// to `c[r·rsc + j·csc]`.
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
    (rsc, csc): (usize, usize),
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
            let dst = &mut c[r * rsc + j * csc];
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
    (rsc, csc): (usize, usize),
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
                let dst = &mut c[(r + i) * rsc + j * csc];
                *dst = if accumulate { *dst + dot } else { dot };
            }
        }
        r += rows;
    }
}

/// `C = A·B` for few rows `m` and contiguous B rows: each C row is accumulated as
/// `Σ_p A(r, p)·B(p, ·)`, one fused multiply-add per element in increasing `p`: the same operations
/// in the same order as the tiled kernel, so the values are the same too. Entry `(r, j)` goes to
/// `c[r·rsc + j·csc]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rows_axpy<T: Float>(
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    rc: (usize, usize),
    accumulate: bool,
) {
    // The row count is a constant inside, so that the accumulators stay in registers.
    for r0 in (0..m).step_by(4) {
        let a = MatRef { data: &a.data[r0 * a.rs..], rs: a.rs, cs: a.cs };
        let c = &mut c[r0 * rc.0..];
        match (m - r0).min(4) {
            1 => rows_block::<T, 1>(k, n, a, b, c, rc, accumulate),
            2 => rows_block::<T, 2>(k, n, a, b, c, rc, accumulate),
            3 => rows_block::<T, 3>(k, n, a, b, c, rc, accumulate),
            _ => rows_block::<T, 4>(k, n, a, b, c, rc, accumulate),
        }
    }
}

/// [`rows_axpy`] for exactly `R` rows: columns in blocks of 16 held in registers over all of k.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rows_block<T: Float, const R: usize>(
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: &mut [T],
    (rsc, csc): (usize, usize),
    accumulate: bool,
) {
    const CB: usize = 16;
    let mut put = |r: usize, j: usize, v: T| {
        let dst = &mut c[r * rsc + j * csc];
        *dst = if accumulate { *dst + v } else { v };
    };
    let full = n / CB * CB;
    for jb in (0..full).step_by(CB) {
        let mut acc = [[T::ZERO; CB]; R];
        for p in 0..k {
            let row: &[T; CB] = b.data[p * b.rs + jb..p * b.rs + jb + CB].try_into().expect("16 values");
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = a.data[r * a.rs + p * a.cs];
                for (y, &v) in acc_r.iter_mut().zip(row) {
                    *y = x.mul_add(v, *y);
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            for (t, &v) in acc_r.iter().enumerate() {
                put(r, jb + t, v);
            }
        }
    }
    for j in full..n {
        for r in 0..R {
            let mut y = T::ZERO;
            for p in 0..k {
                y = a.data[r * a.rs + p * a.cs].mul_add(b.data[p * b.rs + j], y);
            }
            put(r, j, y);
        }
    }
}

/// [`rows_axpy`] for f32 with AVX2 + FMA: `R ≤ 4` rows × 16 columns of accumulators in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn rows_axpy_fma(
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    c: &mut [f32],
    rc: (usize, usize),
    accumulate: bool,
) {
    for r0 in (0..m).step_by(4) {
        let a = MatRef { data: &a.data[r0 * a.rs..], rs: a.rs, cs: a.cs };
        let c = &mut c[r0 * rc.0..];
        match (m - r0).min(4) {
            1 => rows_avx2::<1>(k, n, a, b, c, rc, accumulate),
            2 => rows_avx2::<2>(k, n, a, b, c, rc, accumulate),
            3 => rows_avx2::<3>(k, n, a, b, c, rc, accumulate),
            _ => rows_avx2::<4>(k, n, a, b, c, rc, accumulate),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn rows_avx2<const R: usize>(
    k: usize,
    n: usize,
    a: MatRef<'_, f32>,
    b: MatRef<'_, f32>,
    c: &mut [f32],
    (rsc, csc): (usize, usize),
    accumulate: bool,
) {
    use std::arch::x86_64::*;
    if k == 0 {
        for r in 0..R {
            for j in 0..n {
                if !accumulate {
                    c[r * rsc + j * csc] = 0.0;
                }
            }
        }
        return;
    }
    assert!((R - 1) * a.rs + (k - 1) * a.cs < a.data.len() && (k - 1) * b.rs + n <= b.data.len());
    let (pa, pb) = (a.data.as_ptr(), b.data.as_ptr());
    let put = |c: &mut [f32], r: usize, j: usize, v: f32| {
        let dst = &mut c[r * rsc + j * csc];
        *dst = if accumulate { *dst + v } else { v };
    };
    let full = n / 16 * 16;
    for jb in (0..full).step_by(16) {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        for p in 0..k {
            // SAFETY: inside the views (asserted above).
            let bp = pb.add(p * b.rs + jb);
            let (b0, b1) = (_mm256_loadu_ps(bp), _mm256_loadu_ps(bp.add(8)));
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = _mm256_set1_ps(*pa.add(r * a.rs + p * a.cs));
                acc_r[0] = _mm256_fmadd_ps(x, b0, acc_r[0]);
                acc_r[1] = _mm256_fmadd_ps(x, b1, acc_r[1]);
            }
        }
        if csc == 1 {
            // Contiguous C rows: stored as vectors (the same values `put` writes).
            for (r, acc_r) in acc.iter().enumerate() {
                let dst = &mut c[r * rsc + jb..r * rsc + jb + 16];
                let d = dst.as_mut_ptr();
                // SAFETY: `dst` holds these 16 values (the slice index checked it).
                let (v0, v1) = if accumulate {
                    (_mm256_add_ps(_mm256_loadu_ps(d), acc_r[0]), _mm256_add_ps(_mm256_loadu_ps(d.add(8)), acc_r[1]))
                } else {
                    (acc_r[0], acc_r[1])
                };
                _mm256_storeu_ps(d, v0);
                _mm256_storeu_ps(d.add(8), v1);
            }
            continue;
        }
        for (r, acc_r) in acc.iter().enumerate() {
            let mut t = [0.0f32; 16];
            _mm256_storeu_ps(t.as_mut_ptr(), acc_r[0]);
            _mm256_storeu_ps(t.as_mut_ptr().add(8), acc_r[1]);
            for (i, &v) in t.iter().enumerate() {
                put(c, r, jb + i, v);
            }
        }
    }
    for j in full..n {
        for r in 0..R {
            let mut y = 0.0f32;
            for p in 0..k {
                y = (*pa.add(r * a.rs + p * a.cs)).mul_add(*pb.add(p * b.rs + j), y);
            }
            put(c, r, j, y);
        }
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
    ($name:ident, $feature:literal, $mr:literal, $nr:literal, $kernel:ident, $rem:expr) => {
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
            c: *mut f32,
            ldc: usize,
            acc: bool,
            csc: usize,
        ) {
            // SAFETY: this function only runs where its features were detected.
            let kernel = |t: &Tile<'_, f32>, o, l, x| unsafe { $kernel(t, o, l, x) };
            driver::<f32, $mr, $nr>(s, m, k, n, a, b, c, ldc, acc, kernel, $rem, csc)
        }
    };
}

simd_driver!(driver_avx512, "avx512f,avx2,fma", 8, 32, kernel_avx512, None);
// AVX2's 6-row tiles leave 4 rows over at the widths RL uses (64, 256, 400 = 6q + 4): a 4-row
// kernel reads them in place and stores them straight into C.
simd_driver!(
    driver_avx2,
    "avx2,fma",
    6,
    16,
    kernel_avx2,
    Some((4, &|t: &Tile<'_, f32>, o, l, x| unsafe { kernel_avx2_rows4(t, o, l, x) }))
);

/// Packs `rows × cols` of `v` starting at `(r0, c0)` into `dst` as `cols` groups of `R` values
/// (`dst[j * R + i] = v(r0 + i, c0 + j)`), zero-padding missing rows.
#[inline(always)]
fn pack<T: Float, const R: usize>(dst: &mut [T], v: &MatRef<'_, T>, r0: usize, rows: usize, c0: usize, cols: usize) {
    let d = v.data;
    if v.cs == 1 && cols > 0 {
        // Rows of `v` are contiguous (a transposed B: the forward pass's Wᵀ): read each row once
        // and scatter it at stride R, over column blocks small enough that the written lines stay
        // in L1. Element-wise gathers at stride `rs` cost more than the product at batch 64.
        #[cfg(target_arch = "x86_64")]
        if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && isa() != Isa::Generic {
            // SAFETY: T is f32, so the casts are identities; AVX2 was detected.
            unsafe {
                let d32 = &*(d as *const [T] as *const [f32]);
                let dst32 = &mut *(dst as *mut [T] as *mut [f32]);
                return pack_rows_avx2(dst32, R, d32, v.rs, r0, rows, c0, cols);
            }
        }
        const BLOCK: usize = 64;
        let dst = &mut dst[..cols * R];
        for jb in (0..cols).step_by(BLOCK) {
            let w = BLOCK.min(cols - jb);
            let out = &mut dst[jb * R..(jb + w) * R];
            for i in 0..R {
                if i < rows {
                    let src = &d[(r0 + i) * v.rs + c0 + jb..][..w];
                    for (o, &x) in out.chunks_exact_mut(R).zip(src) {
                        o[i] = x;
                    }
                } else {
                    out.chunks_exact_mut(R).for_each(|o| o[i] = T::ZERO);
                }
            }
        }
        return;
    }
    for (j, group) in dst.chunks_exact_mut(R).take(cols).enumerate() {
        let base = (c0 + j) * v.cs + r0 * v.rs;
        for (i, x) in group.iter_mut().enumerate() {
            *x = if i < rows { d[base + i * v.rs] } else { T::ZERO };
        }
    }
}

/// The contiguous-rows case of [`pack`] for f32: 8 × 8 blocks transposed in registers (rows of
/// `v` are read as vectors, columns written as vectors), the ragged edges one value at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn pack_rows_avx2(
    dst: &mut [f32],
    r: usize,
    d: &[f32],
    rs: usize,
    r0: usize,
    rows: usize,
    c0: usize,
    cols: usize,
) {
    use std::arch::x86_64::*;
    let dst = &mut dst[..cols * r];
    // Rows beyond `rows` are zero padding.
    if rows < r {
        dst.chunks_exact_mut(r).for_each(|o| o[rows..].fill(0.0));
    }
    let (full_i, full_j) = (rows / 8 * 8, cols / 8 * 8);
    assert!(rows == 0 || (r0 + rows - 1) * rs + c0 + cols <= d.len());
    let (src, out) = (d.as_ptr(), dst.as_mut_ptr());
    for i in (0..full_i).step_by(8) {
        let row = |k: usize, j: usize| src.add((r0 + i + k) * rs + c0 + j);
        for j in (0..full_j).step_by(8) {
            // SAFETY: rows i..i+8 and columns j..j+8 are inside `d` (asserted) and `dst`.
            let x: [__m256; 8] = std::array::from_fn(|k| _mm256_loadu_ps(row(k, j)));
            let t0 = _mm256_unpacklo_ps(x[0], x[1]);
            let t1 = _mm256_unpackhi_ps(x[0], x[1]);
            let t2 = _mm256_unpacklo_ps(x[2], x[3]);
            let t3 = _mm256_unpackhi_ps(x[2], x[3]);
            let t4 = _mm256_unpacklo_ps(x[4], x[5]);
            let t5 = _mm256_unpackhi_ps(x[4], x[5]);
            let t6 = _mm256_unpacklo_ps(x[6], x[7]);
            let t7 = _mm256_unpackhi_ps(x[6], x[7]);
            let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            let col = [
                _mm256_permute2f128_ps::<0x20>(u0, u4),
                _mm256_permute2f128_ps::<0x20>(u1, u5),
                _mm256_permute2f128_ps::<0x20>(u2, u6),
                _mm256_permute2f128_ps::<0x20>(u3, u7),
                _mm256_permute2f128_ps::<0x31>(u0, u4),
                _mm256_permute2f128_ps::<0x31>(u1, u5),
                _mm256_permute2f128_ps::<0x31>(u2, u6),
                _mm256_permute2f128_ps::<0x31>(u3, u7),
            ];
            for (k, c) in col.iter().enumerate() {
                _mm256_storeu_ps(out.add((j + k) * r + i), *c);
            }
        }
        for j in full_j..cols {
            for k in 0..8 {
                dst[j * r + i + k] = *row(k, j);
            }
        }
    }
    for i in full_i..rows {
        let line = &d[(r0 + i) * rs + c0..][..cols];
        for (j, &x) in line.iter().enumerate() {
            dst[j * r + i] = x;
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

/// A micro-kernel for tiles of fewer rows than the driver's, with that row count.
type RemKernel<'k, T> = Option<(usize, &'k dyn Fn(&Tile<'_, T>, *mut T, usize, bool))>;

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn driver<T: Float, const MR: usize, const NR: usize>(
    s: &mut GemmScratch<T>,
    m: usize,
    k: usize,
    n: usize,
    a: MatRef<'_, T>,
    b: MatRef<'_, T>,
    c: *mut T,
    ldc: usize,
    accumulate: bool,
    kernel: impl Fn(&Tile<'_, T>, *mut T, usize, bool),
    rem: RemKernel<'_, T>,
    csc: usize,
) {
    // SAFETY (every write through `c` below): the callers check that `(m − 1)·ldc + (n − 1)·csc`
    // is inside C, and threads splitting one product write disjoint elements.
    let at = |r: usize, j: usize| unsafe { &mut *c.add(r * ldc + j * csc) };
    if k == 0 {
        // An empty sum: C = 0 (or unchanged when accumulating).
        if !accumulate {
            for r in 0..m {
                for j in 0..n {
                    *at(r, j) = T::ZERO;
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
    let bt = b.t();
    for q in (0..np).filter(|&q| !b_direct(q)) {
        pack::<T, NR>(&mut s.bpack[q * k * NR..(q + 1) * k * NR], &bt, q * NR, NR.min(n - q * NR), 0, k);
    }
    let need_a = k * MR;
    if s.apack.len() < need_a {
        s.apack.resize(need_a, T::ZERO);
    }
    for ib in 0..mp {
        let rows = MR.min(m - ib * MR);
        // A last block of exactly the remainder kernel's rows is computed whole by that kernel.
        let short = rem.filter(|&(r, _)| r == rows && rows < MR).map(|(_, k)| k);
        let run = |t: &Tile<'_, T>, out: *mut T, ldc: usize, acc: bool| match short {
            Some(k) => k(t, out, ldc, acc),
            None => kernel(t, out, ldc, acc),
        };
        // A's full blocks are read in place (the kernel broadcasts single values, any stride works);
        // a partial last block is packed with zero rows.
        let (a_blk, a_rs, a_cs): (&[T], usize, usize) = if rows == MR || short.is_some() {
            (&a.data[ib * MR * a.rs..], a.rs, a.cs)
        } else {
            pack::<T, MR>(&mut s.apack[..k * MR], &a, ib * MR, rows, 0, k);
            (&s.apack[..k * MR], 1, MR)
        };
        for q in 0..np {
            let cols = NR.min(n - q * NR);
            let (b_pan, ldb): (&[T], usize) =
                if b_direct(q) { (&b.data[q * NR..], b.rs) } else { (&s.bpack[q * k * NR..(q + 1) * k * NR], NR) };
            let t = Tile { k, a: a_blk, a_rs, a_cs, b: b_pan, ldb };
            if csc == 1 && (rows == MR || short.is_some()) && cols == NR {
                // A full tile goes straight into C.
                run(&t, at(ib * MR, q * NR), ldc, accumulate);
                continue;
            }
            let mut tile = [[T::ZERO; NR]; MR];
            run(&t, tile.as_mut_ptr() as *mut T, NR, false);
            for (r, tile_row) in tile.iter().enumerate().take(rows) {
                for (j, &t) in tile_row.iter().enumerate().take(cols) {
                    let x = at(ib * MR + r, q * NR + j);
                    *x = if accumulate { *x + t } else { t };
                }
            }
        }
    }
}

/// One `MR × NR` tile (portable; used for f64 and CPUs without AVX2), written to `c` (row stride
/// `ldc`; `MR` rows of `NR` values must be writable there), or added to it when `acc`.
fn kernel_generic<T: Float, const MR: usize, const NR: usize>(t: &Tile<'_, T>, c: *mut T, ldc: usize, acc: bool) {
    let mut sum = [[T::ZERO; NR]; MR];
    for p in 0..t.k {
        let bp = &t.b[p * t.ldb..p * t.ldb + NR];
        for (r, row) in sum.iter_mut().enumerate() {
            let x = t.a[r * t.a_rs + p * t.a_cs];
            for (c, &y) in row.iter_mut().zip(bp) {
                *c = x.mul_add(y, *c);
            }
        }
    }
    for (r, row) in sum.iter().enumerate() {
        // SAFETY: the caller guarantees MR rows of NR writable values at stride ldc.
        let dst = unsafe { std::slice::from_raw_parts_mut(c.add(r * ldc), NR) };
        for (d, &v) in dst.iter_mut().zip(row) {
            *d = if acc { *d + v } else { v };
        }
    }
}

/// An f32 micro-kernel of `MR` rows × two vectors: `2·MR` accumulators, two B loads and `MR`
/// broadcasts per step of k.
macro_rules! simd_kernel {
    // An AVX2 kernel of `$mr` rows × 16 columns.
    ($name:ident, avx2, $mr:literal) => {
        simd_kernel!(
            $name,
            "avx2,fma",
            $mr,
            8,
            _mm256_setzero_ps,
            _mm256_loadu_ps,
            _mm256_set1_ps,
            _mm256_fmadd_ps,
            _mm256_add_ps,
            _mm256_storeu_ps
        );
    };
    ($name:ident, $feature:literal, $mr:literal, $lanes:literal, $zero:ident, $load:ident, $set1:ident, $fmadd:ident, $add:ident, $store:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(t: &Tile<'_, f32>, out: *mut f32, ldc: usize, acc: bool) {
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
            for r in 0..$mr {
                // SAFETY: the caller guarantees $mr rows of two vectors at stride ldc.
                unsafe {
                    let row = out.add(r * ldc);
                    if acc {
                        $store(row, $add($load(row), c[2 * r]));
                        $store(row.add($lanes), $add($load(row.add($lanes)), c[2 * r + 1]));
                    } else {
                        $store(row, c[2 * r]);
                        $store(row.add($lanes), c[2 * r + 1]);
                    }
                }
            }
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
    _mm512_add_ps,
    _mm512_storeu_ps
);
simd_kernel!(kernel_avx2, avx2, 6);
// AVX2's remainder kernel: the 4 rows that 6-row tiles leave at widths 64, 256 and 400.
simd_kernel!(kernel_avx2_rows4, avx2, 4);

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
            gemm_isa(isa, None, &mut s, m, k, n, a, b, &mut c, n, false);
            for i in 0..m {
                for j in 0..n {
                    let want: f32 = (0..k).map(|p| av[i * k + p] * bv[j * k + p]).sum();
                    assert_eq!(c[i * n + j], want, "{isa:?} {m}x{k}x{n} ({i},{j})");
                    // small integers: exact
                }
            }
        }
    }

    /// The tiled products and the row updates compute every entry as `fma(a_ip, b_pj, ·)` over p
    /// from 0, then add it to C, whichever orientation (C or Cᵀ) the cost picks: so neither choice
    /// changes a result.
    #[test]
    fn tiled_products_are_the_same_sum_in_either_orientation() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        // Shapes either orientation wins (AVX2, AVX-512 or the generic tiles), with A or B
        // transposed as the forward pass (x·Wᵀ), the input gradient (∂Z·W) and the weight gradient
        // (∂Zᵀ·X) give them.
        let shapes = [
            (64, 4, 256, false, true),
            (64, 256, 256, false, true),
            (64, 256, 256, false, false),
            (256, 3, 400, false, true),
            (40, 64, 64, false, false),
            (100, 30, 70, true, false),
            (7, 9, 33, false, false),
            (13, 5, 70, true, true),
            // Few steps of k (row updates): a 2-output layer's input gradient, a 4-input
            // layer's forward pass, a transposed A.
            (64, 2, 64, false, false),
            (256, 1, 256, false, false),
            (64, 4, 64, false, true),
            (10, 3, 20, true, true),
        ];
        for isa in available() {
            let mut s = GemmScratch::<f32>::default();
            for &(m, k, n, ta, tb) in &shapes {
                let av: Vec<f32> = (0..m * k).map(|_| rnd()).collect();
                let bv: Vec<f32> = (0..k * n).map(|_| rnd()).collect();
                let a =
                    if ta { MatRef { data: &av[..], rs: 1, cs: m } } else { MatRef { data: &av[..], rs: k, cs: 1 } };
                let b =
                    if tb { MatRef { data: &bv[..], rs: 1, cs: k } } else { MatRef { data: &bv[..], rs: n, cs: 1 } };
                let c0: Vec<f32> = (0..m * n).map(|_| rnd()).collect();
                for accumulate in [false, true] {
                    let mut c = c0.clone();
                    gemm_isa(isa, None, &mut s, m, k, n, a, b, &mut c, n, accumulate);
                    for i in 0..m {
                        for j in 0..n {
                            let sum = (0..k).fold(0.0f32, |acc, p| a.at(i, p).mul_add(b.at(p, j), acc));
                            let want = if accumulate { c0[i * n + j] + sum } else { sum };
                            assert_eq!(c[i * n + j].to_bits(), want.to_bits(), "{isa:?} {m}x{k}x{n} ({i},{j})");
                        }
                    }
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
