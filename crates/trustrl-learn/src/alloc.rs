//! Fallible allocation of buffers whose sizes come from a config: a size the machine cannot hold
//! is an error naming the buffer, not an abort of the process (as `vec![x; n]` does).

use crate::LearnError;

/// `len` copies of `value`, or an error naming `what` when the memory cannot be had.
pub(crate) fn try_vec<T: Clone>(len: usize, value: T, what: &str) -> Result<Vec<T>, LearnError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|e| {
        let bytes = (len as u128) * std::mem::size_of::<T>() as u128;
        LearnError::Config(format!("cannot allocate {what}: {len} elements ({bytes} bytes): {e}"))
    })?;
    v.resize(len, value);
    Ok(v)
}

/// `a × b`, the length of a buffer of `a` rows of `b`, or an error naming `what` on overflow.
pub(crate) fn checked_len(a: usize, b: usize, what: &str) -> Result<usize, LearnError> {
    a.checked_mul(b).ok_or_else(|| LearnError::Config(format!("cannot allocate {what}: {a} × {b} elements overflow")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_impossible_size_is_an_error_not_an_abort() {
        assert_eq!(try_vec(3, 1.5f32, "x").unwrap(), vec![1.5; 3]);
        let e = try_vec(usize::MAX / 2, 0.0f32, "the replay buffer").unwrap_err();
        assert!(e.to_string().contains("the replay buffer"), "{e}");
        assert!(checked_len(usize::MAX, 2, "obs").unwrap_err().to_string().contains("obs"));
        assert_eq!(checked_len(3, 4, "obs").unwrap(), 12);
    }
}
