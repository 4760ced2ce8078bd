//! Fallible allocation for buffers whose sizes come from user configs: a size that cannot be
//! allocated is a clear error naming what it was for, never an abort.

use crate::LearnError;

/// `len` copies of `value`, or an error naming `what` if the memory cannot be had.
pub(crate) fn try_vec<T: Clone>(len: usize, value: T, what: &str) -> Result<Vec<T>, LearnError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| {
        LearnError::Config(format!("{what}: {len} × {} bytes cannot be allocated", std::mem::size_of::<T>()))
    })?;
    v.resize(len, value);
    Ok(v)
}

/// The product of `factors`, or an error naming `what` if it overflows.
pub(crate) fn checked_len(factors: &[usize], what: &str) -> Result<usize, LearnError> {
    factors.iter().try_fold(1usize, |acc, &f| acc.checked_mul(f)).ok_or_else(|| {
        let shown: Vec<String> = factors.iter().map(|f| f.to_string()).collect();
        LearnError::Config(format!("{what}: {} is too large", shown.join(" × ")))
    })
}
