//! `M Z^-1` for the small fixed-size systems of the C2 iteration, once per interval and sweep.
//!
//! Gauss-Jordan elimination on the columns of `Z`, the same column operations applied to `M`
//! (`X Z = M` implies `X (Z E) = M E` for any `E`), with the pivot of each row chosen among
//! the remaining columns (partial pivoting of the transposed system `Z^T X^T = M^T`). The
//! columns are contiguous, so every update is a vector operation; nalgebra's inverse and
//! products cost about five times as much at 9 x 9 (measured: 9.8k instructions per interval
//! for `Z^-1`, `B Z^-1` and `Y Z^-1`).

use nalgebra::SMatrix;

/// `M Z^-1`, or `None` if `Z` is singular (or not finite).
pub(crate) fn right_divide<const R: usize, const N: usize>(
    m: &SMatrix<f64, R, N>,
    z: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, R, N>> {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX.
        return unsafe { right_divide_avx(m, z) };
    }
    right_divide_in(m, z)
}

/// [`right_divide`] compiled with AVX enabled: the same operations on each entry (no fused
/// multiply-add), so the same results.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx")]
unsafe fn right_divide_avx<const R: usize, const N: usize>(
    m: &SMatrix<f64, R, N>,
    z: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, R, N>> {
    right_divide_in(m, z)
}

#[inline(always)]
fn right_divide_in<const R: usize, const N: usize>(
    m: &SMatrix<f64, R, N>,
    z: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, R, N>> {
    let mut a = z.data.0;
    let mut b = m.data.0;
    for k in 0..N {
        let (mut p, mut largest) = (k, a[k][k].abs());
        for (c, column) in a.iter().enumerate().skip(k + 1) {
            if column[k].abs() > largest {
                (p, largest) = (c, column[k].abs());
            }
        }
        // Also false for NaN.
        if !(largest > 0.0 && largest.is_finite()) {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        // Whole columns at a time: fixed lengths, which the compiler unrolls into vector
        // operations (the rows above `k` of `a` no longer matter, but skipping them costs more).
        let inverse = 1.0 / a[k][k];
        a[k].iter_mut().for_each(|x| *x *= inverse);
        b[k].iter_mut().for_each(|x| *x *= inverse);
        let (pivot_a, pivot_b) = (a[k], b[k]);
        for c in 0..N {
            if c == k {
                continue;
            }
            let f = a[c][k];
            a[c].iter_mut().zip(&pivot_a).for_each(|(x, y)| *x -= f * y);
            b[c].iter_mut().zip(&pivot_b).for_each(|(x, y)| *x -= f * y);
        }
    }
    Some(SMatrix::from_data(nalgebra::ArrayStorage(b)))
}

#[cfg(test)]
mod tests {
    use super::right_divide;
    use nalgebra::SMatrix;

    #[test]
    fn agrees_with_the_inverse() {
        let mut seed = 11_u64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..50 {
            let z = SMatrix::<f64, 9, 9>::from_fn(|_, _| uniform());
            let m = SMatrix::<f64, 15, 9>::from_fn(|_, _| uniform());
            let x = right_divide(&m, &z).unwrap();
            assert!((x * z - m).amax() < 1e-12, "{}", (x * z - m).amax());
            let reference = m * z.try_inverse().unwrap();
            assert!((x - reference).amax() < 1e-10 * reference.amax());
        }
        // A zero first pivot needs a column swap.
        let z = SMatrix::<f64, 2, 2>::new(0.0, 1.0, 2.0, 3.0);
        let m = SMatrix::<f64, 1, 2>::new(4.0, 5.0);
        let x = right_divide(&m, &z).unwrap();
        assert!((x * z - m).amax() < 1e-15);
        let singular = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 4.0);
        assert!(right_divide(&m, &singular).is_none());
        assert!(right_divide(&m, &(z * f64::NAN)).is_none());
    }
}
