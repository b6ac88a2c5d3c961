//! Reductions over floats that keep NaN: `f64::max` drops a NaN operand, so a residual
//! reduced with it would read as converged where the gradient overflowed.

/// The larger of `a` and `b`, or NaN if either is NaN.
pub(crate) fn max_keeping_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_on_either_side_survives_the_reduction() {
        assert!(max_keeping_nan(f64::NAN, 1.0).is_nan());
        assert!(max_keeping_nan(1.0, f64::NAN).is_nan());
        assert!([0.5, f64::NAN, 2.0]
            .into_iter()
            .fold(0.0, max_keeping_nan)
            .is_nan());
        assert_eq!([0.5, 3.0, 2.0].into_iter().fold(0.0, max_keeping_nan), 3.0);
        assert_eq!(max_keeping_nan(f64::INFINITY, 1.0), f64::INFINITY);
    }
}
