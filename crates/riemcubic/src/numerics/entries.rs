//! Entry-wise checks of the small fixed-size matrices of the solvers, cheaper than nalgebra's
//! general ones at these sizes.

use nalgebra::SMatrix;

/// Whether every entry of `m` is finite.
pub(crate) fn finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    // `x * 0` is 0 for finite `x` and NaN otherwise. Summed in eight independent lanes, which
    // the compiler vectorises: one running sum (whose order is fixed) was a chain of 81
    // dependent adds on a 9x9 Jacobian, about 100 ns, and a largest exponent by integer `max`
    // costs five instructions an entry without AVX-512 (both measured).
    const LANES: usize = 8;
    let entries = m.as_slice();
    let chunks = entries.chunks_exact(LANES);
    let mut sum = chunks.remainder().iter().fold(0.0, |sum, x| sum + x * 0.0);
    let mut lanes = [0.0; LANES];
    for chunk in chunks {
        for (lane, x) in lanes.iter_mut().zip(chunk) {
            *lane += x * 0.0;
        }
    }
    sum += lanes.iter().sum::<f64>();
    sum == 0.0
}

/// The largest absolute entry of `m`, NaN entries passed over (as nalgebra's `amax`, which
/// costs several times more on these small matrices: one `max` an entry here, measured).
pub(crate) fn largest<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    m.as_slice()
        .iter()
        .fold(0.0, |l, x| if x.abs() > l { x.abs() } else { l })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_tells_non_finite_entries_apart() {
        let mut m = SMatrix::<f64, 3, 4>::from_fn(|i, j| (i as f64 - 1.5) * 1e300 * j as f64);
        m[(0, 0)] = -0.0;
        assert!(finite(&m));
        // Every position: those summed in lanes and those left over past the last eight.
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for k in 0..12 {
                let mut n = m;
                n[k] = bad;
                assert!(!finite(&n), "{bad} at {k}");
            }
        }
    }
}
